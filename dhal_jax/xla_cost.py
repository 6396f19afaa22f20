"""XLA's cost analysis of a jitted function: operation count and bytes, not a time."""

import jax


def cost_analysis(fn, *args) -> dict:
    """XLA's cost analysis of ``jit(fn)`` for abstract ``args``: GFLOP and GB accessed."""
    cost = jax.jit(fn).lower(*args).compile().cost_analysis()
    cost = cost[0] if isinstance(cost, list) else cost
    return {"gflop": cost.get("flops", 0.0) / 1e9, "gbytes": cost.get("bytes accessed", 0.0) / 1e9}

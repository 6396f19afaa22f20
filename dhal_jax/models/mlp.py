"""The ELU MLP that actor, critics, DreamWaQ's estimator and the RND networks are built of."""

from typing import Any, Sequence

import jax
import jax.numpy as jnp
from flax import linen as nn


class MLP(nn.Module):
    """ELU MLP with a linear output layer (its init scaled by ``out_scale``)."""

    hidden: Sequence[int]
    out: int
    out_scale: float = 1.0
    dtype: Any = jnp.float32

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        for width in self.hidden:
            x = nn.elu(nn.Dense(width, dtype=self.dtype)(x))
        init = nn.initializers.variance_scaling(self.out_scale**2, "fan_in", "truncated_normal")
        return nn.Dense(self.out, kernel_init=init, dtype=self.dtype)(x).astype(jnp.float32)


def flatten_history(history: jax.Array) -> jax.Array:
    """(..., H, F) -> (..., H x F)."""
    return history.reshape(history.shape[:-2] + (-1,))

"""Random Network Distillation curiosity (Burda et al., ICLR 2019) for the DHAL paper's
PPO-curiosity baseline (Sec. V-C, refs. rudin2022learning, zhang2024wococo).

A fixed, randomly initialised target MLP and a trained predictor MLP of the same widths map
the next clean proprioceptive frame (the env's observation scales already make its entries
O(1), so it gets no further normalisation) to ``curiosity_features`` outputs; their squared error
(``novelty``) is high on frames unlike those the predictor was trained on. The intrinsic
reward is the novelty divided by a running standard deviation of the novelty
(``RewardMoments``, updated with every rollout before it normalises it).
"""

from typing import Optional

import jax
import jax.numpy as jnp
from flax import struct

#: The reward group that receives the intrinsic reward: the one that is always on (the glide
#: and push groups are gated by the phase indicators).
CURIOSITY_GROUP = "sim2real"
#: Added to the running variance before the square root.
STD_EPS = 1e-8


def novelty(prediction: jax.Array, target: jax.Array) -> jax.Array:
    """Mean squared error per sample of the predictor against the (detached) target."""
    return jnp.mean((prediction - jax.lax.stop_gradient(target)) ** 2, axis=-1)


@struct.dataclass
class RewardMoments:
    """Running count, mean and variance of the novelty over all rollouts so far."""

    count: jax.Array
    mean: jax.Array
    var: jax.Array


def init_moments() -> RewardMoments:
    return RewardMoments(jnp.zeros((), jnp.float32), jnp.zeros((), jnp.float32), jnp.ones((), jnp.float32))


def _psum(x: jax.Array, axis_name: Optional[str]) -> jax.Array:
    return x if axis_name is None else jax.lax.psum(x, axis_name)


def update_moments(m: RewardMoments, x: jax.Array, weight: jax.Array, axis_name: Optional[str] = None):
    """``m`` merged with the samples ``x`` of weight 1 (weight-0 samples left out), over all
    devices of ``axis_name`` (Chan et al.'s parallel variance); unchanged for an empty batch."""
    n = _psum(jnp.sum(weight), axis_name)
    safe_n = jnp.maximum(n, 1.0)
    mean = _psum(jnp.sum(weight * x), axis_name) / safe_n
    var = _psum(jnp.sum(weight * (x - mean) ** 2), axis_name) / safe_n
    total = m.count + n
    delta = mean - m.mean
    merged = RewardMoments(
        count=total, mean=m.mean + delta * n / jnp.maximum(total, 1.0),
        var=(m.var * m.count + var * n + delta**2 * m.count * n / jnp.maximum(total, 1.0)) / jnp.maximum(total, 1.0))
    return jax.tree.map(lambda new, old: jnp.where(n > 0, new, old), merged, m)


def intrinsic_reward(x: jax.Array, m: RewardMoments) -> jax.Array:
    """The novelty ``x`` over the running standard deviation."""
    return x / jnp.sqrt(m.var + STD_EPS)

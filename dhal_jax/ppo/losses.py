"""PPO loss terms (paper appendix A, eqs. 11-19) and the rsl_rl adaptive learning rate.

``axis_name``: when given (data parallel), batch statistics are averaged across devices
with ``jax.lax.pmean``.
"""

from typing import Optional, Sequence

import jax
import jax.numpy as jnp


def pmean(x, axis_name: Optional[str]):
    """``jax.lax.pmean`` over ``axis_name``, identity when it is None."""
    return x if axis_name is None else jax.lax.pmean(x, axis_name)


def normalise_advantages(adv: jax.Array, eps: float = 1e-8, axis_name: Optional[str] = None):
    """(A - mean) / (std + eps) per group (last axis) over all leading axes (eq. 16).

    Mean, then the mean squared deviation (population std), each pmean-ed across devices.
    """
    axes = tuple(range(adv.ndim - 1))
    mean = pmean(jnp.mean(adv, axis=axes), axis_name)
    std = jnp.sqrt(pmean(jnp.mean((adv - mean) ** 2, axis=axes), axis_name))
    return (adv - mean) / (std + eps)


def combine_advantages(adv_norm: jax.Array, weights: Sequence[float]) -> jax.Array:
    """Weighted sum of normalised group advantages (eq. 17): (..., G) -> (...)."""
    return jnp.sum(adv_norm * jnp.asarray(weights, adv_norm.dtype), axis=-1)


def clipped_surrogate(log_prob, old_log_prob, advantage, clip: float):
    """PPO clipped surrogate loss -E[min(r A, clip(r, 1-e, 1+e) A)] (eq. 18), clip fraction."""
    ratio = jnp.exp(log_prob - old_log_prob)
    loss = -jnp.minimum(ratio * advantage, jnp.clip(ratio, 1.0 - clip, 1.0 + clip) * advantage)
    clip_fraction = jnp.mean((jnp.abs(ratio - 1.0) > clip).astype(jnp.float32))
    return jnp.mean(loss), clip_fraction


def clipped_value_loss(value, old_value, returns, clip: float):
    """Clipped value loss per critic: E[max((V - R)^2, (V_old + clip(V - V_old) - R)^2)], (G,)."""
    clipped = old_value + jnp.clip(value - old_value, -clip, clip)
    per_sample = jnp.maximum((value - returns) ** 2, (clipped - returns) ** 2)
    return jnp.mean(per_sample.reshape(-1, per_sample.shape[-1]), axis=0)


def approx_kl(log_prob, old_log_prob):
    """KL(old || new) estimate E[(r - 1) - log r] (r = new/old prob; >= 0, unbiased)."""
    log_ratio = log_prob - old_log_prob
    return jnp.mean(jnp.expm1(log_ratio) - log_ratio)


def adaptive_lr(lr, kl, desired_kl: float, factor: float, lr_min: float, lr_max: float):
    """rsl_rl rule: kl > 2 target -> lr / factor (>= lr_min); kl < target / 2 -> lr x factor (<= lr_max)."""
    lr = jnp.where(kl > 2.0 * desired_kl, jnp.maximum(lr / factor, lr_min), lr)
    return jnp.where((kl < 0.5 * desired_kl) & (kl > 0.0), jnp.minimum(lr * factor, lr_max), lr)

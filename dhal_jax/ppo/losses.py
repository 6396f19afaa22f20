"""PPO loss terms (paper appendix A, eqs. 11-19) and the rsl_rl adaptive learning rate.

``axis_name``: when given (data parallel), batch statistics are averaged across devices
with ``jax.lax.pmean``. ``weight`` (optional, per sample): a weighted mean replaces each
mean over samples; weights come scaled by ``normalise_weights``, so that a weight-0 sample
(a physics fault) counts as if it were not in the batch, on one device or several.
"""

from typing import Optional, Sequence

import jax
import jax.numpy as jnp


def pmean(x, axis_name: Optional[str]):
    """``jax.lax.pmean`` over ``axis_name``, identity when it is None."""
    return x if axis_name is None else jax.lax.pmean(x, axis_name)


def normalise_weights(weight: jax.Array, axis_name: Optional[str] = None) -> jax.Array:
    """``weight`` over its batch mean on all devices: then the mean of ``w x``, averaged over
    devices (as gradients and metrics are), is ``sum w x / sum w`` of the whole batch."""
    return weight / jnp.maximum(pmean(jnp.mean(weight), axis_name), 1e-12)


def weighted_mean(x: jax.Array, weight: Optional[jax.Array] = None, axis=None) -> jax.Array:
    """``mean(weight x)`` over ``axis`` (all by default), ``weight`` (normalised) broadcast
    over the trailing axes of ``x``; the plain mean when ``weight`` is None."""
    if weight is None:
        return jnp.mean(x, axis=axis)
    return jnp.mean(weight.reshape(weight.shape + (1,) * (x.ndim - weight.ndim)) * x, axis=axis)


def normalise_advantages(adv: jax.Array, eps: float = 1e-8, axis_name: Optional[str] = None,
                         weight: Optional[jax.Array] = None):
    """(A - mean) / (std + eps) per group (last axis) over all leading axes (eq. 16).

    Mean, then the mean squared deviation (population std), each pmean-ed across devices;
    weighted by ``weight`` (leading shape of ``adv``, raw: normalised here) when given.
    """
    axes = tuple(range(adv.ndim - 1))
    w = None if weight is None else normalise_weights(weight, axis_name)
    mean = pmean(weighted_mean(adv, w, axes), axis_name)
    std = jnp.sqrt(pmean(weighted_mean((adv - mean) ** 2, w, axes), axis_name))
    return (adv - mean) / (std + eps)


def combine_advantages(adv_norm: jax.Array, weights: Sequence[float]) -> jax.Array:
    """Weighted sum of normalised group advantages (eq. 17): (..., G) -> (...)."""
    return jnp.sum(adv_norm * jnp.asarray(weights, adv_norm.dtype), axis=-1)


def clipped_surrogate(log_prob, old_log_prob, advantage, clip: float, weight=None):
    """PPO clipped surrogate loss -E[min(r A, clip(r, 1-e, 1+e) A)] (eq. 18), clip fraction."""
    ratio = jnp.exp(log_prob - old_log_prob)
    loss = -jnp.minimum(ratio * advantage, jnp.clip(ratio, 1.0 - clip, 1.0 + clip) * advantage)
    clip_fraction = weighted_mean((jnp.abs(ratio - 1.0) > clip).astype(jnp.float32), weight)
    return weighted_mean(loss, weight), clip_fraction


def clipped_value_loss(value, old_value, returns, clip: float, weight=None):
    """Clipped value loss per critic: E[max((V - R)^2, (V_old + clip(V - V_old) - R)^2)], (G,)."""
    clipped = old_value + jnp.clip(value - old_value, -clip, clip)
    per_sample = jnp.maximum((value - returns) ** 2, (clipped - returns) ** 2)
    return weighted_mean(per_sample, weight, axis=tuple(range(per_sample.ndim - 1)))


def approx_kl(log_prob, old_log_prob, weight=None):
    """KL(old || new) estimate E[(r - 1) - log r] (r = new/old prob; >= 0, unbiased)."""
    log_ratio = log_prob - old_log_prob
    return weighted_mean(jnp.expm1(log_ratio) - log_ratio, weight)


def adaptive_lr(lr, kl, desired_kl: float, factor: float, lr_min: float, lr_max: float):
    """rsl_rl rule: kl > 2 target -> lr / factor (>= lr_min); kl < target / 2 -> lr x factor (<= lr_max)."""
    lr = jnp.where(kl > 2.0 * desired_kl, jnp.maximum(lr / factor, lr_min), lr)
    return jnp.where((kl < 0.5 * desired_kl) & (kl > 0.0), jnp.minimum(lr * factor, lr_max), lr)

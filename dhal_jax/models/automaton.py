"""Discrete-time hybrid automaton: the mode selector (paper Sec. IV-A, eqs. 4-5).

An MLP over the flattened state-action history gives mode logits; the one-hot mode
delta ~ Categorical(softmax(logits)) is drawn by Gumbel-max and trained with the
straight-through estimator (Bengio et al. 2013): forward one-hot, backward softmax.
"""

from typing import Any, Optional, Sequence

import jax
import jax.numpy as jnp
from flax import linen as nn


class ModeSelector(nn.Module):
    """f_DHA_logit: history (..., H, F) -> K mode logits (appendix table: [256, 64, 32], ELU)."""

    num_modes: int
    hidden: Sequence[int] = (256, 64, 32)
    dtype: Any = jnp.float32                # compute dtype; logits return as float32

    @nn.compact
    def __call__(self, history: jax.Array) -> jax.Array:
        x = history.reshape(history.shape[:-2] + (-1,))
        for width in self.hidden:
            x = nn.elu(nn.Dense(width, dtype=self.dtype)(x))
        return nn.Dense(self.num_modes, dtype=self.dtype)(x).astype(jnp.float32)


def sample_mode(logits: jax.Array, key: jax.Array, tau: Optional[float] = None) -> jax.Array:
    """Straight-through one-hot sample of Categorical(softmax(logits)) (eq. 5).

    Forward: one_hot(argmax(logits + g)), g ~ Gumbel (an exact categorical draw).
    Backward: the gradient of p = softmax(logits) (plain straight-through), or of the
    Gumbel-softmax softmax((logits + g) / tau) when ``tau`` is given.
    """
    g = jax.random.gumbel(key, logits.shape, logits.dtype)
    hard = jax.nn.one_hot(jnp.argmax(logits + g, axis=-1), logits.shape[-1], dtype=logits.dtype)
    soft = jax.nn.softmax(logits if tau is None else (logits + g) / tau, axis=-1)
    return hard + soft - jax.lax.stop_gradient(soft)


def greedy_mode(logits: jax.Array) -> jax.Array:
    """Deployment mode: one_hot(argmax p) (no gradient)."""
    return jax.nn.one_hot(jnp.argmax(logits, axis=-1), logits.shape[-1], dtype=logits.dtype)


def mode_entropy(logits: jax.Array) -> jax.Array:
    """H(p) of the mode probabilities (eq. 9), per sample."""
    logp = jax.nn.log_softmax(logits, axis=-1)
    return -jnp.sum(jnp.exp(logp) * logp, axis=-1)


def select_mode(onehot: jax.Array, stacked: jax.Array) -> jax.Array:
    """sum_i delta_i f^i (eqs. 6-7): stacked (K, ..., D) and onehot (..., K) -> (..., D)."""
    return jnp.sum(jnp.moveaxis(stacked, 0, -1) * onehot[..., None, :], axis=-1)

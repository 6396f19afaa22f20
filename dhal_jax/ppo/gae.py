"""Generalised advantage estimation per reward group (paper appendix A, eqs. 14-15)."""

import jax
import jax.numpy as jnp


def gae(reward, value, done, truncation, bootstrap_value, last_value, gamma: float, lam: float,
        weight=None):
    """Per-group GAE over a (T, N) rollout; returns (advantages, returns), both (T, N, G).

    reward, value, bootstrap_value: (T, N, G); done, truncation: (T, N); last_value: (N, G).
    A timeout is treated as non-terminal: its reward gets + gamma * V(terminal state)
    (``bootstrap_value``), then the episode boundary cuts the recursion as for a failure,
    which gets no bootstrap:
        delta_t = r_t + gamma (1 - d_t) V_{t+1} - V_t,   A_t = delta_t + gamma lambda (1 - d_t) A_{t+1}.
    ``weight`` (T, N), optional: a step of weight 0 (a physics fault) gets A_t = 0 and none of
    its reward, done, truncation or bootstrap value is read; the steps before it then
    bootstrap from V_t, the value of the state the fault started from (as at a timeout).
    """
    reward = reward + gamma * bootstrap_value * truncation[..., None]
    not_done = 1.0 - done[..., None]
    next_value = jnp.concatenate([value[1:], last_value[None]], axis=0)
    delta = reward + gamma * not_done * next_value - value
    valid = jnp.ones(done.shape + (1,), bool) if weight is None else (weight > 0)[..., None]

    def backward(carry, x):
        delta_t, not_done_t, valid_t = x
        adv = jnp.where(valid_t, delta_t + gamma * lam * not_done_t * carry, 0.0)
        return adv, adv

    _, adv = jax.lax.scan(backward, jnp.zeros_like(last_value), (delta, not_done, valid), reverse=True)
    return adv, adv + value

"""Phase signal and the glide / push / still indicators (paper Table II, "Cycle Calculation").

    phase  = sin(2 pi t / T)                 (0 while the command is still)
    still  = ||command|| < still_threshold
    glide  = LPF([phase < 0.5] or still)
    push   = LPF([phase >= 0.5] and not still)
    LPF:     c <- alpha * new + (1 - alpha) * old            (settles at 1)

With ``cfg.phase_lpf_reference_bug`` the filter is the reference's ``alpha * new + 0.75 * old``
(0.35 + 0.75 = 1.1, so a held indicator settles at 0.35 / 0.25 = 1.4).

``T`` lives in the state (``PhaseState.period``), so each env may have its own and it can be
changed at run time (the paper deployed with 2.5 s after training with 4 s).

Reset: ``phase_init`` starts the filtered indicators at the *unfiltered* indicators of the
starting time and command (1 for the active phase, 0 for the other), i.e. as if that phase
had been held for a long time with a proper filter. Starting them at 0 would instead scale
the first few steps' glide/push rewards down for no physical reason.
"""

import dataclasses

import jax.numpy as jnp
from flax import struct

from dhal_jax.envs.config import EnvConfig

#: Old-value weight of the reference implementation's low-pass filter.
REFERENCE_LPF_OLD_WEIGHT = 0.75
_DEFAULT_STILL_THRESHOLD = {f.name: f.default for f in dataclasses.fields(EnvConfig)}["still_threshold"]


@struct.dataclass
class PhaseState:
    """Cycle clock and filtered indicators of one env (all float32 scalars).

    t: time in the cycle clock (s); period: T (s); glide, push: filtered indicators
    (delta_glide, delta_push); still: 1.0 while the command is still.
    """

    t: jnp.ndarray
    period: jnp.ndarray
    glide: jnp.ndarray
    push: jnp.ndarray
    still: jnp.ndarray


def is_still(command, threshold):
    """delta_still: 1.0 where ``||command|| < threshold``."""
    return (jnp.linalg.norm(command) < threshold).astype(jnp.float32)


def raw_indicators(t, period, still):
    """Unfiltered (glide, push) indicators: ([phi < 0.5] or still, [phi >= 0.5] and not still)."""
    phi = jnp.sin(2.0 * jnp.pi * t / period)
    push = (phi >= 0.5) & (still < 0.5)
    return (~push).astype(jnp.float32), push.astype(jnp.float32)


def phase_init(period, t=0.0, command=None, cfg=None):
    """Phase state at reset: clock at ``t``, indicators at their unfiltered values.

    ``command`` (with ``cfg`` for its threshold) sets the still indicator; without it the
    command is taken as moving.
    """
    period = jnp.asarray(period, jnp.float32)
    t = jnp.asarray(t, jnp.float32)
    if command is None:
        still = jnp.zeros((), jnp.float32)
    else:
        still = is_still(command, _still_threshold(cfg))
    glide, push = raw_indicators(t, period, still)
    return PhaseState(t=t, period=period, glide=glide, push=push, still=still)


def phase_step(ps, command, dt, cfg):
    """Advance the clock by ``dt`` and low-pass filter the indicators (Table II)."""
    t = ps.t + dt
    still = is_still(command, cfg.still_threshold)
    glide_new, push_new = raw_indicators(t, ps.period, still)
    alpha = cfg.phase_lpf_alpha
    old_weight = REFERENCE_LPF_OLD_WEIGHT if cfg.phase_lpf_reference_bug else 1.0 - alpha
    return PhaseState(
        t=t,
        period=ps.period,
        glide=alpha * glide_new + old_weight * ps.glide,
        push=alpha * push_new + old_weight * ps.push,
        still=still,
    )


def phase_value(ps, command, cfg=None):
    """phi = sin(2 pi t / T), or 0 while ``command`` is still (the actor's phase input)."""
    phi = jnp.sin(2.0 * jnp.pi * ps.t / ps.period)
    return jnp.where(is_still(command, _still_threshold(cfg)) > 0.5, 0.0, phi)


def _still_threshold(cfg):
    return _DEFAULT_STILL_THRESHOLD if cfg is None else cfg.still_threshold

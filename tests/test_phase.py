"""Phase signal and glide/push/still indicators (paper Table II)."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dhal_jax.envs.config import EnvConfig
from dhal_jax.envs.phase import PhaseState, phase_init, phase_step, phase_value

DT = 0.02
MOVING = jnp.array([1.0, 0.0, 0.0], jnp.float32)
STILL = jnp.zeros(3, jnp.float32)


def _rollout(ps, command, cfg, steps):
    """Indicators and phase values over ``steps`` control steps (scan, one env)."""
    def body(ps, _):
        ps = phase_step(ps, command, DT, cfg)
        return ps, (ps.glide, ps.push, phase_value(ps, command, cfg))
    return jax.lax.scan(body, ps, None, length=steps)


@functools.lru_cache(maxsize=None)
def _jitted_rollout(cfg, steps):
    return jax.jit(jax.vmap(lambda ps, c: _rollout(ps, c, cfg, steps)))


def _batch(periods, commands, t=0.0):
    init = jax.vmap(lambda p: phase_init(p, t))
    return init(jnp.asarray(periods, jnp.float32)), jnp.asarray(commands, jnp.float32)


def test_phase_is_sine_of_per_env_period():
    cfg = EnvConfig()
    ps, cmds = _batch([4.0, 2.5], [MOVING, MOVING])
    steps = 250
    final, (_, _, phi) = _jitted_rollout(cfg, steps)(ps, cmds)
    t = DT * np.arange(1, steps + 1)
    for i, period in enumerate([4.0, 2.5]):
        np.testing.assert_allclose(phi[i], np.sin(2 * np.pi * t / period), atol=1e-4)
    np.testing.assert_allclose(final.t, [steps * DT] * 2, rtol=1e-5)
    # quarter period -> phase 1, half period -> 0 (4 s period: steps 50 and 100)
    np.testing.assert_allclose(phi[0, [49, 99]], [1.0, 0.0], atol=1e-4)


def test_still_command_zeroes_phase_and_holds_glide():
    cfg = EnvConfig()
    ps, cmds = _batch([4.0], [STILL], t=0.0)
    final, (glide, push, phi) = _jitted_rollout(cfg, 250)(ps, cmds)
    np.testing.assert_array_equal(phi, 0.0)
    np.testing.assert_allclose(glide, 1.0, atol=1e-6)      # starts at 1, raw glide is 1
    np.testing.assert_array_equal(push, 0.0)
    assert float(final.still[0]) == 1.0
    # a command just under the threshold is still, one just over is not
    small = jnp.array([0.1, 0.0, 0.1], jnp.float32)          # norm 0.141 < 0.15
    ps_q = phase_init(4.0, t=1.0)
    assert float(phase_value(ps_q, small, cfg)) == 0.0
    assert float(phase_value(ps_q, small * 1.1, cfg)) == pytest.approx(np.sin(np.pi / 2))


def test_lpf_recursion_and_settling_at_one():
    cfg = EnvConfig()
    ps = PhaseState(t=jnp.float32(0.0), period=jnp.float32(4.0), glide=jnp.float32(0.0),
                    push=jnp.float32(1.0), still=jnp.float32(0.0))
    one = phase_step(ps, STILL, DT, cfg)   # still: raw glide 1, raw push 0
    assert float(one.glide) == pytest.approx(0.35)
    assert float(one.push) == pytest.approx(0.65)
    final, (glide, push, _) = _jitted_rollout(cfg, 60)(
        jax.tree.map(lambda x: x[None], ps), STILL[None])
    assert float(glide[0, -1]) == pytest.approx(1.0, abs=1e-6)
    assert float(push[0, -1]) == pytest.approx(0.0, abs=1e-6)
    assert np.all(np.diff(glide[0]) >= 0)


def test_reference_bug_lpf_settles_at_one_point_four():
    cfg = EnvConfig(phase_lpf_reference_bug=True)
    ps = phase_init(4.0, command=STILL, cfg=cfg)
    one = phase_step(ps, STILL, DT, cfg)
    assert float(one.glide) == pytest.approx(0.35 + 0.75)
    final, (glide, _, _) = _jitted_rollout(cfg, 200)(jax.tree.map(lambda x: x[None], ps), STILL[None])
    assert float(glide[0, -1]) == pytest.approx(1.4, rel=1e-4)


def test_push_occupies_a_third_of_the_cycle_and_alternates_with_glide():
    cfg = EnvConfig(phase_lpf_alpha=1.0)   # no filtering: the raw indicators
    ps, cmds = _batch([4.0], [MOVING])
    _, (glide, push, phi) = _jitted_rollout(cfg, 200)(ps, cmds)   # one 4 s cycle
    np.testing.assert_array_equal(push[0], (phi[0] >= 0.5).astype(np.float32))
    np.testing.assert_array_equal(glide[0] + push[0], 1.0)
    assert push[0].mean() == pytest.approx(1 / 3, abs=0.02)


def test_init_indicators_follow_the_starting_phase():
    cfg = EnvConfig()
    at_push = phase_init(4.0, t=1.0)                      # phi = 1
    assert (float(at_push.glide), float(at_push.push)) == (0.0, 1.0)
    at_glide = phase_init(4.0, t=3.0)                     # phi = -1
    assert (float(at_glide.glide), float(at_glide.push)) == (1.0, 0.0)
    still = phase_init(4.0, t=1.0, command=STILL, cfg=cfg)
    assert (float(still.glide), float(still.push), float(still.still)) == (1.0, 0.0, 1.0)
    # the period can be changed at run time: phase follows the new period
    faster = at_push.replace(period=jnp.float32(2.5))
    assert float(phase_value(faster, MOVING)) == pytest.approx(np.sin(2 * np.pi * 1.0 / 2.5), abs=1e-6)

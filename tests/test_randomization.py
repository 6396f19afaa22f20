"""Domain-randomisation sampling and the rolling-friction force (paper appendix)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dhal_jax.config_utils import ConfigError
from dhal_jax.envs.config import EnvConfig
from dhal_jax.envs.math import quat_rotate
from dhal_jax.envs.randomization import rolling_friction_force, sample_dr
from sim_frames import quat

N = 2000


def _samples(cfg):
    return jax.tree.map(np.asarray, jax.jit(jax.vmap(lambda k: sample_dr(k, cfg)))(
        jax.random.split(jax.random.PRNGKey(0), N)))


def _assert_uniform(x, lo, hi):
    assert np.all((x >= lo) & (x <= hi))
    assert x.min() < lo + 0.05 * (hi - lo) and x.max() > hi - 0.05 * (hi - lo)
    assert x.mean() == pytest.approx((lo + hi) / 2, abs=0.05 * (hi - lo))


def test_samples_lie_in_the_appendix_ranges():
    cfg = EnvConfig(rolling_friction=True)
    dr = _samples(cfg)
    _assert_uniform(dr.friction, 0.6, 2.0)
    _assert_uniform(dr.added_mass, 0.0, 3.0)
    _assert_uniform(dr.com_offset, -0.2 * cfg.com_offset_scale, 0.2 * cfg.com_offset_scale)
    _assert_uniform(dr.kp_scale, 0.8, 1.2)
    _assert_uniform(dr.kd_scale, 0.8, 1.2)
    _assert_uniform(dr.rolling_force, 10.0, 25.0)
    assert dr.com_offset.shape == (N, 3) and dr.kp_scale.shape == (N, 12)
    # 0..20 ms at 5 ms substeps: 0, 1, 2, 3, 4 substeps, each about equally likely
    assert dr.delay_substeps.dtype == np.int32
    counts = np.bincount(dr.delay_substeps, minlength=5)
    assert len(counts) == 5 and np.all(np.abs(counts / N - 0.2) < 0.04)


def test_samples_differ_across_keys_and_pieces():
    dr = _samples(EnvConfig(rolling_friction=True))
    for name in ("friction", "added_mass", "rolling_force"):
        assert len(np.unique(getattr(dr, name))) > 0.99 * N
    assert not np.allclose(dr.kp_scale, dr.kd_scale)
    assert not np.allclose(dr.kp_scale[:, 0], dr.kp_scale[:, 1])
    assert abs(np.corrcoef(dr.friction, dr.added_mass)[0, 1]) < 0.1


def test_nominal_values_without_randomisation():
    dr = _samples(EnvConfig(randomize=False, rolling_friction=True))
    np.testing.assert_array_equal(dr.friction, 1.0)
    np.testing.assert_array_equal(dr.added_mass, 0.0)
    np.testing.assert_array_equal(dr.com_offset, 0.0)
    np.testing.assert_array_equal(dr.kp_scale, 1.0)
    np.testing.assert_array_equal(dr.kd_scale, 1.0)
    np.testing.assert_array_equal(dr.delay_substeps, 0)
    np.testing.assert_array_equal(dr.rolling_force, 17.5)
    assert np.all(_samples(EnvConfig(randomize=False)).rolling_force == 0.0)  # off by default


def test_rolling_sign_turns_the_force_into_a_resistance():
    dr = _samples(EnvConfig(rolling_friction=True, rolling_sign=-1.0))
    _assert_uniform(-dr.rolling_force, 10.0, 25.0)
    nominal = _samples(EnvConfig(randomize=False, rolling_friction=True, rolling_sign=-1.0))
    np.testing.assert_array_equal(nominal.rolling_force, -17.5)


def test_single_pieces_switch_off():
    dr = _samples(EnvConfig(randomize_mass=False, randomize_motor_strength=False, rolling_friction=False))
    np.testing.assert_array_equal(dr.added_mass, 0.0)
    np.testing.assert_array_equal(dr.kp_scale, 1.0)
    np.testing.assert_array_equal(dr.rolling_force, 0.0)
    assert len(np.unique(dr.friction)) > 0.99 * N and len(np.unique(dr.delay_substeps)) == 5


def test_delay_range_must_hold_a_whole_substep():
    with pytest.raises(ConfigError, match="action_delay_range_s"):
        EnvConfig(action_delay_range_s=(0.001, 0.004))
    assert EnvConfig(action_delay_range_s=(0.01, 0.01)).delay_substeps_range == (2, 2)


rolling = jax.jit(rolling_friction_force)


@pytest.mark.parametrize("yaw,pitch", [(0.0, 0.0), (np.pi / 2, 0.0), (2.5, 0.3)])
def test_rolling_force_is_along_deck_x_and_follows_local_velocity(yaw, pitch):
    deck = quat(0.0, pitch, yaw)
    axis_x = quat_rotate(deck, jnp.array([1.0, 0.0, 0.0]))
    axis_y = quat_rotate(deck, jnp.array([0.0, 1.0, 0.0]))
    f, thr = jnp.float32(20.0), 0.3
    np.testing.assert_allclose(rolling(deck, 0.5 * axis_x + 0.2 * axis_y, f, thr), 20.0 * axis_x, atol=1e-5)
    np.testing.assert_allclose(rolling(deck, -0.5 * axis_x, f, thr), -20.0 * axis_x, atol=1e-5)
    np.testing.assert_allclose(rolling(deck, 0.25 * axis_x + 2.0 * axis_y, f, thr), 0.0, atol=1e-6)


def test_rolling_force_in_a_yawed_deck_uses_local_not_world_x():
    deck = quat(0.0, 0.0, np.pi / 2)     # deck x points along world y
    f = jnp.float32(15.0)
    np.testing.assert_allclose(rolling(deck, jnp.array([0.0, 1.0, 0.0]), f, 0.3), [0.0, 15.0, 0.0], atol=1e-5)
    np.testing.assert_allclose(rolling(deck, jnp.array([1.0, 0.0, 0.0]), f, 0.3), 0.0, atol=1e-6)

"""Actor/clean/critic observations, noise, history, commands and the quaternion helpers."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from dhal_jax.envs import robot
from dhal_jax.envs.commands import sample_command
from dhal_jax.envs.config import EnvConfig
from dhal_jax.envs.contacts import Contacts
from dhal_jax.envs.math import euler_from_quat, projected_gravity, quat_rotate_inverse, wrap_angle
from dhal_jax.envs.observations import (CLEAN_FRAME_SIZE, CLEAN_SLICES, CRITIC_SIZE, CRITIC_SLICES, FRAME_SIZE,
                                        FRAME_SLICES, actor_frame, clean_frame, critic_obs, fill_history,
                                        push_history)
from dhal_jax.envs.phase import phase_init
from dhal_jax.envs.randomization import nominal_dr
from sim_frames import glide_frame, quat

ROLL, PITCH, YAW = 0.1, -0.2, 0.4
COMMAND = jnp.array([1.0, 0.0, 0.5], jnp.float32)
LAST_ACTION = jnp.arange(12, dtype=jnp.float32) / 10.0
PHASE = jnp.float32(0.7)
Q_OFFSET = np.arange(12, dtype=np.float32) * 0.01
QD = np.arange(12, dtype=np.float32) - 6.0


def _known_frame():
    return glide_frame(base_quat=quat(ROLL, PITCH, YAW), base_angvel=[1.0, 2.0, 3.0],
                       q=robot.DEFAULT_POSE + Q_OFFSET, qd=QD)


def _wxyz_to_scipy(q):
    q = np.asarray(q)
    return Rotation.from_quat([q[1], q[2], q[3], q[0]])


@pytest.fixture(scope="module")
def actor_fn():
    return {noise: jax.jit(jax.vmap(lambda key, sim, noise=noise: actor_frame(
        sim, COMMAND, LAST_ACTION, PHASE, key, EnvConfig(obs_noise=noise)), in_axes=(0, None)))
        for noise in (False, True)}


def test_quaternion_helpers_match_scipy():
    rng = np.random.default_rng(0)
    for _ in range(5):
        angles = rng.uniform([-1.2, -1.2, -3.0], [1.2, 1.2, 3.0])
        q = quat(*angles)
        rot = _wxyz_to_scipy(q)
        v = rng.normal(size=3).astype(np.float32)
        np.testing.assert_allclose(quat_rotate_inverse(q, jnp.asarray(v)), rot.inv().apply(v), atol=1e-5)
        np.testing.assert_allclose(euler_from_quat(q), angles, atol=1e-5)
        np.testing.assert_allclose(euler_from_quat(q), rot.as_euler("xyz"), atol=1e-5)
        np.testing.assert_allclose(projected_gravity(q), rot.inv().apply([0, 0, -1]), atol=1e-5)
    np.testing.assert_allclose(wrap_angle(jnp.array([3.5, -3.5, 0.3])), [3.5 - 2 * np.pi, 2 * np.pi - 3.5, 0.3],
                               atol=1e-6)


def test_commands_respect_ranges_and_deadband():
    cfg = EnvConfig()
    cmds = np.asarray(jax.jit(jax.vmap(lambda k: sample_command(k, cfg)))(
        jax.random.split(jax.random.PRNGKey(0), 4000)))
    assert cmds.shape == (4000, 3) and cmds.dtype == np.float32
    np.testing.assert_array_equal(cmds[:, 1], 0.0)
    for col, (lo, hi) in ((0, cfg.cmd_vx_range), (2, cfg.cmd_yaw_range)):
        v = cmds[:, col]
        assert np.all((v >= lo) & (v <= hi))
        assert np.all((v == 0.0) | (np.abs(v) > cfg.cmd_deadband))
        # P(|U(lo, hi)| <= 0.2) = 0.4 / (hi - lo)
        assert np.mean(v == 0.0) == pytest.approx(2 * cfg.cmd_deadband / (hi - lo), abs=0.03)
        assert np.mean(v > 0) == pytest.approx(np.mean(v < 0), abs=0.05)


def test_frame_layout_and_scales(actor_fn):
    sim = _known_frame()
    frame = np.asarray(actor_fn[False](jax.random.split(jax.random.PRNGKey(0), 1), sim)[0])
    assert frame.shape == (FRAME_SIZE,) == (48,)
    s = FRAME_SLICES
    np.testing.assert_allclose(frame[s["euler"]], [ROLL, PITCH], atol=1e-6)
    np.testing.assert_allclose(frame[s["angvel"]], [0.25, 0.5, 0.75], atol=1e-6)
    np.testing.assert_allclose(frame[s["gravity"]], _wxyz_to_scipy(sim.base_quat).inv().apply([0, 0, -1]), atol=1e-6)
    np.testing.assert_allclose(frame[s["command"]], [2.0, 0.0, 0.125], atol=1e-6)
    np.testing.assert_allclose(frame[s["q"]], Q_OFFSET, atol=1e-6)
    np.testing.assert_allclose(frame[s["qd"]], QD * 0.05, atol=1e-6)
    np.testing.assert_allclose(frame[s["last_action"]], LAST_ACTION, atol=1e-6)
    np.testing.assert_allclose(frame[s["phase"]], [0.7], atol=1e-6)
    assert [(v.start, v.stop) for v in s.values()] == [(0, 2), (2, 5), (5, 8), (8, 11), (11, 23), (23, 35),
                                                        (35, 47), (47, 48)]


def test_noise_off_is_deterministic_and_equals_clean_frame(actor_fn):
    sim = _known_frame()
    frames = np.asarray(actor_fn[False](jax.random.split(jax.random.PRNGKey(1), 3), sim))
    np.testing.assert_array_equal(frames[0], frames[1])
    np.testing.assert_array_equal(frames[0], frames[2])
    clean = np.asarray(clean_frame(sim, PHASE))
    assert clean.shape == (CLEAN_FRAME_SIZE,) == (33,)
    without = np.concatenate([frames[0][:8], frames[0][11:35], frames[0][47:]])
    np.testing.assert_allclose(clean, without, atol=1e-6)
    for name, sl in CLEAN_SLICES.items():
        np.testing.assert_allclose(clean[sl], frames[0][FRAME_SLICES[name]], atol=1e-6)


def test_noise_has_the_configured_std_on_raw_quantities(actor_fn):
    cfg = EnvConfig()
    sim = _known_frame()
    n = 4000
    frames = np.asarray(actor_fn[True](jax.random.split(jax.random.PRNGKey(2), n), sim))
    clean = np.asarray(actor_fn[False](jax.random.split(jax.random.PRNGKey(2), 1), sim)[0])
    resid = frames - clean
    s = FRAME_SLICES
    expected = {"euler": cfg.noise_euler, "angvel": cfg.noise_angvel * 0.25, "gravity": cfg.noise_gravity,
                "q": cfg.noise_q, "qd": cfg.noise_qd * 0.05}
    for name, sigma in expected.items():
        std = resid[:, s[name]].std(axis=0)
        np.testing.assert_allclose(std, sigma, rtol=0.08, err_msg=name)
        np.testing.assert_allclose(resid[:, s[name]].mean(axis=0), 0.0, atol=4 * sigma / np.sqrt(n))
    for name in ("command", "last_action", "phase"):
        np.testing.assert_array_equal(resid[:, s[name]], 0.0)
    # entries are independent (different noise per entry and per key)
    assert abs(np.corrcoef(resid[:, 11], resid[:, 12])[0, 1]) < 0.1


def test_history_is_oldest_first():
    frames = jnp.arange(5 * 48, dtype=jnp.float32).reshape(5, 48)
    history = fill_history(frames[0], 3)
    assert history.shape == (3, 48)
    np.testing.assert_array_equal(history, np.tile(frames[0], (3, 1)))
    for i in range(1, 5):
        history = push_history(history, frames[i])
    np.testing.assert_array_equal(history, frames[2:5])


def test_critic_obs_holds_privileged_values():
    cfg = EnvConfig(rolling_friction=True)
    deck_yaw = YAW + 0.3
    sim = glide_frame(deck_quat=quat(0.0, 0.0, deck_yaw), base_quat=quat(0.0, 0.0, YAW),
                      base_linvel=[1.0, 0.0, 0.0], deck_linvel=[0.0, 2.0, 0.0])
    sim = sim.replace(feet_pos=sim.targets_pos + jnp.array([[0.1, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0.05]]))
    contacts = Contacts(on_board=jnp.array([0.0, 1, 1, 1]), ground=jnp.array([1.0, 0, 0, 0]),
                        wheels=jnp.ones(4), free_feet=jnp.zeros(3), free_feet_raw=jnp.zeros(3))
    dr = nominal_dr(cfg).replace(added_mass=jnp.float32(1.5), kp_scale=jnp.full(12, 1.2, jnp.float32),
                                  com_offset=jnp.array([0.01, 0.0, -0.005], jnp.float32))
    ps = phase_init(4.0, t=1.0)
    obs = np.asarray(jax.jit(critic_obs)(sim, COMMAND, LAST_ACTION, PHASE, contacts, dr, ps))
    assert obs.shape == (CRITIC_SIZE,)
    assert np.all(np.isfinite(obs))
    c = CRITIC_SLICES
    np.testing.assert_allclose(obs[c["clean_frame"]], clean_frame(sim, PHASE), atol=1e-6)
    np.testing.assert_allclose(obs[c["command"]], [2.0, 0.0, 0.125], atol=1e-6)
    np.testing.assert_allclose(obs[c["last_action"]], LAST_ACTION, atol=1e-6)
    np.testing.assert_allclose(obs[c["base_linvel"]], 2.0 * np.array([np.cos(YAW), -np.sin(YAW), 0]), atol=1e-5)
    np.testing.assert_allclose(obs[c["indicators"]], [0.0, 1.0])
    np.testing.assert_allclose(obs[c["added_mass"]], [0.5], atol=1e-6)
    np.testing.assert_allclose(obs[c["kp_scale"]], 1.0, atol=1e-5)
    np.testing.assert_allclose(obs[c["kd_scale"]], 0.0, atol=1e-6)
    np.testing.assert_allclose(obs[c["friction"]], 0.0, atol=1e-6)
    np.testing.assert_allclose(obs[c["com_offset"]], [1.0, 0.0, -0.5], atol=1e-5)
    np.testing.assert_allclose(obs[c["rolling_force"]], [17.5 / 25.0], atol=1e-6)
    np.testing.assert_allclose(obs[c["on_board"]], [0, 1, 1, 1])
    np.testing.assert_allclose(obs[c["ground"]], [1, 0, 0, 0])
    np.testing.assert_allclose(obs[c["feet_marker_dist"]], [0.5, 0.0, 0.0, 0.25], atol=1e-5)
    np.testing.assert_allclose(obs[c["feet_height"]], 5 * np.asarray(sim.feet_pos[:, 2]), atol=1e-5)
    np.testing.assert_allclose(obs[c["board_rel_euler"]], [0.0, 0.0, 0.3], atol=1e-5)
    np.testing.assert_allclose(obs[c["board_linvel"]], 2.0 * np.array([np.sin(deck_yaw), np.cos(deck_yaw), 0]),
                               atol=1e-5)
    np.testing.assert_allclose(obs[c["body_board_height"]], [5 * 0.15], atol=1e-5)
    assert sum(v.stop - v.start for v in c.values()) == CRITIC_SIZE

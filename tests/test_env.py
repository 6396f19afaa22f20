"""The MJX skateboard env: shapes, jit + vmap, glide hold, timeout, physics faults, DR, errors.

One jitted ``vmap(step)`` over 2 envs is shared by all tests (the compile dominates).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dhal_jax.config_utils import ConfigError
from dhal_jax.envs import make, robot
from dhal_jax.envs.config import EnvConfig
from dhal_jax.envs.observations import CLEAN_SLICES, CRITIC_SLICES, FRAME_SLICES
from dhal_jax.envs.randomization import DRParams
from dhal_jax.envs.skateboard import SkateboardEnv
from dhal_jax.envs.termination import CAUSES
from sim_frames import quat

N_RESET = 16
GLIDE_ACTION = (robot.GLIDE_POSE - robot.DEFAULT_POSE) / robot.ACTION_SCALE


@pytest.fixture(scope="module")
def env():
    return make("skateboard", obs_noise=False)


@pytest.fixture(scope="module")
def reset_fn(env):
    return jax.jit(jax.vmap(env.reset))


@pytest.fixture(scope="module")
def step_fn(env):
    return jax.jit(jax.vmap(env.step))


@pytest.fixture(scope="module")
def resets(reset_fn):
    """N_RESET fresh envs (reset is cheap; the step batch takes 2 of them)."""
    return reset_fn(jax.random.split(jax.random.PRNGKey(0), N_RESET))


def take(tree, idx):
    return jax.tree.map(lambda x: x[np.asarray(idx)], tree)


def is_glide(states):
    """Envs that started in the glide keyframe (FR foot on the deck)."""
    return np.asarray(states.info["contacts"].on_board[:, robot.LEGS.index("FR")]) > 0.5


@pytest.fixture(scope="module")
def pair(resets):
    """Two envs: one glide start and one push start."""
    glide = is_glide(resets)
    assert glide.any() and (~glide).any()
    return take(resets, [int(np.argmax(glide)), int(np.argmax(~glide))])


def test_reset_and_step_match_obs_spec(env, pair, step_fn):
    spec = env.obs_spec
    out = step_fn(pair, jnp.zeros((2, 12)))
    for state in (pair, out):
        assert state.obs["actor"].shape == (2, spec.history, spec.frame)
        assert state.obs["critic"].shape == (2, spec.critic)
        assert state.obs["dynamics"].shape == (2, spec.dynamics + spec.contacts)
        assert state.info["terminal_critic"].shape == (2, spec.critic)
        assert set(state.reward) == {"glide", "push", "sim2real"}
        assert all(v.shape == (2,) for v in state.metrics.values())
        assert state.done.shape == (2,) and state.done.dtype == jnp.float32
    # the step returns exactly the reset's pytree (a scan carry)
    same = jax.tree.map(lambda a, b: a.shape == b.shape and a.dtype == b.dtype, pair, out)
    assert jax.tree.structure(pair) == jax.tree.structure(out) and all(jax.tree.leaves(same))
    for name in ("glide/feet_on_board", "push/lin_vel", "sim2real/torques", "phase", "physics_fault",
                 "episode_length", "glide_indicator", "push_indicator", "termination/trunk_tilt",
                 "termination/board_tilt", "termination/yaw_diff", "touching_contacts", "contacts_at_limit"):
        assert name in out.metrics
    # the wheels stand on the floor; no limit, so never at it
    assert np.all(np.asarray(out.metrics["touching_contacts"]) >= 4)
    assert not np.asarray(out.metrics["contacts_at_limit"]).any()
    assert all(np.isfinite(np.asarray(x)).all() for x in jax.tree.leaves(out.obs))


def test_reset_poses(env, resets):
    glide = is_glide(resets)
    contacts = resets.info["contacts"]
    sim = resets.info["sim"]
    weight = float(env.mj_model.body_subtreemass[1]) * 9.81
    ground_load = np.asarray(sim.wheel_ground_force.sum(-1) + sim.foot_ground_force.sum(-1))
    np.testing.assert_allclose(ground_load, weight, rtol=0.1)
    assert 0.2 < glide.mean() < 0.8
    assert np.all(np.asarray(contacts.on_board)[glide] == 1.0)
    assert np.all(np.asarray(contacts.wheels) == 1.0)
    ground = np.asarray(contacts.ground)[~glide]
    assert np.all(ground[:, [robot.LEGS.index("FR"), robot.LEGS.index("RR")]] == 1.0)
    assert np.all(np.asarray(resets.done) == 0.0)


def test_glide_pose_is_held_on_the_board(pair, step_fn):
    """MJX (solver iterations 4): holding the glide pose keeps the feet on the deck, 1 s."""
    state = take(pair, [0, 0])
    action = jnp.tile(jnp.asarray(GLIDE_ACTION), (2, 1))
    for _ in range(50):
        state = step_fn(state, action)
        assert not np.any(np.asarray(state.done))
    contacts = state.info["contacts"]
    assert np.all(np.asarray(contacts.on_board) == 1.0)
    assert np.all(np.asarray(contacts.wheels) == 1.0)
    assert np.all(np.asarray(state.info["sim"].base_pos[:, 2]) > 0.22)
    assert np.all(np.asarray(state.metrics["episode_length"]) == 50)
    assert np.all(np.asarray(state.reward["glide"]) > 0.0)


def test_timeout_sets_done_and_truncation_and_resets(env, pair, step_fn):
    last = env.config.episode_steps - 1
    info = dict(pair.info, step=jnp.array([last, 0], jnp.int32))
    out = step_fn(pair.replace(info=info), jnp.zeros((2, 12)))
    np.testing.assert_array_equal(np.asarray(out.done), [1.0, 0.0])
    np.testing.assert_array_equal(np.asarray(out.info["truncation"]), [1.0, 0.0])
    np.testing.assert_array_equal(np.asarray(out.metrics["episode_length"]), [last + 1, 1])
    np.testing.assert_array_equal(np.asarray(out.info["step"]), [0, 1])
    # the ended env restarts from a keyframe; its dynamics target is still the pre-reset frame
    assert not np.allclose(out.obs["actor"][0], pair.obs["actor"][0])
    assert np.allclose(out.obs["dynamics"][0, CLEAN_SLICES["q"]],
                       out.info["terminal_critic"][0, CRITIC_SLICES["clean_frame"]][CLEAN_SLICES["q"]])
    # the timeout bootstrap sees the command the episode ran with (no resample on the last step)
    np.testing.assert_array_equal(np.asarray(out.info["terminal_critic"][0, CRITIC_SLICES["command"]]),
                                  np.asarray(pair.obs["critic"][0, CRITIC_SLICES["command"]]))


def test_start_enters_the_first_episode_at_a_random_step(env, resets):
    started = jax.jit(jax.vmap(env.start))(jax.random.split(jax.random.PRNGKey(0), N_RESET))
    step = np.asarray(started.info["step"])
    assert np.all((step >= 0) & (step < env.config.episode_steps)) and len(set(step)) > N_RESET // 2
    period = env.config.cycle_period_s
    clock = np.where(is_glide(started), 0.0, period / 4) + step * env.config.control_dt
    np.testing.assert_allclose(np.asarray(started.info["phase"].t), clock, rtol=1e-5)
    phi = np.sin(2 * np.pi * clock / period) * (np.asarray(started.info["phase"].still) < 0.5)
    np.testing.assert_allclose(np.asarray(started.obs["actor"][:, -1, FRAME_SLICES["phase"]])[:, 0], phi,
                               atol=1e-4)
    assert np.all(np.asarray(resets.info["step"]) == 0), "reset (every later episode) starts at 0"


def _fault_nan_qvel(env, d):
    return d.replace(qvel=d.qvel.at[0, 0].set(jnp.nan))


def _fault_blown_up_qvel(env, d):       # finite, 5 km/s: far beyond any motion of the robot
    return d.replace(qvel=d.qvel.at[0, env.idx.root_dof].set(5e3))


def _fault_far_body(env, d):            # finite, 5 km from the origin
    return d.replace(qpos=d.qpos.at[0, env.idx.root_qpos].set(5e3))


@pytest.mark.parametrize("inject", [_fault_nan_qvel, _fault_blown_up_qvel, _fault_far_body])
def test_a_physics_fault_resets_only_that_env(env, pair, step_fn, inject):
    out = step_fn(pair.replace(pipeline_state=inject(env, pair.pipeline_state)), jnp.zeros((2, 12)))
    np.testing.assert_array_equal(np.asarray(out.metrics["physics_fault"]), [1.0, 0.0])
    np.testing.assert_array_equal(np.asarray(out.done), [1.0, 0.0])
    np.testing.assert_array_equal(np.asarray(out.info["truncation"]), [0.0, 0.0])
    np.testing.assert_array_equal(np.asarray(out.info["step"]), [0, 1])
    for group, reward in out.reward.items():     # the blown-up step earns nothing
        assert float(reward[0]) == 0.0, group
    for cause in CAUSES:                         # a blown-up step is no tilt failure
        assert float(out.metrics[f"termination/{cause}"][0]) == 0.0, cause
    for tree in (out.obs, out.reward, out.metrics, out.info["terminal_critic"]):
        assert all(np.isfinite(np.asarray(x)).all() for x in jax.tree.leaves(tree))
    cfg = env.config
    assert np.abs(np.asarray(out.pipeline_state.qvel)).max() < cfg.fault_max_qvel
    assert np.abs(np.asarray(out.pipeline_state.xpos)).max() < cfg.fault_max_position
    # the other env stepped as it would have alone
    alone = step_fn(pair, jnp.zeros((2, 12)))
    np.testing.assert_allclose(np.asarray(out.pipeline_state.qpos[1]), np.asarray(alone.pipeline_state.qpos[1]),
                               rtol=1e-6, atol=1e-6)


def test_fault_limits_are_far_above_normal_motion(env, pair, step_fn):
    """Random actions for 0.5 s (falls included) stay far inside the fault limits, and so
    does the wheels' spin when the board rolls at 5 m/s."""
    cfg, state = env.config, pair
    key = jax.random.PRNGKey(7)
    peak_qvel = peak_pos = 0.0
    for _ in range(25):
        key, k = jax.random.split(key)
        state = step_fn(state, jax.random.uniform(k, (2, 12), minval=-robot.ACTION_BOUND, maxval=robot.ACTION_BOUND))
        assert not np.any(np.asarray(state.metrics["physics_fault"]))
        peak_qvel = max(peak_qvel, float(np.abs(np.asarray(state.pipeline_state.qvel)).max()))
        peak_pos = max(peak_pos, float(np.abs(np.asarray(state.pipeline_state.xpos)).max()))
    assert peak_qvel < cfg.fault_max_qvel / 5, peak_qvel
    assert peak_pos < cfg.fault_max_position / 100, peak_pos
    wheels = [env.mj_model.geom(name).size[0] for name in robot.WHEEL_GEOMS]   # radii
    assert 5.0 / min(wheels) < cfg.fault_max_qvel / 5


def with_info(states, **changes):
    return states.replace(info=dict(states.info, **changes))


def test_action_delay_holds_the_previous_target(pair, step_fn):
    """With the delay covering every substep, a new action acts like repeating the last one."""
    glide = take(pair, [0, 0])
    dr = glide.info["dr"].replace(delay_substeps=jnp.array([4, 0], jnp.int32))
    held = jnp.asarray(GLIDE_ACTION)
    actions = jnp.stack([held + 1.0, held])
    out = step_fn(with_info(glide, dr=dr, target=jnp.tile(jnp.asarray(robot.GLIDE_POSE), (2, 1))), actions)
    sim = out.info["sim"]
    np.testing.assert_allclose(sim.q[0], sim.q[1], atol=1e-5)
    np.testing.assert_allclose(sim.tau[0], sim.tau[1], atol=1e-3)
    undelayed = step_fn(with_info(glide, dr=dr.replace(delay_substeps=jnp.zeros(2, jnp.int32))), actions)
    assert np.abs(np.asarray(undelayed.info["sim"].q[0] - undelayed.info["sim"].q[1])).max() > 1e-3


def test_rolling_friction_force_pushes_a_moving_board(pair, step_fn):
    glide = take(pair, [0, 0])
    qvel = glide.pipeline_state.qvel.at[:, 0].set(1.0)
    dr = glide.info["dr"].replace(rolling_force=jnp.array([0.0, 25.0]))
    out = step_fn(with_info(glide.replace(pipeline_state=glide.pipeline_state.replace(qvel=qvel)), dr=dr),
                  jnp.tile(jnp.asarray(GLIDE_ACTION), (2, 1)))
    gain = float(out.info["sim"].deck_linvel[1, 0] - out.info["sim"].deck_linvel[0, 0])
    # 25 N on the ~16-19 kg robot + board for 0.02 s: about 0.03 m/s
    assert 0.01 < gain < 0.06, gain


def test_push_kick_and_command_resampling_happen_on_schedule(env, pair, step_fn):
    cfg = env.config
    push_at = int(round(cfg.push_interval_s / cfg.control_dt)) - 1
    resample_at = int(round(cfg.cmd_resample_s / cfg.control_dt)) - 1
    glide = take(pair, [0, 0])
    action = jnp.tile(jnp.asarray(GLIDE_ACTION), (2, 1))
    out = step_fn(with_info(glide, step=jnp.array([push_at, 0], jnp.int32)), action)
    kick = np.asarray(out.info["sim"].base_linvel[0, :2] - out.info["sim"].base_linvel[1, :2])
    assert 0.05 < np.abs(kick).max() <= cfg.push_max_vel + 0.05, kick
    out = step_fn(with_info(glide, step=jnp.array([resample_at, 0], jnp.int32)), action)
    assert not np.allclose(out.info["command"][0], glide.info["command"][0])
    np.testing.assert_array_equal(np.asarray(out.info["command"][1]), np.asarray(glide.info["command"][1]))


def test_noise_off_actor_frame_equals_clean_frame(pair, step_fn):
    out = step_fn(pair, jnp.zeros((2, 12)))
    frame = np.asarray(out.obs["actor"][:, -1])
    clean = np.asarray(out.obs["critic"][:, CRITIC_SLICES["clean_frame"]])
    for name in ("euler", "angvel", "gravity", "q", "qd"):
        np.testing.assert_allclose(frame[:, FRAME_SLICES[name]], clean[:, CLEAN_SLICES[name]], atol=1e-6)
    again = step_fn(pair, jnp.zeros((2, 12)))
    np.testing.assert_array_equal(np.asarray(again.obs["actor"]), np.asarray(out.obs["actor"]))


def test_noisy_reset_and_domain_randomisation():
    env = make("skateboard", rolling_friction=True)
    states = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(1), 4))
    frame = np.asarray(states.obs["actor"][:, -1])
    clean = np.asarray(states.obs["critic"][:, CRITIC_SLICES["clean_frame"]])
    assert not np.allclose(frame[:, FRAME_SLICES["q"]], clean[:, CLEAN_SLICES["q"]])
    dr, cfg = states.info["dr"], env.config
    ranges = {"friction": cfg.friction_range, "added_mass": cfg.added_mass_range,
              "kp_scale": cfg.motor_strength_range, "kd_scale": cfg.motor_strength_range,
              "rolling_force": cfg.rolling_force_range}
    for name, (lo, hi) in ranges.items():
        value = np.asarray(getattr(dr, name))
        assert np.all((value >= lo) & (value <= hi)), name
        assert np.unique(value.reshape(4, -1)[:, 0]).size == 4, f"{name} equal across envs"
    lo, hi = cfg.delay_substeps_range
    assert np.all((np.asarray(dr.delay_substeps) >= lo) & (np.asarray(dr.delay_substeps) <= hi))


def test_env_model_applies_domain_randomisation(env):
    dr = DRParams(friction=jnp.float32(1.7), added_mass=jnp.float32(2.0),
                  com_offset=jnp.array([0.01, -0.02, 0.0]), kp_scale=jnp.full(12, 1.1),
                  kd_scale=jnp.full(12, 0.9), delay_substeps=jnp.int32(2), rolling_force=jnp.float32(12.0),
                  step_height=jnp.float32(0.02))
    m, trunk = env.env_model(dr), env.idx.trunk
    np.testing.assert_array_equal(m.geom_pos, env.model.geom_pos)      # no step plate in this scene
    np.testing.assert_allclose(m.actuator_gainprm[:, 0], 44.0, rtol=1e-6)
    np.testing.assert_allclose(m.actuator_biasprm[:, 1], -44.0, rtol=1e-6)
    np.testing.assert_allclose(m.actuator_biasprm[:, 2], -0.9, rtol=1e-6)
    np.testing.assert_allclose(m.pair_friction[:, :2], 1.7)
    assert float(m.body_mass[trunk]) == pytest.approx(6.204 + 2.0)
    np.testing.assert_allclose(m.body_ipos[trunk] - env.model.body_ipos[trunk], [0.01, -0.02, 0.0], atol=1e-7)


def test_every_scene_builds_for_mjx():
    for scene in ("slope", "step", "uneven"):
        env = SkateboardEnv(EnvConfig(scene=scene))
        assert env.idx.force_other.shape[1] == env.mj_model.ngeom


def test_bad_input_gives_clear_errors(env, pair):
    with pytest.raises(ValueError, match="unknown env 'nope'.*skateboard"):
        make("nope")
    with pytest.raises(ValueError, match="unknown env 'toy_nope'"):
        make("toy_nope")
    with pytest.raises(ConfigError, match="unknown EnvConfig key 'bogus'"):
        make("skateboard", bogus=1)
    with pytest.raises(ConfigError, match="sim_dt"):
        make("skateboard", sim_dt=-0.01)
    with pytest.raises(ConfigError, match="unknown scene"):
        make("skateboard", scene="moon")
    one = take(pair, 0)
    with pytest.raises(ValueError, match=r"action must have shape \(12,\)"):
        env.step(one, jnp.zeros(11))


def test_bench_cli_rejects_bad_arguments(capsys):
    from dhal_jax import bench
    assert bench.main(["env", "--envs", "0"]) == 2
    assert capsys.readouterr().err == "error: --envs and --steps must be >= 1\n"
    assert bench.main(["nope"]) == 2       # an unknown benchmark: one line, no usage block
    assert capsys.readouterr().err.startswith("error: argument benchmark: invalid choice: 'nope'")
    assert bench.main(["env", "--scene", "moon", "--envs", "1", "--steps", "1"]) == 2
    assert "unknown scene 'moon'" in capsys.readouterr().err
    assert bench.main(["env", "--envs", "1", "--steps", "1", "solver_iterations=0"]) == 2
    assert "solver_iterations must be >= 1" in capsys.readouterr().err
    assert bench.main(["env", "--envs", "1", "--steps", "1", "wheels=9"]) == 2
    assert "unknown key 'wheels'" in capsys.readouterr().err
    assert bench.main(["env", "--envs", "1", "--steps", "1", "solver=pgs"]) == 2
    assert "unknown solver 'pgs'" in capsys.readouterr().err


def test_solver_settings_reach_the_model():
    import mujoco
    from dhal_jax.envs.sim import load_scene

    model = load_scene(EnvConfig(solver="cg", solver_iterations=6, solver_ls_iterations=3))
    assert model.opt.solver == mujoco.mjtSolver.mjSOL_CG
    assert (model.opt.iterations, model.opt.ls_iterations) == (6, 3)
    assert load_scene(EnvConfig()).opt.solver == mujoco.mjtSolver.mjSOL_NEWTON


def test_contact_pairs_off_leave_the_rest_of_the_world_as_it_was():
    """Dropped pairs leave the model (and MJX's fixed constraint rows: 4 pyramid edges per
    contact); while they do not touch, the world steps exactly as before; unknown names fail."""
    import mujoco
    from dhal_jax.config_utils import parse_value
    from dhal_jax.envs.mjx_quiet import mjx
    from dhal_jax.envs.sim import load_scene

    calves = parse_value("FR_calf-deck, RR_calf-deck,RL_calf-deck", EnvConfig().contact_pairs_off)
    assert calves == ("FR_calf-deck", "RR_calf-deck", "RL_calf-deck")
    full, lean = load_scene(EnvConfig()), load_scene(EnvConfig(contact_pairs_off=calves))
    assert lean.npair == full.npair - 3 and "FR_calf-deck" not in {lean.pair(i).name for i in range(lean.npair)}
    rows = [mjx.make_data(m)._impl.efc_type.shape[0] for m in (full, lean)]
    assert rows[0] - rows[1] == 3 * 4
    qpos = []
    for m in (full, lean):
        d = mujoco.MjData(m)
        mujoco.mj_resetDataKeyframe(m, d, 0)
        mujoco.mj_step(m, d, 100)                  # holding the keyframe's pose
        qpos.append(d.qpos.copy())
    np.testing.assert_array_equal(qpos[0], qpos[1])
    with pytest.raises(ConfigError, match="has no contact pair trunk-deck"):
        load_scene(EnvConfig(contact_pairs_off=("trunk-deck",)))
    with pytest.raises(ConfigError, match="contact pair names"):
        EnvConfig(contact_pairs_off=(1,))
    with pytest.raises(ConfigError, match="contact pair names"):
        EnvConfig(contact_pairs_off="trunk-floor")


def test_failure_reports_its_cause(env, pair, step_fn):
    """Env 0 rolled 1.4 rad (robot and the board on its FL ball joint, lifted clear of the
    ground): a trunk- and board-tilt failure, headings still equal; env 1 runs on."""
    r = env.idx.root_qpos
    qpos = pair.pipeline_state.qpos.at[0, r + 2].add(0.5).at[0, r + 3:r + 7].set(quat(1.4, 0.0, 0.0))
    out = step_fn(pair.replace(pipeline_state=pair.pipeline_state.replace(qpos=qpos)), jnp.zeros((2, 12)))
    np.testing.assert_array_equal(np.asarray(out.done), [1.0, 0.0])
    np.testing.assert_array_equal(np.asarray(out.info["truncation"]), [0.0, 0.0])
    got = {c: np.asarray(out.metrics[f"termination/{c}"]).tolist() for c in CAUSES}
    assert got == {"trunk_tilt": [1.0, 0.0], "board_tilt": [1.0, 0.0], "yaw_diff": [0.0, 0.0]}
    assert float(out.metrics["physics_fault"][0]) == 0.0

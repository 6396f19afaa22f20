"""Sim-to-sim transfer: run a trained policy in C MuJoCo (``mujoco.mj_step``, no MJX).

    python -m dhal_jax.sim2sim --checkpoint RUN --scenario all --episodes 5 --out sim2sim.json

The same scene file and scenario configs as ``dhal_jax.eval``, stepped by C MuJoCo with the
world's control loop (paper Sec. III-C): per control step, ``decimation`` physics steps of
the leg position servos tracking ``q_default + 0.25 a`` (with the action delay of the
scenario's DR parameters) and the rolling-friction force on the deck, trunk-velocity kicks in
the disturbance scenario. A ``SimFrame`` is read off ``mjData`` (``frame_from_mjdata``: the
same quantities as ``envs.sim.read_frame`` reads off ``mjx.Data``; contact normal forces
from ``mj_contactForce``, summed per foot/wheel like the MJX world) and the observations,
contacts, phase and termination come from the world's own functions (``envs.observations``,
``envs.contacts``, ``envs.phase``, ``envs.termination``), with sensor noise. The policy is the
deterministic deployment policy. Reports the metrics of ``dhal_jax.eval.summarize``.
"""

import functools
import sys

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from dhal_jax.cli import DEFAULT_COMMAND
from dhal_jax.envs import robot
from dhal_jax.envs.commands import sample_command
from dhal_jax.envs.contacts import contacts_init, detect_contacts
from dhal_jax.envs.observations import actor_frame, clean_frame, critic_obs, fill_history, push_history
from dhal_jax.envs.phase import phase_init, phase_step, phase_value
from dhal_jax.envs.randomization import rolling_friction_force, sample_dr
from dhal_jax.envs.sim import SceneIndex, load_scene
from dhal_jax.envs.skateboard import RESET_KEYS
from dhal_jax.envs.terrain import HeightField, ground_under_feet
from dhal_jax.envs.termination import CAUSES, termination_causes
from dhal_jax.envs.types import SimFrame
from dhal_jax.eval import check_episodes, parser, run_cli, scenario_config, summarize
from dhal_jax.learner import act
from dhal_jax.runtime import configure_process


def _rotate_inverse(quat, v):
    """v expressed in the frame of ``quat`` (w, x, y, z)."""
    inv = np.empty(4)
    mujoco.mju_negQuat(inv, np.asarray(quat, np.float64))
    out = np.empty(3)
    mujoco.mju_rotVecQuat(out, np.asarray(v, np.float64), inv)
    return out


def contact_forces(model, data, idx: SceneIndex) -> np.ndarray:
    """(16,) normal forces: foot-deck 4 | foot-ground 4 | wheel-ground 4 | collisions 4."""
    forces = np.zeros(len(idx.force_geom))
    wrench = np.zeros(6)
    for i in range(data.ncon):
        contact = data.contact[i]
        g1, g2 = contact.geom1, contact.geom2
        hit = ((idx.force_geom == g1) & idx.force_other[:, g2]) | ((idx.force_geom == g2) & idx.force_other[:, g1])
        if hit.any():
            mujoco.mj_contactForce(model, data, i, wrench)
            forces[hit] += wrench[0]
    return forces


def deck_linvel(data, idx: SceneIndex) -> np.ndarray:
    """World-frame velocity of the deck frame origin (``envs.sim.body_linvel`` for mjData)."""
    cvel = data.cvel[idx.deck]
    return cvel[3:] + np.cross(cvel[:3], data.xpos[idx.deck] - data.subtree_com[idx.trunk])


def frame_from_mjdata(model, data, idx: SceneIndex) -> SimFrame:
    """The SimFrame of a C MuJoCo state (float32 numpy; same fields as ``read_frame``)."""
    v = idx.root_dof
    forces = contact_forces(model, data, idx)
    parts = dict(
        base_pos=data.xpos[idx.trunk], base_quat=data.xquat[idx.trunk],
        base_linvel=data.qvel[v:v + 3], base_angvel=data.qvel[v + 3:v + 6],
        q=data.qpos[idx.joint_qpos], qd=data.qvel[idx.joint_dof], tau=data.actuator_force,
        deck_pos=data.xpos[idx.deck], deck_quat=data.xquat[idx.deck], deck_linvel=deck_linvel(data, idx),
        feet_pos=data.geom_xpos[idx.feet], targets_pos=data.site_xpos[idx.targets],
        foot_board_force=forces[0:4], foot_ground_force=forces[4:8],
        wheel_ground_force=forces[8:12], collision_force=forces[12:16])
    return SimFrame(**{k: np.array(x, np.float32) for k, x in parts.items()})


def apply_dr(model, base, idx: SceneIndex, dr) -> None:
    """Write one episode's DR parameters into ``model`` (from the unrandomised copy ``base``),
    as ``SkateboardEnv.env_model`` does for MJX."""
    kp = robot.KP * np.asarray(dr.kp_scale)
    kd = robot.KD * np.asarray(dr.kd_scale)
    model.actuator_gainprm[:, 0] = kp
    model.actuator_biasprm[:, 1] = -kp
    model.actuator_biasprm[:, 2] = -kd
    model.pair_friction[:, :2] = float(dr.friction)
    model.body_mass[idx.trunk] = base.body_mass[idx.trunk] + float(dr.added_mass)
    model.body_ipos[idx.trunk] = base.body_ipos[idx.trunk] + np.asarray(dr.com_offset)
    if idx.plate is not None:           # the course scene's box step
        plate, half = idx.plate
        model.geom_pos[plate, 2] = float(dr.step_height) - half


def _observe(cfg, terrain, sim, contacts, phase, command, last_action, dr, key, history):
    """Contacts, observations and failure causes of a new SimFrame (the world's functions;
    ``terrain``: the floor's ``HeightField`` or None, as in ``SkateboardEnv``)."""
    contacts = detect_contacts(sim, contacts, cfg)
    pv = phase_value(phase, command, cfg)
    frame = actor_frame(sim, command, last_action, pv, key, cfg)
    history = fill_history(frame, cfg.history_len) if history is None else push_history(history, frame)
    ground = ground_under_feet(terrain, sim.feet_pos)
    obs = {"actor": history, "critic": critic_obs(sim, command, last_action, pv, contacts, dr, phase, ground),
           "dynamics": jnp.concatenate([clean_frame(sim, pv), contacts.free_feet])}
    return obs, contacts, termination_causes(sim, cfg)


@functools.lru_cache(maxsize=8)
def _jitted(cfg, learner_config):
    """Jitted reset-observation, step-observation, phase, policy and rolling-force functions."""
    terrain = HeightField.of_floor(load_scene(cfg))
    reset_obs = jax.jit(lambda *a: _observe(cfg, terrain, *a, None))
    step_obs = jax.jit(functools.partial(_observe, cfg, terrain))
    phase = jax.jit(lambda ps, command: phase_step(ps, command, cfg.control_dt, cfg))
    policy = jax.jit(lambda params, obs: act(params, obs, jax.random.PRNGKey(0), learner_config,
                                              deterministic=True))
    rolling = jax.jit(lambda q, v, f: rolling_friction_force(q, v, f, cfg.rolling_speed_threshold))
    return reset_obs, step_obs, phase, policy, rolling


class CWorld:
    """The skateboard scene in C MuJoCo with the world's control loop (module docstring)."""

    def __init__(self, cfg, on_substep=None):
        self.cfg = cfg
        self.on_substep = on_substep        # called with (model, data) after every mj_step
        self.base = load_scene(cfg)
        self.model = load_scene(cfg)
        self.data = mujoco.MjData(self.model)
        self.idx = SceneIndex.build(self.model)
        self.push_steps = max(1, int(round(cfg.push_interval_s / cfg.control_dt)))

    def reset(self, key_name: str, dr) -> SimFrame:
        apply_dr(self.model, self.base, self.idx, dr)
        key = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_KEY, key_name)
        mujoco.mj_resetDataKeyframe(self.model, self.data, key)
        mujoco.mj_forward(self.model, self.data)
        return frame_from_mjdata(self.model, self.data, self.idx)

    def step(self, prev_target, target, delay: int, rolling_fn, rolling_force, kick) -> SimFrame:
        """One control step: optional trunk kick, then ``decimation`` physics steps."""
        d, m, deck = self.data, self.model, self.idx.deck
        d.qvel[self.idx.root_dof:self.idx.root_dof + 2] += kick
        for i in range(self.cfg.decimation):
            d.ctrl[:] = prev_target if i < delay else target
            force = rolling_fn(d.xquat[deck], deck_linvel(d, self.idx), rolling_force)
            d.xfrc_applied[deck, :3] = np.asarray(force)
            mujoco.mj_step(m, d)
            if self.on_substep is not None:
                self.on_substep(m, d)
        return frame_from_mjdata(m, d, self.idx)


def run_episode(world: CWorld, params, learner_config, key, num_steps: int) -> dict:
    """One deterministic episode; records (T, ...) in the fields ``eval.summarize`` reads."""
    cfg = world.cfg
    reset_obs, step_obs, phase_fn, policy, rolling = _jitted(cfg, learner_config)
    k_pose, k_cmd, k_dr, k_obs, key = jax.random.split(key, 5)
    glide = bool(jax.random.uniform(k_pose) < cfg.glide_reset_fraction)
    dr = sample_dr(k_dr, cfg)
    command = sample_command(k_cmd, cfg)
    period = jnp.float32(cfg.cycle_period_s)
    phase = phase_init(period, 0.0 if glide else cfg.cycle_period_s / 4, command, cfg)
    sim = world.reset(RESET_KEYS[0 if glide else 1], dr)
    obs, contacts, _ = reset_obs(sim, contacts_init(), phase, command, jnp.zeros(12, jnp.float32), dr, k_obs)
    target = np.asarray(robot.GLIDE_POSE if glide else robot.DEFAULT_POSE, np.float64)
    initial_pos = np.asarray(sim.base_pos)
    rows = []
    for t in range(num_steps):
        action, info = policy(params, {"actor": obs["actor"], "critic": obs["critic"]})
        action = np.asarray(action, np.float64)
        prev_target, target = target, robot.DEFAULT_POSE + robot.ACTION_SCALE * action
        key, k_obs, k_push = jax.random.split(key, 3)
        kick = np.zeros(2)
        if cfg.push_robots and (t + 1) % world.push_steps == 0:      # SkateboardEnv._push
            kick = np.asarray(jax.random.uniform(k_push, (2,), jnp.float32, -cfg.push_max_vel,
                                                 cfg.push_max_vel))
        sim = world.step(prev_target, target, int(dr.delay_substeps), rolling, dr.rolling_force, kick)
        finite = all(np.all(np.isfinite(x)) for x in jax.tree.leaves(sim))
        phase = phase_fn(phase, command)
        obs, contacts, causes = step_obs(sim, contacts, phase, command, jnp.asarray(action, jnp.float32),
                                         dr, k_obs, obs["actor"])
        causes = [finite and bool(causes[c]) for c in CAUSES] + [not finite]
        failed = any(causes)
        timeout = t + 1 >= num_steps
        rows.append({
            "time": (t + 1) * cfg.control_dt, "base_pos": sim.base_pos,
            "base_linvel_body": _rotate_inverse(sim.base_quat, sim.base_linvel),
            "base_linvel": sim.base_linvel, "base_angvel": sim.base_angvel,
            "deck_pos": sim.deck_pos, "deck_quat": sim.deck_quat,
            "wheel_contact": np.asarray(contacts.wheels),
            "command": np.asarray(command), "glide_indicator": float(phase.glide),
            "push_indicator": float(phase.push), "mode": int(info["mode"]),
            "mode_probs": np.asarray(info["mode_probs"]),
            "foot_board_contact": np.asarray(contacts.on_board),
            "foot_ground_contact": np.asarray(contacts.ground),
            "done": float(failed or timeout), "truncation": float(timeout and not failed),
            "failure_causes": np.asarray(causes, np.float32)})
        if failed:
            break
    rows += [dict(rows[-1], time=(t + 1) * cfg.control_dt) for t in range(len(rows), num_steps)]
    rec = {k: np.stack([np.asarray(r[k]) for r in rows]) for k in rows[0]}
    return {"initial_base_pos": initial_pos, "records": rec}


def evaluate_c(params, learner_config, base_env_config, scenario: str, episodes: int = 5,
               seed: int = 0, seconds=None, cycle_period=None, command=DEFAULT_COMMAND,
               on_substep=None, progress=None) -> dict:
    """``eval.summarize`` of ``episodes`` C MuJoCo episodes of ``scenario`` (``on_substep``:
    see ``CWorld``; ``progress(done, episodes)`` is called after each episode)."""
    check_episodes(episodes)
    cfg = scenario_config(base_env_config, scenario, seconds, cycle_period, command)
    world = CWorld(cfg, on_substep)
    params = jax.tree.map(lambda x: jnp.asarray(np.asarray(x, np.float32)), params)
    keys = jax.random.split(jax.random.PRNGKey(seed), episodes)
    runs = []
    for k in keys:
        runs.append(run_episode(world, params, learner_config, k, cfg.episode_steps))
        if progress is not None:
            progress(len(runs), episodes)
    initial = {"base_pos": np.stack([r["initial_base_pos"] for r in runs])}
    rec = {k: np.stack([r["records"][k] for r in runs]) for k in runs[0]["records"]}
    summary = summarize(initial, rec)
    summary["simulator"] = f"mujoco {mujoco.__version__} (C, mj_step)"
    return summary


def main(argv=None) -> int:
    configure_process()     # XLA flags, before JAX starts a backend
    p = parser("python -m dhal_jax.sim2sim")
    p.description = "Run a policy in C MuJoCo (no MJX) and report the eval metrics."
    return run_cli(argv, p, evaluate_c)


if __name__ == "__main__":
    sys.exit(main())

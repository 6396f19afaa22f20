"""The MJX skateboard world: ``SkateboardEnv.reset/step`` (paper Sec. III-C, Fig. 3 "world").

One env per call (``jax.vmap`` for a batch). A control step (50 Hz) is ``cfg.decimation``
physics substeps of ``mjx.step``; in each substep:

- the joint target is the previous action's target for the first ``dr.delay_substeps``
  substeps (action delay), then ``q_default + 0.25 a`` (robot.ACTION_SCALE);
- the leg position servos (mjcf/go1.xml, Kp 40 / Kd 1 scaled per env by the motor strengths,
  torques clipped to the effort limits) track it;
- the rolling-friction force (``randomization.rolling_friction_force``) acts on the deck.

Every ``push_interval_s`` the trunk gets a random horizontal velocity kick (+-push_max_vel);
every ``cmd_resample_s`` a new command. Domain randomisation (``randomization.DRParams``,
sampled at reset and kept in ``info["dr"]``) enters through a per-env ``mjx.Model``
(``env_model``): friction of every contact pair, trunk mass and COM, servo gains.

Episodes end on failure (``termination.termination_causes``, each cause reported as the
0/1 metric ``termination/<cause>`` of the failing step), on a physics fault (``fault``: a
non-finite state, or a blown-up one, |qvel| above ``fault_max_qvel`` or a body coordinate
beyond ``fault_max_position``; that env alone is reset, ``metrics["physics_fault"]`` = 1,
the step earns nothing and is no tilt failure, and the trainer gives it weight 0 in every
loss, ``training.update``), or on timeout (``info["truncation"]`` = 1: PPO
bootstraps with ``info["terminal_critic"]``). Ended envs restart from a fresh ``reset``;
``reward``, ``done``, ``metrics`` and ``obs["dynamics"]`` stay those of the ended step.

Reset: with probability ``glide_reset_fraction`` the ``glide`` keyframe (all feet on the
deck, deck level), else the ``push`` keyframe; the push start begins its cycle clock at
T/4 (phase 1, the push half of the cycle). ``start`` (the trainer's first reset of a batch)
enters that first episode at a random step. On a scene with start pads (``terrain.spawn_pads``,
the rough and course scenes) and ``spawn_pads`` on, each reset also picks one of the pads at random and
the robot and board start on it: the keyframe shifted by the pad's x, y and z, heading +x as
everywhere. The ground height of the critic's feet heights and of push/feet_distance is the
floor's height field under each foot where the scene has one (``terrain.HeightField``), else 0.
The course scene's box step (``terrain.step_plate``) stands ``dr.step_height`` above the
ground in each env's model (``env_model``).

Metric ``touching_contacts`` is the most contact slots that touched in one substep of the
step; with ``max_contacts`` K > 0, ``contacts_at_limit`` is 1 where it reached K (MJX then
may have dropped a touching contact: the only case in which the limit changes the world).
"""

import jax
import jax.numpy as jnp
import mujoco
from dhal_jax.envs.mjx_quiet import mjx

from dhal_jax.config_utils import replace_checked
from dhal_jax.envs import robot
from dhal_jax.envs.commands import sample_command
from dhal_jax.envs.config import EnvConfig
from dhal_jax.envs.contacts import contacts_init, detect_contacts
from dhal_jax.envs.observations import (CLEAN_FRAME_SIZE, CRITIC_SIZE, CRITIC_SLICES, FRAME_SIZE, actor_frame,
                                        clean_frame, critic_obs, fill_history, push_history)
from dhal_jax.envs.phase import phase_init, phase_step, phase_value
from dhal_jax.envs.randomization import rolling_friction_force, sample_dr
from dhal_jax.envs.rewards import GROUPS, TERM_WEIGHTS, compute_rewards
from dhal_jax.envs.sim import (SceneIndex, at_contact_limit, body_linvel, load_scene, read_frame,
                              touching_contacts)
from dhal_jax.envs.terrain import HeightField, ground_under_feet, spawn_pads
from dhal_jax.envs.termination import CAUSES, any_failure, termination_causes
from dhal_jax.envs.types import ObsSpec, State

#: Keyframes of mjcf/go1.xml used at reset, in this order (index 0 = glide).
RESET_KEYS = ("glide", "push")


def keyframe_data(mj_model: mujoco.MjModel, name: str, offset=None) -> mujoco.MjData:
    """C MuJoCo data at keyframe ``name``, its root moved by ``offset`` (x, y, z) if given,
    forwarded (positions, contacts, forces)."""
    key = mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_KEY, name)
    if key < 0:
        raise ValueError(f"scene model has no keyframe {name!r}")
    data = mujoco.MjData(mj_model)
    mujoco.mj_resetDataKeyframe(mj_model, data, key)
    if offset is not None:
        root = mj_model.jnt_qposadr[mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_JOINT, "root")]
        data.qpos[root:root + 3] += offset
    mujoco.mj_forward(mj_model, data)
    return data


def _stack(trees):
    return jax.tree.map(lambda *x: jnp.stack(x), *trees)


def _select(flag, a, b):
    """``a`` where ``flag`` else ``b``, leaf by leaf."""
    return jax.tree.map(lambda x, y: jnp.where(flag, x, y), a, b)


def _finite(tree):
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in jax.tree.leaves(tree)
                              if jnp.issubdtype(x.dtype, jnp.floating)]))


class SkateboardEnv:
    """Go1 on a skateboard in MJX (see module docstring). ``config``: EnvConfig."""

    def __init__(self, config: EnvConfig = EnvConfig()):
        self.config = config
        self.mj_model = load_scene(config)
        self.model = mjx.put_model(self.mj_model)
        self.idx = SceneIndex.build(self.mj_model)
        linvel = CRITIC_SLICES["base_linvel"]
        self.obs_spec = ObsSpec(history=config.history_len, frame=FRAME_SIZE, critic=CRITIC_SIZE,
                                dynamics=CLEAN_FRAME_SIZE, contacts=len(robot.FREE_FEET),
                                action=robot.NUM_JOINTS, velocity_start=linvel.start,
                                velocity_size=linvel.stop - linvel.start)
        # start pads (P, 3) or None; the reset poses are (2, ...) without pads, else (P, 2, ...)
        self.pads = spawn_pads(self.mj_model) if config.spawn_pads else None
        self.terrain = HeightField.of_floor(self.mj_model)
        self.plate = self.idx.plate                 # (geom, half height) or None

        def poses(offset=None):
            return _stack([mjx.put_data(self.mj_model, keyframe_data(self.mj_model, k, offset))
                           for k in RESET_KEYS])

        self._poses = poses() if self.pads is None else _stack([poses(p) for p in self.pads])
        self._push_steps = max(1, int(round(config.push_interval_s / config.control_dt)))
        self._cmd_steps = max(1, int(round(config.cmd_resample_s / config.control_dt)))

    # --- physics ---
    def env_model(self, dr) -> mjx.Model:
        """The mjx.Model of one env with its randomised fields (``dr``: DRParams)."""
        m, trunk = self.model, self.idx.trunk
        kp = robot.KP * dr.kp_scale
        kd = robot.KD * dr.kd_scale
        fields = {}
        if self.plate is not None:      # the course's box step, its top dr.step_height up
            plate, half = self.plate
            fields["geom_pos"] = m.geom_pos.at[plate, 2].set(dr.step_height - half)
        return m.replace(
            actuator_gainprm=m.actuator_gainprm.at[:, 0].set(kp),
            actuator_biasprm=m.actuator_biasprm.at[:, 1].set(-kp).at[:, 2].set(-kd),
            pair_friction=m.pair_friction.at[:, :2].set(dr.friction),
            body_mass=m.body_mass.at[trunk].add(dr.added_mass),
            body_ipos=m.body_ipos.at[trunk].add(dr.com_offset),
            **fields,
        )

    def _substep(self, model, d, i, prev_target, target, dr):
        """One physics step with the delayed joint target and the rolling-friction force."""
        deck = self.idx.deck
        ctrl = jnp.where(i < dr.delay_substeps, prev_target, target)
        force = rolling_friction_force(d.xquat[deck], body_linvel(d, deck, self.idx.trunk),
                                       dr.rolling_force, self.config.rolling_speed_threshold)
        xfrc = d.xfrc_applied.at[deck, :3].set(force)
        return mjx.step(model, d.replace(ctrl=ctrl, xfrc_applied=xfrc))

    def physics(self, d, dr, prev_target, target):
        """``cfg.decimation`` substeps of the per-env model (a ``lax.scan``); returns the data
        and the most contact slots that touched in one substep (``touching_contacts``)."""
        model = self.env_model(dr)

        def body(d, i):
            d = self._substep(model, d, i, prev_target, target, dr)
            return d, touching_contacts(d)

        d, touching = jax.lax.scan(body, d, jnp.arange(self.config.decimation))
        return d, jnp.max(touching)

    def fault(self, d, sim) -> jax.Array:
        """A physics fault after a step: a non-finite state, or one blown up beyond any motion
        of the robot and board (``fault_max_qvel``, ``fault_max_position``)."""
        cfg = self.config
        blown = ((jnp.max(jnp.abs(d.qvel)) > cfg.fault_max_qvel)
                 | (jnp.max(jnp.abs(d.xpos)) > cfg.fault_max_position))
        return ~(_finite(d.qpos) & _finite(d.qvel) & _finite(sim)) | blown

    def _push(self, d, step, key):
        """Random horizontal trunk-velocity kick every ``push_interval_s`` (domain rand.)."""
        cfg = self.config
        kick = jax.random.uniform(key, (2,), jnp.float32, -cfg.push_max_vel, cfg.push_max_vel)
        now = cfg.push_robots & ((step + 1) % self._push_steps == 0)
        v = self.idx.root_dof
        return d.replace(qvel=d.qvel.at[v:v + 2].add(jnp.where(now, kick, 0.0)))

    # --- observations ---
    def ground_height(self, sim):
        """Ground z under each foot (4,), or 0.0 where the floor is no height field."""
        return ground_under_feet(self.terrain, sim.feet_pos)

    def _observe(self, sim, command, last_action, phase, contacts, dr, key, history=None):
        """(actor history, critic, dynamics target) of a SimFrame."""
        cfg = self.config
        pv = phase_value(phase, command, cfg)
        frame = actor_frame(sim, command, last_action, pv, key, cfg)
        actor = fill_history(frame, cfg.history_len) if history is None else push_history(history, frame)
        critic = critic_obs(sim, command, last_action, pv, contacts, dr, phase, self.ground_height(sim))
        dynamics = jnp.concatenate([clean_frame(sim, pv), contacts.free_feet])
        return actor, critic, dynamics

    def _metrics(self, terms, phase, command, physics_fault, episode_length, causes, touching):
        out = dict(terms)
        out.update(phase=phase_value(phase, command, self.config), glide_indicator=phase.glide,
                   push_indicator=phase.push, physics_fault=physics_fault, episode_length=episode_length,
                   touching_contacts=touching, contacts_at_limit=at_contact_limit(touching, self.config.max_contacts))
        out.update({f"termination/{c}": causes[c] for c in CAUSES})
        return {k: jnp.asarray(v, jnp.float32) for k, v in out.items()}

    # --- interface ---
    def reset(self, key) -> State:
        """A fresh episode (see module docstring)."""
        return self._reset(key, jnp.int32(0))

    def start(self, key) -> State:
        """A fresh episode entered at a random control step of its length (clock, phase,
        command resampling and timeout all advanced): a batch started at once then does not
        switch phases, resample commands and time out in lockstep (the reference's trainer
        does the same: legged_gym's ``init_at_random_ep_len``). Later episodes start at 0."""
        k_reset, k_step = jax.random.split(key)
        return self._reset(k_reset, jax.random.randint(k_step, (), 0, self.config.episode_steps))

    def _reset(self, key, first_step) -> State:
        cfg = self.config
        k_pose, k_cmd, k_dr, k_obs, k_next = jax.random.split(key, 5)
        glide = jax.random.uniform(k_pose) < cfg.glide_reset_fraction
        if self.pads is None:
            d = jax.tree.map(lambda x: jnp.where(glide, x[0], x[1]), self._poses)
        else:
            pad = jax.random.randint(jax.random.fold_in(k_pose, 1), (), 0, len(self.pads))
            d = jax.tree.map(lambda x: jnp.where(glide, x[pad, 0], x[pad, 1]), self._poses)
        target = jnp.where(glide, jnp.asarray(robot.GLIDE_POSE), jnp.asarray(robot.DEFAULT_POSE))
        command = sample_command(k_cmd, cfg)
        period = jnp.float32(cfg.cycle_period_s)
        clock = jnp.where(glide, 0.0, period / 4) + first_step * jnp.float32(cfg.control_dt)
        phase = phase_init(period, clock, command, cfg)
        dr = sample_dr(k_dr, cfg)
        sim = read_frame(d, self.idx)
        contacts = detect_contacts(sim, contacts_init(), cfg)
        last_action = jnp.zeros(robot.NUM_JOINTS, jnp.float32)
        actor, critic, dynamics = self._observe(sim, command, last_action, phase, contacts, dr, k_obs)
        zero = jnp.float32(0.0)
        terms = {name: zero for name in TERM_WEIGHTS}     # no reward before the first step
        info = {"truncation": zero, "terminal_critic": critic, "rng": k_next,
                "step": jnp.asarray(first_step, jnp.int32), "command": command, "last_action": last_action,
                "target": target, "phase": phase, "contacts": contacts, "dr": dr, "sim": sim}
        return State(pipeline_state=d, obs={"actor": actor, "critic": critic, "dynamics": dynamics},
                     reward={g: zero for g in GROUPS}, done=zero,
                     metrics=self._metrics(terms, phase, command, zero, info["step"].astype(jnp.float32),
                                           {c: zero for c in CAUSES}, zero),
                     info=info)

    def step(self, state: State, action) -> State:
        """One control step of one env; ``action`` (12,) in [-3, 3]. Auto-resets ended episodes."""
        if action.shape != (robot.NUM_JOINTS,):
            raise ValueError(f"action must have shape ({robot.NUM_JOINTS},) per env, got {action.shape}")
        cfg, info = self.config, state.info
        action = jnp.clip(action.astype(jnp.float32), -robot.ACTION_BOUND, robot.ACTION_BOUND)
        rng, k_reset, k_push, k_cmd, k_obs = jax.random.split(info["rng"], 5)
        fresh = self.reset(k_reset)
        step = info["step"] + 1

        target = jnp.asarray(robot.DEFAULT_POSE) + robot.ACTION_SCALE * action
        d = self._push(state.pipeline_state, info["step"], k_push)
        with jax.named_scope("physics"):
            d, touching = self.physics(d, info["dr"], info["target"], target)
        sim = read_frame(d, self.idx)
        bad = self.fault(d, sim)
        sim = _select(bad, fresh.info["sim"], sim)

        command = info["command"]
        contacts = detect_contacts(sim, info["contacts"], cfg)
        phase = phase_step(info["phase"], command, cfg.control_dt, cfg)
        reward, terms = compute_rewards(sim, info["sim"], action, info["last_action"], contacts,
                                        phase, command, cfg, cfg.rewards, cfg.control_dt,
                                        self.ground_height(sim))
        # a blown-up step earns nothing (its frame is the reset keyframe's, not the robot's)
        reward = {g: jnp.where(bad, 0.0, r) for g, r in reward.items()}
        causes = {c: v & ~bad for c, v in termination_causes(sim, cfg).items()}
        failed = any_failure(causes) | bad
        timeout = step >= cfg.episode_steps
        done = failed | timeout

        # no resample on an ending step: terminal_critic (the timeout bootstrap) keeps the
        # command the episode ran with; ended envs take the fresh reset's command anyway
        resample = (step % self._cmd_steps == 0) & ~done
        command = jnp.where(resample, sample_command(k_cmd, cfg), command)
        actor, critic, dynamics = self._observe(sim, command, action, phase, contacts, info["dr"],
                                                k_obs, state.obs["actor"])
        new_info = {"truncation": (timeout & ~failed).astype(jnp.float32), "terminal_critic": critic,
                    "rng": rng, "step": step, "command": command, "last_action": action,
                    "target": target, "phase": phase, "contacts": contacts, "dr": info["dr"],
                    "sim": sim}
        carried = ("step", "command", "last_action", "target", "phase", "contacts", "dr", "sim")
        for name in carried:
            new_info[name] = _select(done, fresh.info[name], new_info[name])
        obs = {"actor": jnp.where(done, fresh.obs["actor"], actor),
               "critic": jnp.where(done, fresh.obs["critic"], critic), "dynamics": dynamics}
        metrics = self._metrics(terms, phase, info["command"], bad.astype(jnp.float32),
                                step.astype(jnp.float32), causes, touching)
        return State(pipeline_state=_select(done, fresh.pipeline_state, d), obs=obs,
                     reward={g: jnp.asarray(reward[g], jnp.float32) for g in GROUPS},
                     done=done.astype(jnp.float32), metrics=metrics, info=new_info)


def make_skateboard(**overrides) -> SkateboardEnv:
    """``SkateboardEnv`` with ``EnvConfig`` field overrides (ConfigError on a bad key/value)."""
    return SkateboardEnv(replace_checked(EnvConfig(), **overrides))

"""Synthetic rollouts (numpy arrays in ``ROLLOUT_FIELDS`` layout) for the tool tests."""

import numpy as np

from dhal_jax.io.record import DYNAMICS_NAMES, ROLLOUT_FIELDS


def flat_model():
    """The flat scene's ``mujoco.MjModel`` (robot, board, ground plane)."""
    import mujoco

    from dhal_jax.resources import mjcf_path

    return mujoco.MjModel.from_xml_path(str(mjcf_path("scene_flat.xml")))


def synthetic_rollout(length: int = 40, num_modes: int = 3, seed: int = 0, dt: float = 0.02,
                      model=None) -> dict:
    """A random rollout of ``length`` steps; the mode cycles so every mode appears. ``qpos``
    (of ``model``, default ``flat_model()``) is the model's reference pose, jittered, with the
    trunk sliding forward."""
    model = flat_model() if model is None else model
    rng = np.random.default_rng(seed)
    out = {}
    for name, trailing in ROLLOUT_FIELDS.items():
        shape = (length,) + tuple({"K": num_modes, "nq": model.nq}.get(d, d) for d in trailing)
        out[name] = rng.normal(size=shape).astype(np.float32)
    out["time"] = (np.arange(length) * dt).astype(np.float64)
    out["qpos"] = np.tile(model.qpos0, (length, 1)) + 0.02 * out["qpos"]
    out["qpos"][:, 0] += np.linspace(0.0, 1.0, length)
    logits = rng.normal(size=(length, num_modes))
    out["mode_probs"] = (np.exp(logits) / np.exp(logits).sum(-1, keepdims=True)).astype(np.float32)
    out["mode"] = (np.arange(length) // 7 % num_modes).astype(np.int32)
    for key in ("foot_board_contact", "foot_ground_contact", "wheel_contact"):
        out[key] = (rng.random((length, 4)) > 0.5).astype(np.float32)
    out["done"] = np.zeros(length, np.float32)
    out["done"][-1] = 1.0
    assert out["predicted_dynamics"].shape[-1] == len(DYNAMICS_NAMES)
    return out


def fresh_params(obs_spec, cfg, seed: int = 0):
    """Freshly initialised (untrained) learner parameters, built under one jit (fast on CPU)."""
    import jax
    import jax.numpy as jnp

    from dhal_jax.learner import Params
    from dhal_jax.models.networks import DHALNetwork

    def init(key):
        history = jnp.zeros((1, obs_spec.history, obs_spec.frame), jnp.float32)
        critic = jnp.zeros((1, obs_spec.critic), jnp.float32)
        return DHALNetwork(obs_spec, cfg).init(key, history, critic)["params"]

    return Params(network=jax.jit(init)(jax.random.PRNGKey(seed)), obs_spec=obs_spec)


def small_learner_config():
    """A small learner (the paper's structure, narrower layers) for CPU tests of the tools."""
    from dhal_jax.learner import LearnerConfig

    return LearnerConfig(selector_hidden=(32,), actor_hidden=(32, 32), critic_hidden=(32,),
                         decoder_hidden=(32,), encoder_hidden=16)


def save_fake_checkpoint(run_dir, params, learner_config):
    """A run dir whose checkpoint holds ``params`` under a smoke-preset config (no training)."""
    import dataclasses

    import jax.numpy as jnp
    from flax import struct

    from dhal_jax.config import build_config
    from dhal_jax.io.checkpoints import Checkpointer
    from dhal_jax.learner import LearnerState
    from dhal_jax.training.loop import save_checkpoint

    @struct.dataclass
    class FakeTrainState:
        learner: LearnerState

    cfg = dataclasses.replace(build_config("smoke"), learner=learner_config)
    ts = FakeTrainState(LearnerState(params, {}, jnp.float32(0.0), jnp.int32(0)))
    ckpt = Checkpointer(run_dir / "checkpoints")
    save_checkpoint(ckpt, ts, cfg, 1)
    ckpt.close()
    return run_dir


def ideal_episode(length=200, distance=6.0, dt=0.05):
    """``(initial, records)`` of one ideal eval episode (leading axes (1, T)): glide, push,
    glide, push (50 steps each), travelling ``distance`` straight ahead on a level board with
    every wheel down, the trunk above the deck's centre at a steady speed."""
    from dhal_jax.criteria import DECK_CENTRE

    t = np.arange(length)
    push = (t // 50) % 2 == 1
    board = np.ones((length, 4), np.float32)
    board[push, 0] = 0.0          # FR
    board[push, 2] = 0.0          # RR
    pos = np.zeros((length, 3), np.float32)
    pos[:, 0] = np.linspace(0, distance, length + 1)[1:]
    pos[:, 2] = 0.32
    command = np.tile([1.0, 0.0, 0.0], (length, 1)).astype(np.float32)
    vel = command.copy()
    vel[push, 0] += 0.3
    done = np.zeros(length, np.float32)
    done[-1] = 1.0
    ground = 1.0 - board
    ground[:, [1, 3]] = 0.0
    ground[push & (t % 50 < 10)] = 0.0      # the first 10 steps of a push: right feet in the air
    rec = {"done": done, "truncation": done.copy(), "failure_causes": np.zeros((length, 4), np.float32),
           "base_pos": pos, "foot_board_contact": board,
           "foot_ground_contact": ground,
           "glide_indicator": (~push).astype(np.float32), "push_indicator": push.astype(np.float32),
           "base_linvel_body": vel, "command": command, "mode": np.where(push, 0, 2),
           "mode_probs": np.full((length, 3), 1 / 3, np.float32), "time": (t + 1) * dt,
           "base_linvel": np.tile([distance / (length * dt), 0.0, 0.0], (length, 1)).astype(np.float32),
           "base_angvel": np.zeros((length, 3), np.float32),
           "deck_pos": (pos - DECK_CENTRE - [0.0, 0.0, 0.19]).astype(np.float32),
           "deck_quat": np.tile([1.0, 0.0, 0.0, 0.0], (length, 1)).astype(np.float32),
           "wheel_contact": np.ones((length, 4), np.float32)}
    return {"base_pos": np.zeros((1, 3), np.float32)}, {k: v[None] for k, v in rec.items()}

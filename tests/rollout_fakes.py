"""Synthetic rollouts (numpy arrays in ``ROLLOUT_FIELDS`` layout) for the tool tests."""

import numpy as np

from dhal_jax.io.mcap_log import DYNAMICS_NAMES, ROLLOUT_FIELDS


def synthetic_rollout(length: int = 40, num_modes: int = 3, seed: int = 0, dt: float = 0.02) -> dict:
    """A random rollout of ``length`` steps; the mode cycles so every mode appears."""
    rng = np.random.default_rng(seed)
    out = {}
    for name, trailing in ROLLOUT_FIELDS.items():
        shape = (length,) + tuple(num_modes if d == "K" else d for d in trailing)
        out[name] = rng.normal(size=shape).astype(np.float32)
    out["time"] = (np.arange(length) * dt).astype(np.float64)
    for key in ("base_quat", "deck_quat"):
        out[key] /= np.linalg.norm(out[key], axis=-1, keepdims=True)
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

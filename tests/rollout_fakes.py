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

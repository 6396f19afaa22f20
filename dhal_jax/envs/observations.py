"""Actor frame, clean frame, history and the privileged critic observation.

Actor frame (48, paper Sec. III-C and appendix; docs/architecture.md), slices in ``FRAME_SLICES``:

    roll, pitch (2) | base ang vel x0.25 (3) | projected gravity (3) |
    command vx, vy, yaw x(2, 2, 0.25) (3) | q - q_default (12) | qdot x0.05 (12) |
    last action (12) | phase (1)

Sensor noise (paper appendix "Randomization and Noise"): Gaussian with sigma noise_euler,
noise_angvel, noise_gravity, noise_q, noise_qd added to the *raw* quantity (rad, rad/s, unit
gravity, rad, rad/s) before the observation scale; e.g. the scaled ang-vel entry gets noise of
std 0.4 x 0.25 = 0.1. Command, last action and phase are noise-free.

Clean frame (33, ``CLEAN_SLICES``): the noise-free frame without command and last action,
same order. It is the dynamics target of the automaton.

Critic observation (``CRITIC_SIZE``, ``CRITIC_SLICES``): noise-free and privileged, each piece
scaled to O(1); see ``CRITIC_LAYOUT``.
"""

import jax
import jax.numpy as jnp
import numpy as np

from dhal_jax.envs import robot
from dhal_jax.envs.math import euler_from_quat, projected_gravity, quat_conjugate, quat_multiply, quat_rotate_inverse

ANGVEL_SCALE = 0.25
COMMAND_SCALE = np.array([2.0, 2.0, 0.25], np.float32)
QD_SCALE = 0.05
LINVEL_SCALE = 2.0


def _slices(layout):
    out, start = {}, 0
    for name, size in layout:
        out[name] = slice(start, start + size)
        start += size
    return out, start


FRAME_LAYOUT = (
    ("euler", 2), ("angvel", 3), ("gravity", 3), ("command", 3),
    ("q", 12), ("qd", 12), ("last_action", 12), ("phase", 1),
)
CLEAN_LAYOUT = tuple(item for item in FRAME_LAYOUT if item[0] not in ("command", "last_action"))
CRITIC_LAYOUT = (
    ("clean_frame", 33),
    ("command", 3),          # x COMMAND_SCALE
    ("last_action", 12),
    ("base_linvel", 3),      # body frame, x2
    ("indicators", 2),       # delta_glide, delta_push
    ("friction", 1),         # friction - 1
    ("added_mass", 1),       # kg / 3
    ("com_offset", 3),       # m x 100 (the default range is +-1 cm)
    ("kp_scale", 12),        # (scale - 1) x 5
    ("kd_scale", 12),        # (scale - 1) x 5
    ("rolling_force", 1),    # N / 25
    ("on_board", 4),
    ("ground", 4),
    ("wheels", 4),
    ("feet_marker_dist", 4), # m x 5, clipped at 2 (foot to its deck marker)
    ("feet_height", 4),      # m x 5, foot z above ground
    ("board_rel_euler", 3),  # deck roll, pitch, yaw relative to the trunk
    ("board_linvel", 3),     # deck velocity in the deck frame
    ("body_board_height", 1),  # (z_body - z_deck) x 5
)
FRAME_SLICES, FRAME_SIZE = _slices(FRAME_LAYOUT)
CLEAN_SLICES, CLEAN_FRAME_SIZE = _slices(CLEAN_LAYOUT)
CRITIC_SLICES, CRITIC_SIZE = _slices(CRITIC_LAYOUT)


def _frame_parts(sim, phase_value, noise):
    """Scaled clean-frame parts; ``noise`` maps part name -> raw-unit noise (or is empty)."""
    raw = {
        "euler": euler_from_quat(sim.base_quat)[:2],
        "angvel": sim.base_angvel,
        "gravity": projected_gravity(sim.base_quat),
        "q": sim.q - jnp.asarray(robot.DEFAULT_POSE),
        "qd": sim.qd,
    }
    raw = {k: v + noise[k] if k in noise else v for k, v in raw.items()}
    scale = {"angvel": ANGVEL_SCALE, "qd": QD_SCALE}
    parts = {k: v * scale.get(k, 1.0) for k, v in raw.items()}
    parts["phase"] = jnp.reshape(phase_value, (1,))
    return parts


def _sample_noise(key, cfg):
    sigmas = {"euler": (cfg.noise_euler, 2), "angvel": (cfg.noise_angvel, 3),
              "gravity": (cfg.noise_gravity, 3), "q": (cfg.noise_q, 12), "qd": (cfg.noise_qd, 12)}
    keys = jax.random.split(key, len(sigmas))
    return {name: sigma * jax.random.normal(k, (size,), jnp.float32)
            for k, (name, (sigma, size)) in zip(keys, sigmas.items())}


def _concat(parts, layout):
    return jnp.concatenate([jnp.asarray(parts[name], jnp.float32).reshape(size) for name, size in layout])


def actor_frame(sim, command, last_action, phase_value, key, cfg):
    """One actor frame (48,); noisy when ``cfg.obs_noise``."""
    noise = _sample_noise(key, cfg) if cfg.obs_noise else {}
    parts = _frame_parts(sim, phase_value, noise)
    parts["command"] = command * COMMAND_SCALE
    parts["last_action"] = last_action
    return _concat(parts, FRAME_LAYOUT)


def clean_frame(sim, phase_value):
    """Noise-free frame without command and last action (33,)."""
    return _concat(_frame_parts(sim, phase_value, {}), CLEAN_LAYOUT)


def push_history(history, frame):
    """Drop the oldest frame of ``history`` (H, F) and append ``frame`` (F,) as the newest."""
    return jnp.concatenate([history[1:], frame[None]], axis=0)


def fill_history(frame, length):
    """A history (length, F) of copies of ``frame`` (the reset history)."""
    return jnp.tile(frame[None], (length, 1))


def critic_obs(sim, command, last_action, phase_value, contacts, dr, phase_state, ground_height=0.0):
    """Privileged critic observation (CRITIC_SIZE,); ``ground_height`` is the terrain z under
    the feet (scalar or (4,); 0 on the flat scene)."""
    board_rel = quat_multiply(quat_conjugate(sim.base_quat), sim.deck_quat)
    parts = {
        "clean_frame": clean_frame(sim, phase_value),
        "command": command * COMMAND_SCALE,
        "last_action": last_action,
        "base_linvel": quat_rotate_inverse(sim.base_quat, sim.base_linvel) * LINVEL_SCALE,
        "indicators": jnp.stack([phase_state.glide, phase_state.push]),
        "friction": dr.friction - 1.0,
        "added_mass": dr.added_mass / 3.0,
        "com_offset": dr.com_offset * 100.0,
        "kp_scale": (dr.kp_scale - 1.0) * 5.0,
        "kd_scale": (dr.kd_scale - 1.0) * 5.0,
        "rolling_force": dr.rolling_force / 25.0,
        "on_board": contacts.on_board,
        "ground": contacts.ground,
        "wheels": contacts.wheels,
        "feet_marker_dist": jnp.minimum(jnp.linalg.norm(sim.feet_pos - sim.targets_pos, axis=-1) * 5.0, 2.0),
        "feet_height": (sim.feet_pos[:, 2] - ground_height) * 5.0,
        "board_rel_euler": euler_from_quat(board_rel),
        "board_linvel": quat_rotate_inverse(sim.deck_quat, sim.deck_linvel),
        "body_board_height": (sim.base_pos[2] - sim.deck_pos[2]) * 5.0,
    }
    return _concat(parts, CRITIC_LAYOUT)

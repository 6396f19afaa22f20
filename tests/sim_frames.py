"""Hand-built SimFrames for the pure env-logic tests (no MJX)."""

import jax.numpy as jnp
import numpy as np

from dhal_jax.envs import robot
from dhal_jax.envs.math import quat_from_euler, quat_rotate
from dhal_jax.envs.types import SimFrame

BASE_HEIGHT = 0.30
DECK_HEIGHT = 0.15
NUM_COLLISION_GEOMS = 4


def quat(roll=0.0, pitch=0.0, yaw=0.0):
    return quat_from_euler(jnp.float32(roll), jnp.float32(pitch), jnp.float32(yaw))


def glide_frame(deck_quat=None, **overrides):
    """Robot gliding: level trunk, glide pose, feet exactly on their deck markers, wheels
    loaded, body 0.15 m above the deck frame, everything at rest. ``overrides`` replace fields."""
    deck_quat = quat() if deck_quat is None else deck_quat
    deck_pos = jnp.array([0.0, 0.0, DECK_HEIGHT], jnp.float32)
    targets = deck_pos + quat_rotate(deck_quat, jnp.asarray(robot.TARGET_OFFSETS))
    fields = dict(
        base_pos=jnp.array([-0.2, -0.07, BASE_HEIGHT], jnp.float32),
        base_quat=quat(),
        base_linvel=jnp.zeros(3, jnp.float32),
        base_angvel=jnp.zeros(3, jnp.float32),
        q=jnp.asarray(robot.GLIDE_POSE),
        qd=jnp.zeros(12, jnp.float32),
        tau=jnp.zeros(12, jnp.float32),
        deck_pos=deck_pos,
        deck_quat=deck_quat,
        deck_linvel=jnp.zeros(3, jnp.float32),
        feet_pos=targets,
        targets_pos=targets,
        foot_board_force=jnp.zeros(4, jnp.float32),
        foot_ground_force=jnp.zeros(4, jnp.float32),
        wheel_ground_force=jnp.full(4, 30.0, jnp.float32),
        collision_force=jnp.zeros(NUM_COLLISION_GEOMS, jnp.float32),
    )
    fields.update({k: jnp.asarray(np.asarray(v), jnp.float32) for k, v in overrides.items()})
    return SimFrame(**fields)

"""Contact detection (paper appendix "Contact Detection").

The paper combines the relative position error with the contact force because simulated
foot-deck forces are unreliable. Our rule, per foot, with ``d`` the foot-to-marker offset
expressed in the deck frame (``sim.targets_pos`` are the deck's foot markers, which sit at
foot-centre height):

    near   = ||d_xy|| < on_board_distance  and  |d_z| < on_board_height
    loose  = ||d_xy|| < on_board_force_distance and |d_z| < on_board_height
    on_board = near  or  (foot_board_force > contact_force_threshold  and  loose)

So a foot resting on its marker counts even if the deck reports no force (e.g. the FL foot,
held by the ball joint), and a pressed foot counts if it is within the looser radius of its
marker; a foot touching the deck far from its marker (e.g. on the nose) does not.

ground = foot_ground_force > threshold; wheels = wheel_ground_force > threshold.
free_feet (FR, RR, RL; the automaton's contact target): raw = foot_board_force +
foot_ground_force > threshold, or'd with the previous step's raw value (``free_feet_raw``).
"""

import jax.numpy as jnp
from flax import struct

from dhal_jax.envs import robot
from dhal_jax.envs.math import quat_rotate_inverse


@struct.dataclass
class Contacts:
    """Contact flags of one env (float32 0/1)."""

    on_board: jnp.ndarray       # (4,) LEGS order
    ground: jnp.ndarray         # (4,) LEGS order
    wheels: jnp.ndarray         # (4,) robot.WHEEL_GEOMS order
    free_feet: jnp.ndarray      # (3,) FR, RR, RL: raw or previous raw
    free_feet_raw: jnp.ndarray  # (3,) this step's unfiltered free-foot contacts


def contacts_init():
    """No contacts (reset value of the history)."""
    return Contacts(on_board=jnp.zeros(4), ground=jnp.zeros(4), wheels=jnp.zeros(4),
                    free_feet=jnp.zeros(3), free_feet_raw=jnp.zeros(3))


def marker_offsets(sim):
    """Foot minus deck marker, in the deck frame (4, 3)."""
    return quat_rotate_inverse(sim.deck_quat, sim.feet_pos - sim.targets_pos)


def detect_contacts(sim, prev, cfg):
    """Contacts of ``sim`` (a SimFrame); ``prev`` is the previous step's ``Contacts``."""
    d = marker_offsets(sim)
    d_xy = jnp.linalg.norm(d[:, :2], axis=-1)
    level = jnp.abs(d[:, 2]) < cfg.on_board_height
    near = (d_xy < cfg.on_board_distance) & level
    loose = (d_xy < cfg.on_board_force_distance) & level
    pressed = sim.foot_board_force > cfg.contact_force_threshold
    on_board = near | (pressed & loose)
    foot_force = sim.foot_board_force + sim.foot_ground_force
    raw = (foot_force[robot.FREE_FOOT_IDX] > cfg.contact_force_threshold).astype(jnp.float32)
    return Contacts(
        on_board=on_board.astype(jnp.float32),
        ground=(sim.foot_ground_force > cfg.contact_force_threshold).astype(jnp.float32),
        wheels=(sim.wheel_ground_force > cfg.contact_force_threshold).astype(jnp.float32),
        free_feet=jnp.maximum(raw, prev.free_feet_raw),
        free_feet_raw=raw,
    )

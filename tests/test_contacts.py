"""Contact detection (position error + force, paper appendix) and failure termination."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dhal_jax.envs.config import EnvConfig
from dhal_jax.envs.contacts import contacts_init, detect_contacts
from dhal_jax.envs.math import quat_rotate
from dhal_jax.envs.termination import CAUSES, any_failure, termination_causes
from sim_frames import glide_frame, quat

CFG = EnvConfig()
detect = jax.jit(lambda sim, prev: detect_contacts(sim, prev, CFG))
terminated = jax.jit(lambda sim: any_failure(termination_causes(sim, CFG)))
causes = jax.jit(lambda sim: termination_causes(sim, CFG))


def _offset_feet(sim, offsets):
    return sim.replace(feet_pos=sim.targets_pos + jnp.asarray(offsets, jnp.float32))


def test_position_alone_detects_feet_on_board():
    sim = glide_frame()
    assert sim.foot_board_force.sum() == 0.0
    np.testing.assert_array_equal(detect(sim, contacts_init()).on_board, [1, 1, 1, 1])
    # FR 5 cm off in xy: inside 6 cm; FL 7 cm: out; RR 6 cm above the marker: out; RL 4 cm above: in
    sim = _offset_feet(sim, [[0.03, 0.04, 0.0], [0.07, 0.0, 0.0], [0.0, 0.0, 0.06], [0.0, 0.0, -0.04]])
    np.testing.assert_array_equal(detect(sim, contacts_init()).on_board, [1, 0, 0, 1])


def test_force_counts_only_near_the_marker():
    far = [[0.08, 0.0, 0.0], [0.0, 0.11, 0.0], [0.2, 0.0, 0.0], [0.0, 0.0, 0.06]]
    sim = _offset_feet(glide_frame(), far)
    np.testing.assert_array_equal(detect(sim, contacts_init()).on_board, [0, 0, 0, 0])
    pressed = sim.replace(foot_board_force=jnp.full(4, 10.0))
    # within the looser 12 cm radius -> on board; 20 cm away or lifted 6 cm -> not
    np.testing.assert_array_equal(detect(pressed, contacts_init()).on_board, [1, 1, 0, 0])
    light = sim.replace(foot_board_force=jnp.full(4, 1.5))   # below the 2 N threshold
    np.testing.assert_array_equal(detect(light, contacts_init()).on_board, [0, 0, 0, 0])


def test_marker_error_is_measured_in_the_deck_frame():
    deck = quat(0.0, 1.2, 0.7)
    sim = glide_frame(deck_quat=deck)
    normal = quat_rotate(deck, jnp.array([0.0, 0.0, 1.0]))
    along = quat_rotate(deck, jnp.array([1.0, 0.0, 0.0]))
    # 5.8 cm along the deck normal: 2.1 cm in world z and 5.4 cm in world xy, but off the deck
    sim = sim.replace(feet_pos=sim.targets_pos + jnp.stack([0.058 * normal, 0.05 * along, 0 * along, 0 * along]))
    np.testing.assert_array_equal(detect(sim, contacts_init()).on_board, [0, 1, 1, 1])


def test_ground_and_wheel_thresholds():
    sim = glide_frame(foot_ground_force=[0.0, 2.5, 1.9, 50.0], wheel_ground_force=[30.0, 30.0, 1.0, 30.0])
    c = detect(sim, contacts_init())
    np.testing.assert_array_equal(c.ground, [0, 1, 0, 1])
    np.testing.assert_array_equal(c.wheels, [1, 1, 0, 1])


def test_free_feet_or_with_previous_step_without_latching():
    # FL (index 1) is not a free foot; FR from board force, RL from ground force
    touching = glide_frame(foot_board_force=[5.0, 50.0, 0.0, 0.0], foot_ground_force=[0.0, 0.0, 1.0, 3.0])
    lifted = glide_frame()
    c1 = detect(touching, contacts_init())
    np.testing.assert_array_equal(c1.free_feet, [1, 0, 1])           # FR, RR, RL
    c2 = detect(lifted, c1)
    np.testing.assert_array_equal(c2.free_feet, [1, 0, 1])           # held for one step
    np.testing.assert_array_equal(c2.free_feet_raw, [0, 0, 0])
    c3 = detect(lifted, c2)
    np.testing.assert_array_equal(c3.free_feet, [0, 0, 0])
    # board + ground forces add up: 1.5 + 1.5 > 2 N
    both = glide_frame(foot_board_force=[0.0, 0.0, 1.5, 0.0], foot_ground_force=[0.0, 0.0, 1.5, 0.0])
    np.testing.assert_array_equal(detect(both, contacts_init()).free_feet, [0, 1, 0])


@pytest.mark.parametrize("field,angles,cause", [
    ("base_quat", (1.29, 0.0, 0.0), None),
    ("base_quat", (-1.31, 0.0, 0.0), "trunk_tilt"),
    ("base_quat", (0.0, 1.29, 0.0), None),
    ("base_quat", (0.0, -1.31, 0.0), "trunk_tilt"),
    ("deck_quat", (1.19, 0.0, 0.0), None),
    ("deck_quat", (1.21, 0.0, 0.0), "board_tilt"),
    ("deck_quat", (0.0, -1.21, 0.0), "board_tilt"),
    ("deck_quat", (0.0, 0.0, 0.79), None),
    ("deck_quat", (0.0, 0.0, -0.81), "yaw_diff"),
])
def test_termination_thresholds(field, angles, cause):
    sim = glide_frame(**{field: quat(*angles)})
    assert bool(terminated(sim)) is (cause is not None)
    assert {k: bool(v) for k, v in causes(sim).items()} == {c: c == cause for c in CAUSES}


def test_termination_yaw_difference_wraps():
    # 3.0 and -3.0 rad differ by 0.28 rad across +-pi, not by 6 rad
    sim = glide_frame(base_quat=quat(0.0, 0.0, 3.0), deck_quat=quat(0.0, 0.0, -3.0))
    assert not bool(terminated(sim))
    sim = glide_frame(base_quat=quat(0.0, 0.0, 2.7), deck_quat=quat(0.0, 0.0, -2.7))   # 0.88 rad apart
    assert bool(terminated(sim))
    sim = glide_frame(base_quat=quat(0.0, 0.0, 0.5), deck_quat=quat(0.0, 0.0, -0.4))
    assert bool(terminated(sim))

"""Detachment and abrupt motion: two conditions of the paper's success (Sec. V, Table III
caption: a trial succeeds "avoiding abrupt movements or detachment from the skateboard").

The simulated FL foot rides the deck on a ball joint, so the board never comes off the robot
as a body; detachment is what a user would see as board and robot parting, each criterion a
test on an episode's live steps (``failures``):

    board_tipped   deck |roll| or |pitch| above ``max_deck_tilt`` (the termination's test,
                   ``envs.termination``, at a lower angle)
    wheels_off     fewer than ``min_wheels_down`` wheels on the ground for longer than
                   ``wheels_off_s``
    board_lifted   no wheel on the ground for longer than ``lift_s``: the robot carries the deck
    trunk_far      the trunk more than ``max_trunk_deck_distance`` from the deck's centre
    off_board      no free foot (FR, RR, RL) on the deck for longer than ``off_board_s``: the
                   robot stands beside the board, held by the pinned foot alone

Abrupt motion, on the trunk: the paper gives no number (it names the single-critic policy's
"aggressive and erratic movements", Sec. V, and counts joint protection tripped by massive
torque as complete failure, Table III; the simulated torques are clipped to the effort
limits, so the trunk's motion is what shows it):

    angvel_spike   |angular velocity| (body frame, the gyro) above ``max_trunk_angvel``
    accel_spike    |linear acceleration| (world frame, the velocity's change over one control
                   step) above ``max_trunk_accel``

The thresholds (``Criteria``) sit above normal rides with a margin. They were set from the
rides of ``paper9`` (the policy shipped until 2026-12-22) and hold for those of the policy
shipped now: per-step and per-episode distributions in ``docs/results/criteria/paper9_rides.json``
and ``recipe_rough_s0_rides.json`` (``dhal_jax.experiments.criteria_stats``).
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from dhal_jax.config_utils import check
from dhal_jax.envs import robot
from dhal_jax.envs.math import euler_from_quat, quat_rotate_inverse

DETACHMENT = ("board_tipped", "wheels_off", "board_lifted", "trunk_far", "off_board")
ABRUPT = ("angvel_spike", "accel_spike")
#: Every criterion, in the order of ``eval.episode_metrics``'s ``criteria`` columns.
CRITERIA = DETACHMENT + ABRUPT
#: The deck's centre in its own frame: the middle of the four foot markers.
DECK_CENTRE = robot.TARGET_OFFSETS.mean(axis=0)


@dataclasses.dataclass(frozen=True)
class Criteria:
    """Thresholds of the criteria (module docstring). "Rides": ``paper9``'s episodes without a
    fall, 16 x 20 s in each of ceramic, disturbance, slope, step and uneven (the shipped
    policy's reach less: deck tilt 0.48 rad, trunk 0.22 m from the deck, 9.5 rad/s, 33.6 m/s^2)."""

    # rides reach 0.51 rad (a disturbance kick), 0.45 (the slope), 0.8 only when stuck beside
    # the board at the step; the termination is at 1.2
    max_deck_tilt: float = 0.7
    # rides: at most 0.2 s with fewer than 2 wheels down (the 1.5 cm step and 3 cm bumps included)
    min_wheels_down: int = 2
    wheels_off_s: float = 0.5
    # rides: at most 0.1 s with no wheel down
    lift_s: float = 0.2
    # rides: at most 0.25 m (the FL leg's reach allows about 0.8 m)
    max_trunk_deck_distance: float = 0.4
    # rides: at most 1.5 s (a push phase, T/2 = 2 s at the training cycle)
    off_board_s: float = 3.0
    # rides: per-episode maxima up to 10.9 rad/s (mounting hops), 99.9th percentile <= 8.0
    max_trunk_angvel: float = 15.0
    # rides: up to 32.5 m/s^2 (disturbance kicks), 99.9th percentile <= 25; violent stumbles 65-79
    max_trunk_accel: float = 50.0

    def __post_init__(self):
        for f in dataclasses.fields(self):
            check(getattr(self, f.name) > 0, f"criteria {f.name} must be > 0, got {getattr(self, f.name)}")
        check(self.min_wheels_down <= len(robot.WHEEL_GEOMS),
              f"criteria min_wheels_down must be <= {len(robot.WHEEL_GEOMS)}, got {self.min_wheels_down}")


def _per_step(fn, *arrays):
    """``fn`` of one step's (4,) / (3,) vectors over arrays with leading axes (N, T), as numpy."""
    lead = arrays[0].shape[:-1]
    flat = [jnp.asarray(a, jnp.float32).reshape((-1, a.shape[-1])) for a in arrays]
    out = np.asarray(jax.vmap(fn)(*flat))
    return out.reshape(lead + out.shape[1:])


def signals(rec: dict) -> dict:
    """The criteria's per-step signals (N, T) of a rollout's records (``dhal_jax.rollout``)."""
    euler = _per_step(euler_from_quat, rec["deck_quat"])
    offset = _per_step(quat_rotate_inverse, rec["deck_quat"], rec["base_pos"] - rec["deck_pos"])
    dt = float(rec["time"][0, 0])                          # time[t] = (t + 1) dt
    accel = np.zeros(rec["base_linvel"].shape[:2], np.float32)
    accel[:, 1:] = np.linalg.norm(np.diff(rec["base_linvel"], axis=1), axis=-1) / dt
    return {
        "deck_tilt": np.abs(euler[..., :2]).max(-1),
        "wheels_down": rec["wheel_contact"].sum(-1),
        "trunk_deck_distance": np.linalg.norm(offset - DECK_CENTRE, axis=-1),
        "free_feet_on_deck": rec["foot_board_contact"][..., robot.FREE_FOOT_IDX].sum(-1),
        "trunk_angvel": np.linalg.norm(rec["base_angvel"], axis=-1),
        "trunk_accel": accel,
    }


def longest_run(mask: np.ndarray) -> np.ndarray:
    """Longest run of consecutive True steps per episode; (N, T) bool -> (N,) int."""
    run = best = np.zeros(mask.shape[0], np.int32)
    for t in range(mask.shape[1]):
        run = np.where(mask[:, t], run + 1, 0)
        best = np.maximum(best, run)
    return best


def longer_than(seconds: float, dt: float) -> int:
    """Fewest control steps that last longer than ``seconds``."""
    return int(np.floor(seconds / dt + 1e-6)) + 1


def failures(rec: dict, alive: np.ndarray, criteria: Criteria = Criteria()) -> dict:
    """``{criterion: (N,) bool}``: which episodes each of ``CRITERIA`` fails, on the live
    steps ``alive`` (N, T)."""
    s = signals(rec)
    dt = float(rec["time"][0, 0])
    c = criteria

    def held(mask, seconds):
        return longest_run(alive & mask) >= longer_than(seconds, dt)

    return {
        "board_tipped": (alive & (s["deck_tilt"] > c.max_deck_tilt)).any(axis=1),
        "wheels_off": held(s["wheels_down"] < c.min_wheels_down, c.wheels_off_s),
        "board_lifted": held(s["wheels_down"] < 0.5, c.lift_s),
        "trunk_far": (alive & (s["trunk_deck_distance"] > c.max_trunk_deck_distance)).any(axis=1),
        "off_board": held(s["free_feet_on_deck"] < 0.5, c.off_board_s),
        "angvel_spike": (alive & (s["trunk_angvel"] > c.max_trunk_angvel)).any(axis=1),
        "accel_spike": (alive & (s["trunk_accel"] > c.max_trunk_accel)).any(axis=1),
    }

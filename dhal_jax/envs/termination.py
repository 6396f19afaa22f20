"""Failure termination (reference implementation; DHAL_FACTS.md "Timing and episodes").

An episode fails when the trunk's |roll| or |pitch| exceeds ``max_trunk_tilt``, the deck's
|roll| or |pitch| exceeds ``max_board_tilt``, or the trunk and deck headings differ by more
than ``max_yaw_diff`` (difference wrapped to [-pi, pi]). Timeouts are the world's business.
"""

import jax.numpy as jnp

from dhal_jax.envs.math import euler_from_quat, wrap_angle


def check_termination(sim, cfg):
    """True (scalar bool) when ``sim`` is a failed state."""
    trunk = euler_from_quat(sim.base_quat)
    board = euler_from_quat(sim.deck_quat)
    trunk_tilt = jnp.max(jnp.abs(trunk[:2])) > cfg.max_trunk_tilt
    board_tilt = jnp.max(jnp.abs(board[:2])) > cfg.max_board_tilt
    yaw_diff = jnp.abs(wrap_angle(trunk[2] - board[2])) > cfg.max_yaw_diff
    return trunk_tilt | board_tilt | yaw_diff

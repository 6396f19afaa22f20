"""Failure termination (as in the authors' released implementation; the paper is silent).

An episode fails when the trunk's |roll| or |pitch| exceeds ``max_trunk_tilt``, the deck's
|roll| or |pitch| exceeds ``max_board_tilt``, or the trunk and deck headings differ by more
than ``max_yaw_diff`` (difference wrapped to [-pi, pi]). Timeouts are the world's business.
``termination_causes`` tells these three apart (``CAUSES``); the world reports them as
``termination/<cause>`` metrics, so training logs and evaluations say which failure happens.
"""

import jax.numpy as jnp

from dhal_jax.envs.math import euler_from_quat, wrap_angle

#: The failure conditions, in the order of ``termination_causes``.
CAUSES = ("trunk_tilt", "board_tilt", "yaw_diff")


def termination_causes(sim, cfg) -> dict:
    """``{cause: scalar bool}`` for each of ``CAUSES`` (several can hold at once)."""
    trunk = euler_from_quat(sim.base_quat)
    board = euler_from_quat(sim.deck_quat)
    return {"trunk_tilt": jnp.max(jnp.abs(trunk[:2])) > cfg.max_trunk_tilt,
            "board_tilt": jnp.max(jnp.abs(board[:2])) > cfg.max_board_tilt,
            "yaw_diff": jnp.abs(wrap_angle(trunk[2] - board[2])) > cfg.max_yaw_diff}


def any_failure(causes: dict):
    """True (scalar bool) when any of ``termination_causes``'s conditions holds."""
    return causes["trunk_tilt"] | causes["board_tilt"] | causes["yaw_diff"]

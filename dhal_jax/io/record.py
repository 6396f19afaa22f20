"""The recorded rollout: its fields and the names of the automaton's dynamics target.

``dhal_jax.rollout.episode`` records these arrays (leading time axis ``T``); the MCAP log,
the video and the plots read them.
"""

import numpy as np

from dhal_jax.envs import robot

#: Names of the 33 clean-frame entries (the actor frame without command and last action)
#: followed by the 3 free-foot contacts: the automaton's dynamics target (paper Eq. 3).
DYNAMICS_NAMES = (
    ("roll", "pitch", "angvel_x", "angvel_y", "angvel_z", "gravity_x", "gravity_y", "gravity_z")
    + tuple(f"dq_{j}" for j in robot.JOINT_NAMES)
    + tuple(f"qd_{j}" for j in robot.JOINT_NAMES)
    + ("phase",)
    + tuple(f"contact_{leg}" for leg in robot.FREE_FEET)
)

#: Required arrays (leading axis T) and their trailing shapes; ``K`` is the number of modes,
#: ``nq`` the model's (robot and board) generalized coordinates.
ROLLOUT_FIELDS = {
    "time": (), "qpos": ("nq",),
    "q": (12,), "qd": (12,), "tau": (12,),
    "command": (3,), "phase": (), "glide_indicator": (), "push_indicator": (),
    "mode": (), "mode_probs": ("K",),
    "predicted_dynamics": (len(DYNAMICS_NAMES),), "actual_dynamics": (len(DYNAMICS_NAMES),),
    "foot_board_contact": (4,), "foot_ground_contact": (4,), "wheel_contact": (4,),
    "reward": (3,), "done": (),
}


def check_rollout_fields(steps: dict, nq: int) -> int:
    """Validate the arrays of a rollout; returns ``T``. Raises ``ValueError`` naming a problem."""
    missing = [k for k in ROLLOUT_FIELDS if k not in steps]
    if missing:
        raise ValueError(f"rollout lacks field(s) {', '.join(missing)}")
    length = np.shape(steps["time"])[0]
    sizes = {"K": np.shape(steps["mode_probs"])[-1], "nq": nq}
    for name, trailing in ROLLOUT_FIELDS.items():
        want = (length,) + tuple(sizes.get(d, d) for d in trailing)
        if np.shape(steps[name]) != want:
            raise ValueError(f"rollout field {name!r} has shape {np.shape(steps[name])}, want {want}")
    return length

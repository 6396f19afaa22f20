"""Go1 and skateboard constants shared by the world, the rewards and the tools.

Numbers from the paper (Sec. III-C, Table II) and, where it is silent, the authors' released
implementation. Joint order everywhere is the reference's: FR, FL, RR, RL legs, each
hip, thigh, calf.
"""

import numpy as np

LEGS = ("FR", "FL", "RR", "RL")
JOINT_NAMES = tuple(f"{leg}_{part}_joint" for leg in LEGS for part in ("hip", "thigh", "calf"))
FOOT_GEOMS = tuple(f"{leg}_foot" for leg in LEGS)
TARGET_SITES = tuple(f"target_{leg}" for leg in LEGS)
WHEEL_GEOMS = ("wheel_fl", "wheel_fr", "wheel_rl", "wheel_rr")
#: The three feet that are not attached to the deck (the FL foot sits on the ball joint).
FREE_FEET = ("FR", "RR", "RL")
FREE_FOOT_IDX = np.array([LEGS.index(f) for f in FREE_FEET])
HIP_IDX = np.array([0, 3, 6, 9])

NUM_JOINTS = 12

#: "Push" (default) pose: hip, thigh, calf per leg in LEGS order.
DEFAULT_POSE = np.array(
    [-0.1, 1.0, -1.8,   # FR
     0.1, 1.5, -2.4,    # FL
     -0.1, 1.0, -1.8,   # RR
     0.1, 1.5, -2.4],   # RL
    dtype=np.float32,
)
#: Glide pose: all four feet on the deck.
GLIDE_POSE = np.array(
    [0.3, 1.1, -2.4,    # FR
     -0.3, 1.1, -2.4,   # FL
     0.3, 1.1, -2.4,    # RR
     -0.3, 1.1, -2.4],  # RL
    dtype=np.float32,
)

JOINT_LOWER = np.tile(np.array([-0.863, -0.686, -2.818], np.float32), 4)
JOINT_UPPER = np.tile(np.array([0.863, 4.501, -0.888], np.float32), 4)
TORQUE_LIMIT = np.tile(np.array([23.7, 23.7, 35.55], np.float32), 4)

KP = 40.0
KD = 1.0
#: Joint target = DEFAULT_POSE + ACTION_SCALE * a, a in [-ACTION_BOUND, ACTION_BOUND].
ACTION_SCALE = 0.25
ACTION_BOUND = 3.0

#: Foot sphere radius (mjcf/go1.xml, class "foot").
FOOT_RADIUS = 0.02
#: Deck-frame lateral (y) offset of the pushing feet from their deck markers in the push
#: keyframe (right feet on the ground beside the deck; measured with mjcf/make_keyframes.py's pose).
PUSH_FOOT_LATERAL = -0.17

#: Foot-target markers in the deck frame (FR, FL, RR, RL order).
TARGET_OFFSETS = np.array(
    [[0.0, -0.14, 0.0], [0.0, 0.0, 0.0], [-0.4, -0.14, 0.0], [-0.4, 0.0, 0.0]], np.float32
)

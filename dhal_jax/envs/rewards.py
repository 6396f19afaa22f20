"""The three reward groups of the multi-critic (paper Table II; appendix weight table).

Every term's per-step value is ``weight x expression x dt`` (``dt`` = control dt), times
delta_glide for glide terms and delta_push for push terms (``PhaseState.glide`` /
``.push``). Each group's total is the sum of its terms, clipped at >= 0 when
``cfg.clip_group_rewards`` (reference implementation).

Choices where the paper leaves room (all documented in the term functions):
- feet_on_board uses the combined position/force detection of ``contacts.py``.
- contact_num (appendix Eq. "contact-num"): R = 2 R_skateb - P_ground,
  R_skateb = sum_i on_board_i + 4 [all four on board],
  P_ground = sum_{i in {FR, RR}} (1 - on_board_i) + ground_i. The paper's indices {0, 2} are
  the right (pushing) feet, FR and RR in our LEGS order. The paper writes delta_glide inside
  R_skateb and P_ground *and* in Table II; we apply it once, like every other glide term.
- feet_distance: exp(-3 sum ||marker - foot||) over the free feet FR, RR, RL (reference).
- lin_vel tracks the command's vx against the base vx in the body frame (paper: x only).
- joint_acc divides by the control dt; lin_vel_z and ang_vel_xy use body-frame velocities.
- action_rate is the (unsquared) norm, as the paper writes it.

One term beyond the appendix table, off by default (weight 0): ``push/feet_ground`` counts
the pushing feet (FR, RR) that touch the ground off the deck during the push phase, the
push-phase mirror of contact_num (the paper describes the pushing critic as "focused on
sparse contact-related rewards during the pushing phase", but its weight table lists none).
It is an experiment switch (``env.rewards.push_feet_ground``) for docs/training.md, as is
``push/stance`` (``env.rewards.push_stance``, weight 0): 1 while *both* pushing feet are on
the ground off the deck - the paper's pushing stance ("both of the robot's right legs fully in
contact with the ground", Sec. V-B) - the push-phase mirror of contact_num's all-four bonus -
and ``push/feet_distance`` (``env.rewards.push_feet_distance``, weight 0), the push-phase
mirror of glide/feet_distance: exp(-3 sum_{FR, RR} ||(d_y, d_z)||), where d_y is the foot's
deck-frame lateral offset from its spot beside the deck (its marker + ``PUSH_FOOT_LATERAL``,
where the push keyframe puts it) and d_z its height above the ground under it. It leaves the stroke
direction (deck x) free and gives a dense pull towards the stance that the sparse contact
terms pay for only once it is reached. ``push/joint_pos`` (``env.rewards.push_joint_pos``,
weight 0) is the push-phase mirror of glide/joint_pos: exp(-sum (q - q_default)^2) over all 12
joints, q_default being the push pose (the default pose *is* the push pose, to
which the paper's push/hip_pos already pulls the hips); it pulls the whole body - right legs
extended to the ground, left legs crouched on the deck - towards the stance at once.
"""

import jax.numpy as jnp

from dhal_jax.envs import robot
from dhal_jax.envs.contacts import marker_offsets
from dhal_jax.envs.config import RewardWeights  # noqa: F401  (re-exported: the weights live in EnvConfig)
from dhal_jax.envs.math import projected_gravity, quat_rotate_inverse
from dhal_jax.envs.phase import PhaseState

GROUPS = ("glide", "push", "sim2real")
LIN_VEL_SIGMA = 0.5
YAW_SIGMA = 0.2
FEET_DISTANCE_SCALE = 3.0
BOARD_HEIGHT_SCALE = 4.0
JOINT_ACC_CLIP = 10.0
LIN_VEL_Z_CLIP = 1.5
ANG_VEL_XY_CLIP = 1.0
#: The paper's feet {0, 2} of the ground-contact penalty: FR and RR (the pushing feet).
PUSH_FEET_IDX = (robot.LEGS.index("FR"), robot.LEGS.index("RR"))


#: term key -> RewardWeights field
TERM_WEIGHTS = {
    "glide/feet_on_board": "feet_on_board",
    "glide/contact_num": "contact_num",
    "glide/feet_distance": "feet_distance",
    "glide/joint_pos": "joint_pos",
    "glide/hip_pos": "glide_hip_pos",
    "push/lin_vel": "lin_vel",
    "push/ang_vel": "ang_vel",
    "push/hip_pos": "push_hip_pos",
    "push/orientation": "orientation",
    "push/feet_ground": "push_feet_ground",
    "push/stance": "push_stance",
    "push/feet_distance": "push_feet_distance",
    "push/joint_pos": "push_joint_pos",
    "sim2real/wheel_contact": "wheel_contact",
    "sim2real/board_height": "board_height",
    "sim2real/joint_acc": "joint_acc",
    "sim2real/collisions": "collisions",
    "sim2real/action_rate": "action_rate",
    "sim2real/delta_torques": "delta_torques",
    "sim2real/torques": "torques",
    "sim2real/lin_vel_z": "lin_vel_z",
    "sim2real/ang_vel_xy": "ang_vel_xy",
    "sim2real/base_orientation": "base_orientation",
}


def contact_number(contacts):
    """R = 2 R_skateb - P_ground (appendix Eq. contact-num, without delta_glide)."""
    on_board = contacts.on_board
    r_skateb = jnp.sum(on_board) + 4.0 * jnp.all(on_board > 0.5)
    idx = jnp.asarray(PUSH_FEET_IDX)
    p_ground = jnp.sum(1.0 - on_board[idx]) + jnp.sum(contacts.ground[idx])
    return 2.0 * r_skateb - p_ground


def _joint_error(q, pose):
    return jnp.sum((q - pose) ** 2)


def _hip_error(q, pose):
    return _joint_error(q[robot.HIP_IDX], pose[robot.HIP_IDX])


def glide_expressions(sim, contacts):
    """Unweighted glide-critic expressions (Table II)."""
    glide_pose = jnp.asarray(robot.GLIDE_POSE)
    free = robot.FREE_FOOT_IDX
    dist = jnp.linalg.norm(sim.targets_pos[free] - sim.feet_pos[free], axis=-1)
    return {
        "glide/feet_on_board": jnp.sum(contacts.on_board),
        "glide/contact_num": contact_number(contacts),
        "glide/feet_distance": jnp.exp(-FEET_DISTANCE_SCALE * jnp.sum(dist)),
        "glide/joint_pos": jnp.exp(-_joint_error(sim.q, glide_pose)),
        "glide/hip_pos": jnp.exp(-_hip_error(sim.q, glide_pose)),
    }


def _pushing_feet_down(contacts):
    """Per pushing foot (FR, RR): 1 if on the ground and off the deck."""
    idx = jnp.asarray(PUSH_FEET_IDX)
    return contacts.ground[idx] * (1.0 - contacts.on_board[idx])


def pushing_feet_on_ground(contacts):
    """Number of pushing feet (FR, RR) on the ground and off the deck."""
    return jnp.sum(_pushing_feet_down(contacts))


def push_feet_distance(sim, ground_height=0.0):
    """exp(-3 sum over FR, RR of the distance to the ground spot beside the deck, in the
    deck's y-z plane (module docstring); 1 in the push keyframe's stance. ``ground_height``:
    the ground z under the feet (scalar or (4,), robot.LEGS order; 0 on the flat scene)."""
    idx = jnp.asarray(PUSH_FEET_IDX)
    ground = jnp.asarray(ground_height)
    d_y = marker_offsets(sim)[idx, 1] - robot.PUSH_FOOT_LATERAL
    d_z = sim.feet_pos[idx, 2] - (ground[idx] if ground.ndim else ground) - robot.FOOT_RADIUS
    return jnp.exp(-FEET_DISTANCE_SCALE * jnp.sum(jnp.sqrt(d_y ** 2 + d_z ** 2)))


def push_expressions(sim, command, contacts, ground_height=0.0):
    """Unweighted push-critic expressions (Table II, plus the optional terms above)."""
    v_body = quat_rotate_inverse(sim.base_quat, sim.base_linvel)
    gravity = projected_gravity(sim.base_quat)
    push_pose = jnp.asarray(robot.DEFAULT_POSE)
    return {
        "push/feet_ground": pushing_feet_on_ground(contacts),
        "push/stance": jnp.min(_pushing_feet_down(contacts)),
        "push/feet_distance": push_feet_distance(sim, ground_height),
        "push/lin_vel": jnp.exp(-((command[0] - v_body[0]) ** 2) / LIN_VEL_SIGMA),
        "push/ang_vel": jnp.exp(-((command[2] - sim.base_angvel[2]) ** 2) / YAW_SIGMA),
        "push/hip_pos": jnp.exp(-_hip_error(sim.q, push_pose)),
        "push/joint_pos": jnp.exp(-_joint_error(sim.q, push_pose)),
        "push/orientation": jnp.sum(gravity[:2] ** 2),
    }


def sim2real_expressions(sim, prev_sim, action, last_action, contacts, cfg, dt):
    """Unweighted sim2real-critic expressions (Table II)."""
    v_body = quat_rotate_inverse(sim.base_quat, sim.base_linvel)
    gravity = projected_gravity(sim.base_quat)
    qdd = jnp.clip(prev_sim.qd - sim.qd, -JOINT_ACC_CLIP, JOINT_ACC_CLIP) / dt
    height = sim.base_pos[2] - sim.deck_pos[2] - cfg.board_body_height
    return {
        "sim2real/wheel_contact": jnp.all(contacts.wheels > 0.5).astype(jnp.float32),
        "sim2real/board_height": jnp.exp(-BOARD_HEIGHT_SCALE * jnp.abs(height)),
        "sim2real/joint_acc": jnp.sum(qdd ** 2),
        "sim2real/collisions": jnp.sum(sim.collision_force > cfg.collision_force_threshold).astype(jnp.float32),
        "sim2real/action_rate": jnp.linalg.norm(action - last_action),
        "sim2real/delta_torques": jnp.sum((sim.tau - prev_sim.tau) ** 2),
        "sim2real/torques": jnp.sum(sim.tau ** 2),
        "sim2real/lin_vel_z": jnp.clip(v_body[2], -LIN_VEL_Z_CLIP, LIN_VEL_Z_CLIP) ** 2,
        "sim2real/ang_vel_xy": jnp.sum(jnp.clip(sim.base_angvel[:2], -ANG_VEL_XY_CLIP, ANG_VEL_XY_CLIP) ** 2),
        "sim2real/base_orientation": jnp.sum(gravity[:2] ** 2),
    }


def compute_rewards(sim, prev_sim, action, last_action, contacts, phase, command, cfg, weights, dt,
                    ground_height=0.0):
    """(groups, terms): group totals and every weighted term (see module docstring).

    ``phase`` is the ``PhaseState`` after this step (its glide/push indicators weight the
    glide/push groups); ``prev_sim`` is the previous control step's SimFrame;
    ``ground_height`` the ground z under the feet (``SkateboardEnv.ground_height``).
    """
    if not isinstance(phase, PhaseState):
        raise TypeError(f"compute_rewards: phase must be a PhaseState (its indicators), got {type(phase).__name__}")
    expressions = {
        **glide_expressions(sim, contacts),
        **push_expressions(sim, command, contacts, ground_height),
        **sim2real_expressions(sim, prev_sim, action, last_action, contacts, cfg, dt),
    }
    indicator = {"glide": phase.glide, "push": phase.push, "sim2real": 1.0}
    terms = {}
    for name, value in expressions.items():
        group = name.split("/")[0]
        terms[name] = getattr(weights, TERM_WEIGHTS[name]) * value * dt * indicator[group]
    groups = {}
    for group in GROUPS:
        total = sum(v for k, v in terms.items() if k.startswith(group + "/"))
        groups[group] = jnp.maximum(total, 0.0) if cfg.clip_group_rewards else total
    return groups, terms

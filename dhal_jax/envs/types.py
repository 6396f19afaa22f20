"""Pytrees that cross module boundaries: what the world hands to the learner and tools.

``ObsSpec`` describes an environment's observation sizes; any environment the trainer runs
(the MJX skateboard, the toy systems in tests) exposes one as ``env.obs_spec``.
``SimFrame`` is the set of physical quantities the skateboard world reads off ``mjx.Data``
once per control step; rewards, contacts and observations are pure functions of it.
``State`` is the environment state returned by ``reset`` and ``step``.
"""

from typing import Any

import jax
from flax import struct


@struct.dataclass
class ObsSpec:
    """Observation sizes (static).

    actor: ``(history, frame)``, the proprioceptive history fed to automaton, encoders, actor.
    critic: size of the privileged observation.
    dynamics: size of the automaton's clean next-frame target (33 for the skateboard).
    contacts: number of contact targets (3 free feet for the skateboard).
    action: action size.
    velocity_start, velocity_size: ``critic[start:start + size]`` is the base linear velocity
    (the target of DreamWaQ's velocity estimate); the defaults are the skateboard's.
    """

    history: int = struct.field(pytree_node=False, default=20)
    frame: int = struct.field(pytree_node=False, default=48)
    critic: int = struct.field(pytree_node=False, default=0)
    dynamics: int = struct.field(pytree_node=False, default=33)
    contacts: int = struct.field(pytree_node=False, default=3)
    action: int = struct.field(pytree_node=False, default=12)
    velocity_start: int = struct.field(pytree_node=False, default=48)
    velocity_size: int = struct.field(pytree_node=False, default=3)


@struct.dataclass
class SimFrame:
    """Physical quantities of one env at one control step (world frame unless noted).

    Quaternions are MuJoCo's (w, x, y, z). Forces are contact-normal magnitudes in N.
    """

    base_pos: jax.Array          # (3,)
    base_quat: jax.Array         # (4,)
    base_linvel: jax.Array       # (3,) world frame
    base_angvel: jax.Array       # (3,) body frame (gyro)
    q: jax.Array                 # (12,) joint positions, robot.JOINT_NAMES order
    qd: jax.Array                # (12,) joint velocities
    tau: jax.Array               # (12,) applied joint torques
    deck_pos: jax.Array          # (3,)
    deck_quat: jax.Array         # (4,)
    deck_linvel: jax.Array       # (3,) world frame
    feet_pos: jax.Array          # (4, 3) foot centres, robot.LEGS order
    targets_pos: jax.Array       # (4, 3) deck foot-target sites, robot.LEGS order
    foot_board_force: jax.Array  # (4,) foot-deck contact force
    foot_ground_force: jax.Array # (4,) foot-ground contact force
    wheel_ground_force: jax.Array  # (4,) wheel-ground contact force, robot.WHEEL_GEOMS order
    collision_force: jax.Array   # (n,) trunk/thigh/calf contact forces (undesired collisions)


@struct.dataclass
class State:
    """Environment state (one env; batch it with ``jax.vmap``).

    obs:     dict with ``actor`` (history, frame), ``critic`` (critic,), and ``dynamics``
             (dynamics + contacts,): the automaton's target for the transition that produced
             this state, i.e. the clean frame and free-foot contacts *before* any auto-reset.
    reward:  dict of group totals ``glide``, ``push``, ``sim2real`` (scalars).
    done:    1.0 where the episode ended at this step (failure or timeout), else 0.0.
    metrics: dict of scalars: every reward term by name (``glide/feet_on_board``, ...),
             phase signals, counters; summed/averaged by the trainer.
    info:    dict of env-internal pytrees; always holds ``truncation`` (1.0 on timeout),
             ``terminal_critic`` (critic obs before auto-reset, for timeout bootstrapping).
    """

    pipeline_state: Any
    obs: dict
    reward: dict
    done: jax.Array
    metrics: dict
    info: dict

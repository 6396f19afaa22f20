"""Domain-randomisation parameters and the rolling-friction force (paper appendix tables).

Per env, sampled at reset by ``sample_dr`` (appendix "Randomization and Noise"):

    friction      U(friction_range) = U(0.6, 2.0), sliding coefficient (nominal 1.0)
    added_mass    U(added_mass_range) = U(0, 3) kg on the trunk (nominal 0)
    com_offset    U(com_offset_range) x com_offset_scale per axis, metres (nominal 0)
    kp_scale      U(motor_strength_range) = U(0.8, 1.2) per joint, multiplies Kp (nominal 1)
    kd_scale      same, independent, multiplies Kd (nominal 1)
    delay_substeps  integer U over physics substeps of sim_dt within action_delay_range_s
                  (0..20 ms -> 0..4 substeps at 5 ms; nominal: the lower end)
    rolling_force U(rolling_force_range) = U(10, 25) N (nominal: the range midpoint)
    step_height   U(step_height_range) = U(0.01, 0.02) m, the course scene's box step (not in
                  the paper; nominal: the midpoint; drawn from its own key, so adding it left
                  the other draws as they were)

With ``cfg.randomize`` False every piece takes its nominal value; ``randomize_<piece>`` fields
switch single pieces off. ``rolling_friction`` False makes ``rolling_force`` 0;
``rolling_sign`` -1 turns it into a resistance (negative ``rolling_force``).

Rolling friction (appendix "Rolling Friction"): every physics step a force of magnitude
``F_rand`` is applied along the deck-local x axis, ``+F`` if the deck's local vx > 0.3 m/s,
``-F`` if vx < -0.3 m/s, else 0. As written in the paper this force points *along* the
board's velocity (it pushes the board on), although it is called a compensation for rolling
friction (Isaac Gym's wheels roll too poorly); ``rolling_friction_force`` implements the
formula exactly as written.
"""

import jax
import jax.numpy as jnp
from flax import struct

from dhal_jax.envs import robot
from dhal_jax.envs.math import quat_rotate, quat_rotate_inverse

NOMINAL_FRICTION = 1.0


@struct.dataclass
class DRParams:
    """Randomised physical parameters of one env."""

    friction: jnp.ndarray        # () sliding friction of every contact pair (feet, wheels, deck)
    added_mass: jnp.ndarray      # () kg added to the trunk
    com_offset: jnp.ndarray      # (3,) m, trunk centre-of-mass shift (trunk frame)
    kp_scale: jnp.ndarray        # (12,) multiplies Kp
    kd_scale: jnp.ndarray        # (12,) multiplies Kd
    delay_substeps: jnp.ndarray  # () int32 action delay in physics substeps
    rolling_force: jnp.ndarray   # () N, signed: > 0 along the deck's motion (paper), < 0 resistance
    step_height: jnp.ndarray     # () m, top of the course scene's step plate above the ground


def nominal_dr(cfg):
    """The parameters with no randomisation."""
    lo, _ = cfg.delay_substeps_range
    return DRParams(
        friction=jnp.float32(NOMINAL_FRICTION),
        added_mass=jnp.float32(0.0),
        com_offset=jnp.zeros(3, jnp.float32),
        kp_scale=jnp.ones(robot.NUM_JOINTS, jnp.float32),
        kd_scale=jnp.ones(robot.NUM_JOINTS, jnp.float32),
        delay_substeps=jnp.int32(lo),
        rolling_force=jnp.float32(cfg.rolling_sign * sum(cfg.rolling_force_range) / 2 if cfg.rolling_friction else 0.0),
        step_height=jnp.float32(sum(cfg.step_height_range) / 2),
    )


def sample_dr(key, cfg):
    """Per-env parameters for ``cfg``; nominal where randomisation is off."""
    nominal = nominal_dr(cfg)
    keys = jax.random.split(key, 7)
    lo, hi = cfg.delay_substeps_range

    def uniform(k, shape, bounds):
        return jax.random.uniform(k, shape, jnp.float32, *bounds)

    sampled = DRParams(
        friction=uniform(keys[0], (), cfg.friction_range),
        added_mass=uniform(keys[1], (), cfg.added_mass_range),
        com_offset=uniform(keys[2], (3,), cfg.com_offset_range) * cfg.com_offset_scale,
        kp_scale=uniform(keys[3], (robot.NUM_JOINTS,), cfg.motor_strength_range),
        kd_scale=uniform(keys[4], (robot.NUM_JOINTS,), cfg.motor_strength_range),
        delay_substeps=jax.random.randint(keys[5], (), lo, hi + 1, jnp.int32),
        rolling_force=cfg.rolling_sign * uniform(keys[6], (), cfg.rolling_force_range),
        step_height=uniform(jax.random.fold_in(key, 7), (), cfg.step_height_range),
    )
    on = {
        "friction": cfg.randomize_friction,
        "added_mass": cfg.randomize_mass,
        "com_offset": cfg.randomize_com,
        "kp_scale": cfg.randomize_motor_strength,
        "kd_scale": cfg.randomize_motor_strength,
        "delay_substeps": cfg.randomize_delay,
        "rolling_force": cfg.randomize_rolling_force and cfg.rolling_friction,
        "step_height": cfg.randomize_step_height,
    }
    return DRParams(**{
        name: getattr(sampled if (cfg.randomize and flag) else nominal, name) for name, flag in on.items()
    })


def rolling_friction_force(deck_quat, deck_linvel, magnitude, threshold):
    """World-frame force (3,) on the deck: +-magnitude along deck-local x beyond +-threshold."""
    vx = quat_rotate_inverse(deck_quat, deck_linvel)[0]
    fx = jnp.where(vx > threshold, magnitude, jnp.where(vx < -threshold, -magnitude, 0.0))
    zero = jnp.zeros_like(fx)
    return quat_rotate(deck_quat, jnp.stack([fx, zero, zero]))

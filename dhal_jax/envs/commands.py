"""Velocity commands (as in the authors' released implementation; the paper is silent).

A command is ``(vx, vy, yaw_rate)``: vx ~ U(cmd_vx_range), vy = 0, yaw_rate ~ U(cmd_yaw_range);
components with ``|.| <= cmd_deadband`` are set to 0, so small commands mean "stand still".
"""

import jax
import jax.numpy as jnp


def sample_command(key, cfg):
    """One command ``(3,)`` float32 for ``cfg`` (an ``EnvConfig``)."""
    k_vx, k_yaw = jax.random.split(key)
    vx = jax.random.uniform(k_vx, (), jnp.float32, *cfg.cmd_vx_range)
    yaw = jax.random.uniform(k_yaw, (), jnp.float32, *cfg.cmd_yaw_range)
    vx = jnp.where(jnp.abs(vx) <= cfg.cmd_deadband, 0.0, vx)
    yaw = jnp.where(jnp.abs(yaw) <= cfg.cmd_deadband, 0.0, yaw)
    return jnp.stack([vx, jnp.zeros((), jnp.float32), yaw])

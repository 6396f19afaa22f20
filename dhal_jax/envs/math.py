"""Quaternion and angle helpers for the skateboard world.

Quaternions are MuJoCo's ``(w, x, y, z)``, assumed unit length. Euler angles are the
roll-pitch-yaw (x-y-z extrinsic, ZYX intrinsic) convention of Isaac Gym's ``get_euler_xyz``,
but wrapped to ``[-pi, pi]`` (pitch to ``[-pi/2, pi/2]``).
"""

import jax.numpy as jnp


def quat_conjugate(q):
    """Inverse rotation of a unit quaternion."""
    return q * jnp.array([1.0, -1.0, -1.0, -1.0], dtype=q.dtype)


def quat_multiply(a, b):
    """Hamilton product ``a * b`` (apply ``b`` first, then ``a``)."""
    aw, ax, ay, az = a[0], a[1], a[2], a[3]
    bw, bx, by, bz = b[0], b[1], b[2], b[3]
    return jnp.stack([
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ])


def quat_rotate(q, v):
    """Rotate ``v`` (3,) from the frame of ``q`` to the world frame."""
    w, u = q[0], q[1:]
    t = 2.0 * jnp.cross(u, v)
    return v + w * t + jnp.cross(u, t)


def quat_rotate_inverse(q, v):
    """Express the world vector ``v`` (3,) in the frame of ``q`` (Isaac's quat_rotate_inverse)."""
    return quat_rotate(quat_conjugate(q), v)


def euler_from_quat(q):
    """(roll, pitch, yaw) of ``q``, each wrapped to ``[-pi, pi]``."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    roll = jnp.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = jnp.arcsin(jnp.clip(2.0 * (w * y - z * x), -1.0, 1.0))
    yaw = jnp.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return jnp.stack([roll, pitch, yaw])


def projected_gravity(q):
    """Unit gravity direction ``(0, 0, -1)`` in the frame of ``q``."""
    return quat_rotate_inverse(q, jnp.array([0.0, 0.0, -1.0], dtype=q.dtype))


def wrap_angle(a):
    """Wrap angles to ``[-pi, pi]``."""
    return jnp.arctan2(jnp.sin(a), jnp.cos(a))


def quat_from_euler(roll, pitch, yaw):
    """Unit quaternion of (roll, pitch, yaw), the inverse of ``euler_from_quat``."""
    cr, sr = jnp.cos(roll / 2), jnp.sin(roll / 2)
    cp, sp = jnp.cos(pitch / 2), jnp.sin(pitch / 2)
    cy, sy = jnp.cos(yaw / 2), jnp.sin(yaw / 2)
    return jnp.stack([
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ])

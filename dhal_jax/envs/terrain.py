"""The ground of a scene: its start pads and the ground height under a point.

``spawn_pads`` reads the scene's start pads, the custom numeric ``spawn_pads`` (x y z of
each pad centre; mjcf/scene_rough.xml, written by mjcf/make_rough.py): with
``EnvConfig.spawn_pads`` the reset puts the robot and board on a random one of them, shifted
from the keyframes (which stand at the origin, on z = 0) by the pad's x, y and z.

``HeightField.of_floor`` is the ground height under any x, y where the scene's ``floor`` geom
is a height field (uneven, rough): bilinear in its samples, clamped at its edges. Elsewhere
(a plane ``floor``: flat, slope, step) it is None and the ground is z = 0, the ramp and step
boxes of the slope and step scenes not counted. The critic's feet heights and the push
group's feet-distance term measure from this ground.

``step_plate`` finds the course scene's box step (``mjcf/make_course.py``), whose height the
env sets per episode (``EnvConfig.step_height_range``); the ground lookup leaves it out, as
it does the test scenes' boxes.
"""

import dataclasses

import jax.numpy as jnp
import mujoco
import numpy as np

PADS_NUMERIC = "spawn_pads"
PLATE_GEOM = "step_plate"


def spawn_pads(model: mujoco.MjModel):
    """(P, 3) float32 x, y, z of the scene's start pads, or None where it declares none."""
    i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_NUMERIC, PADS_NUMERIC)
    if i < 0:
        return None
    adr, size = int(model.numeric_adr[i]), int(model.numeric_size[i])
    if size == 0 or size % 3:
        raise ValueError(f"numeric {PADS_NUMERIC!r} must hold x y z per pad, got {size} values")
    return np.asarray(model.numeric_data[adr:adr + size], np.float32).reshape(-1, 3)


def step_plate(model: mujoco.MjModel):
    """(geom id, half height) of the scene's step plate box, or None where it has none."""
    i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, PLATE_GEOM)
    if i < 0:
        return None
    if model.geom_type[i] != mujoco.mjtGeom.mjGEOM_BOX or model.geom_bodyid[i] != 0:
        raise ValueError(f"geom {PLATE_GEOM!r} must be a box of the world body")
    return int(i), float(model.geom_size[i, 2])


@dataclasses.dataclass(frozen=True, eq=False)
class HeightField:
    """World z of a height-field floor's samples (rows along +y, columns along +x)."""

    z: jnp.ndarray          # (nrow, ncol)
    origin: np.ndarray      # (2,) x, y of sample [0, 0]
    cell: np.ndarray        # (2,) sample spacing along x, y

    @staticmethod
    def of_floor(model: mujoco.MjModel):
        """The ``floor`` geom's height field, or None where the floor is no height field."""
        g = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "floor")
        if g < 0 or model.geom_type[g] != mujoco.mjtGeom.mjGEOM_HFIELD:
            return None
        if model.geom_bodyid[g] != 0 or not np.allclose(model.geom_quat[g], [1, 0, 0, 0]):
            raise ValueError("the height-field floor must be an unrotated world geom")
        h = model.geom_dataid[g]
        nrow, ncol = int(model.hfield_nrow[h]), int(model.hfield_ncol[h])
        rx, ry, top, _ = model.hfield_size[h]
        adr = int(model.hfield_adr[h])
        data = np.asarray(model.hfield_data[adr:adr + nrow * ncol]).reshape(nrow, ncol)
        pos = model.geom_pos[g]
        return HeightField(z=jnp.asarray(pos[2] + top * data, jnp.float32),
                           origin=np.array([pos[0] - rx, pos[1] - ry]),
                           cell=np.array([2 * rx / (ncol - 1), 2 * ry / (nrow - 1)]))

    def height(self, xy) -> jnp.ndarray:
        """Ground z under the points ``xy`` (..., 2): (...)."""
        nrow, ncol = self.z.shape
        u = (xy - jnp.asarray(self.origin, jnp.float32)) / jnp.asarray(self.cell, jnp.float32)
        u = jnp.clip(u, 0.0, jnp.array([ncol - 1, nrow - 1], jnp.float32))
        i = jnp.minimum(jnp.floor(u).astype(jnp.int32), jnp.array([ncol - 2, nrow - 2]))
        f = u - i
        c, r = i[..., 0], i[..., 1]
        fx, fy = f[..., 0], f[..., 1]
        low = self.z[r, c] * (1 - fx) + self.z[r, c + 1] * fx
        high = self.z[r + 1, c] * (1 - fx) + self.z[r + 1, c + 1] * fx
        return low * (1 - fy) + high * fy


def ground_under_feet(terrain, feet_pos) -> jnp.ndarray:
    """Ground z under each foot ``feet_pos`` (4, 3) on ``terrain`` (a ``HeightField``), or
    0.0 where the floor is no height field (``terrain`` None)."""
    return 0.0 if terrain is None else terrain.height(feet_pos[:, :2])

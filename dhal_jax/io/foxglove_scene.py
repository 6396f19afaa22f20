"""The MuJoCo model as a Foxglove 3D scene: body frames and geoms as scene entities.

Every body except the world gets a ``foxglove.FrameTransform`` to its parent body, computed
from a ``qpos`` with ``mujoco.mj_kinematics``. Every geom becomes one ``foxglove.SceneEntity``
(id ``geom_label``) in its body's frame, built from Foxglove primitives: box -> cube, sphere
and ellipsoid -> sphere, cylinder -> cylinder, capsule -> cylinder + two end spheres, plane ->
a square of two triangles, height field and mesh -> triangle lists. Colours are the model's
(the geom's rgba, or its material's tinted by the texture's mean colour, as MuJoCo renders a
geom whose rgba is left at the default).
"""

import mujoco
import numpy as np
from foxglove import messages as fm

#: Topics of the scene groups (``scene_groups``) that never move: written once.
STATIC_TOPICS = ("/scene/terrain", "/scene/collision")
#: Half side (m) of the square drawn for an infinite MuJoCo plane (size 0).
PLANE_HALF_SIZE = 25.0
#: Geom groups MuJoCo's viewer hides by default; in go1.xml, the collision-only geoms.
HIDDEN_GROUPS = (3, 4, 5)
_DEFAULT_RGBA = (0.5, 0.5, 0.5, 1.0)
_G = mujoco.mjtGeom


def body_name(model, body: int) -> str:
    """The body's name (``world`` for body 0), or ``body_<id>`` for an unnamed body."""
    return mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, body) or f"body_{body}"


def geom_label(model, geom: int) -> str:
    """The geom's name, or ``<body>_geom<id>`` for an unnamed geom: its scene entity id."""
    name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, geom)
    return name or f"{body_name(model, int(model.geom_bodyid[geom]))}_geom{geom}"


def timestamp(ns: int) -> fm.Timestamp:
    return fm.Timestamp(int(ns // 1_000_000_000), int(ns % 1_000_000_000))


def _vec(v) -> fm.Vector3:
    return fm.Vector3(x=float(v[0]), y=float(v[1]), z=float(v[2]))


def _quat(wxyz) -> fm.Quaternion:
    return fm.Quaternion(x=float(wxyz[1]), y=float(wxyz[2]), z=float(wxyz[3]), w=float(wxyz[0]))


def _pose(pos, wxyz) -> fm.Pose:
    return fm.Pose(position=_vec(pos), orientation=_quat(wxyz))


def color(rgba) -> fm.Color:
    return fm.Color(r=float(rgba[0]), g=float(rgba[1]), b=float(rgba[2]), a=float(rgba[3]))


def frame_transforms(model, data, stamp_ns: int) -> fm.FrameTransforms:
    """Parent-body -> body transforms of every body but the world, from ``data``'s kinematics."""
    stamp, out = timestamp(stamp_ns), []
    inverse, rotated, relative = np.zeros(4), np.zeros(3), np.zeros(4)
    for body in range(1, model.nbody):
        parent = int(model.body_parentid[body])
        mujoco.mju_negQuat(inverse, data.xquat[parent])
        mujoco.mju_rotVecQuat(rotated, data.xpos[body] - data.xpos[parent], inverse)
        mujoco.mju_mulQuat(relative, inverse, data.xquat[body])
        out.append(fm.FrameTransform(timestamp=stamp, parent_frame_id=body_name(model, parent),
                                     child_frame_id=body_name(model, body),
                                     translation=_vec(rotated), rotation=_quat(relative)))
    return fm.FrameTransforms(transforms=out)


def geom_rgba(model, geom: int) -> np.ndarray:
    """RGBA of a geom as MuJoCo draws it (material colour when the geom's rgba is the default)."""
    rgba = np.array(model.geom_rgba[geom], dtype=float)
    mat = int(model.geom_matid[geom])
    if mat < 0 or not np.allclose(rgba, _DEFAULT_RGBA):
        return rgba
    rgba = np.array(model.mat_rgba[mat], dtype=float)
    tex = int(model.mat_texid[mat, int(mujoco.mjtTextureRole.mjTEXROLE_RGB)])
    if tex >= 0:
        n, ch = model.tex_height[tex] * model.tex_width[tex], model.tex_nchannel[tex]
        texels = model.tex_data[model.tex_adr[tex]:model.tex_adr[tex] + n * ch].reshape(n, ch)
        rgba[:3] *= texels[:, :3].mean(axis=0) / 255.0
    return rgba


def _triangles(points: np.ndarray, faces: np.ndarray, rgba, pose, shade=None):
    """A triangle list; ``shade`` (per point, in [0, 1]) darkens the points' colours."""
    colors = [] if shade is None else [color((*(np.asarray(rgba[:3]) * s), rgba[3])) for s in shade]
    return fm.TriangleListPrimitive(pose=pose, points=[fm.Point3(x=float(x), y=float(y), z=float(z))
                                                       for x, y, z in points],
                                    color=color(rgba), colors=colors,
                                    indices=[int(i) for i in faces.reshape(-1)])


def _hfield(model, hfield: int):
    """Points and faces of a height field's top surface (rows along y, columns along x)."""
    rows, cols = int(model.hfield_nrow[hfield]), int(model.hfield_ncol[hfield])
    size_x, size_y, top, _ = model.hfield_size[hfield]
    adr = model.hfield_adr[hfield]
    z = model.hfield_data[adr:adr + rows * cols].reshape(rows, cols) * top
    x, y = np.meshgrid(np.linspace(-size_x, size_x, cols), np.linspace(-size_y, size_y, rows))
    corner = (np.arange(rows - 1)[:, None] * cols + np.arange(cols - 1)[None]).reshape(-1)
    faces = np.concatenate([np.stack([corner, corner + 1, corner + cols + 1], 1),
                            np.stack([corner, corner + cols + 1, corner + cols], 1)])
    return np.stack([x, y, z], -1).reshape(-1, 3), faces, z.reshape(-1) / max(top, 1e-9)


def geom_primitives(model, geom: int, rgba=None) -> dict:
    """``{primitive list name: [primitives]}`` of a geom in its body's frame (module docstring)."""
    kind, size = int(model.geom_type[geom]), model.geom_size[geom]
    pos, quat = model.geom_pos[geom], model.geom_quat[geom]
    rgba = geom_rgba(model, geom) if rgba is None else rgba
    pose, fill = _pose(pos, quat), color(rgba)
    if kind == _G.mjGEOM_BOX:
        return {"cubes": [fm.CubePrimitive(pose=pose, size=_vec(2 * size), color=fill)]}
    if kind in (_G.mjGEOM_SPHERE, _G.mjGEOM_ELLIPSOID):
        diameter = 2 * (size if kind == _G.mjGEOM_ELLIPSOID else np.full(3, size[0]))
        return {"spheres": [fm.SpherePrimitive(pose=pose, size=_vec(diameter), color=fill)]}
    if kind in (_G.mjGEOM_CYLINDER, _G.mjGEOM_CAPSULE):
        radius, half = size[0], size[1]
        extent = _vec((2 * radius, 2 * radius, 2 * half))
        out = {"cylinders": [fm.CylinderPrimitive(pose=pose, size=extent, bottom_scale=1.0,
                                                  top_scale=1.0, color=fill)]}
        if kind == _G.mjGEOM_CAPSULE:
            ends = []
            for sign in (-1.0, 1.0):
                offset = np.zeros(3)
                mujoco.mju_rotVecQuat(offset, np.array([0.0, 0.0, sign * half]), quat)
                ends.append(fm.SpherePrimitive(pose=_pose(pos + offset, quat),
                                               size=_vec(np.full(3, 2 * radius)), color=fill))
            out["spheres"] = ends
        return out
    if kind == _G.mjGEOM_PLANE:
        hx, hy = (s if s > 0 else PLANE_HALF_SIZE for s in size[:2])
        corners = np.array([[-hx, -hy, 0], [hx, -hy, 0], [hx, hy, 0], [-hx, hy, 0]])
        return {"triangles": [_triangles(corners, np.array([[0, 1, 2], [0, 2, 3]]), rgba, pose)]}
    if kind == _G.mjGEOM_HFIELD:
        points, faces, height = _hfield(model, int(model.geom_dataid[geom]))
        return {"triangles": [_triangles(points, faces, rgba, pose, shade=0.75 + 0.25 * height)]}
    if kind == _G.mjGEOM_MESH:
        mesh = int(model.geom_dataid[geom])
        vert, face = model.mesh_vertadr[mesh], model.mesh_faceadr[mesh]
        verts = model.mesh_vert[vert:vert + model.mesh_vertnum[mesh]]
        faces = model.mesh_face[face:face + model.mesh_facenum[mesh]]
        return {"triangles": [_triangles(verts, faces, rgba, pose)]}
    raise ValueError(f"geom {geom_label(model, geom)!r} has a type ({kind}) with no Foxglove primitive")


def geom_entity(model, geom: int, stamp_ns: int, primitives: dict | None = None) -> fm.SceneEntity:
    """One geom as a scene entity locked to its body's frame (``primitives``: the geom's
    ``geom_primitives``, built here if not given)."""
    primitives = geom_primitives(model, geom) if primitives is None else primitives
    return fm.SceneEntity(timestamp=timestamp(stamp_ns),
                          frame_id=body_name(model, int(model.geom_bodyid[geom])),
                          id=geom_label(model, geom), frame_locked=True, **primitives)


def scene_groups(model) -> dict:
    """``{"terrain", "bodies", "collision"}`` -> geom ids: the world body's geoms (ground, steps,
    ramps, height fields), the other bodies' geoms shown by default, those in ``HIDDEN_GROUPS``."""
    groups = {"terrain": [], "bodies": [], "collision": []}
    for geom in range(model.ngeom):
        if model.geom_bodyid[geom] == 0:
            groups["terrain"].append(geom)
        else:
            groups["collision" if model.geom_group[geom] in HIDDEN_GROUPS else "bodies"].append(geom)
    return groups


class ModelScene:
    """Scene updates of a model: the static groups, and the moving bodies with the geoms of
    ``highlight_body`` in a given colour (primitives built once per colour)."""

    def __init__(self, model, highlight_body: str):
        self.model = model
        self.groups = scene_groups(model)
        body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, highlight_body)
        if body < 0:
            raise ValueError(f"model has no body {highlight_body!r}")
        self.highlight = {g for g in self.groups["bodies"] if model.geom_bodyid[g] == body}
        self.primitives = {g: geom_primitives(model, g) for g in self.groups["bodies"]}
        self.recoloured = {}

    def static_updates(self, stamp_ns: int) -> dict:
        """``{topic: SceneUpdate}`` of the non-empty static groups."""
        return {f"/scene/{group}": fm.SceneUpdate(entities=[geom_entity(self.model, g, stamp_ns)
                                                            for g in self.groups[group]])
                for group in ("terrain", "collision") if self.groups[group]}

    def _primitives(self, geom: int, rgba: tuple) -> dict:
        if geom not in self.highlight:
            return self.primitives[geom]
        if (geom, rgba) not in self.recoloured:
            self.recoloured[geom, rgba] = geom_primitives(self.model, geom, rgba)
        return self.recoloured[geom, rgba]

    def bodies_update(self, stamp_ns: int, highlight_rgba: tuple) -> fm.SceneUpdate:
        """Every geom of the moving bodies (topic ``/scene/bodies``)."""
        return fm.SceneUpdate(entities=[
            geom_entity(self.model, g, stamp_ns, self._primitives(g, highlight_rgba))
            for g in self.groups["bodies"]])

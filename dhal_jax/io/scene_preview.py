"""A picture of a rollout MCAP's 3D scene, as Foxglove's 3D panel shows it.

    python -m dhal_jax.io.scene_preview ROLLOUT.mcap [--time S] [--out PNG] [--elev DEG --azim DEG]

The latest ``/tf`` transforms and ``/scene/*`` entities (``dhal_jax.io.mcap_log``) at a log
time, composed down from ``world`` and drawn with mplot3d: the topics that the default layout
shows, its followed frame (the trunk) at the centre, the terrain cropped to a square around it.
"""

import json
from itertools import product
from pathlib import Path
from typing import NamedTuple

import numpy as np
from matplotlib.figure import Figure
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory
from mpl_toolkits.mplot3d.art3d import Line3DCollection, Poly3DCollection
from scipy.spatial.transform import Rotation

from dhal_jax.cli import print_error
from dhal_jax.config_utils import ConfigError, OneLineParser, check
from dhal_jax.io.files import atomic_path
from dhal_jax.resources import package_path

#: The 3D panel of the default layout (``dhal_jax.io.mcap_log.FOXGLOVE_LAYOUT``): its topics
#: (visible or not) and followed frame.
PANEL = json.loads(package_path("assets", "foxglove_layout.json").read_text())["configById"]["3D!scene"]
TERRAIN_TOPIC = "/scene/terrain"
#: Half sides (m) of the terrain square drawn around the followed frame and of the view box.
CROP_HALF, VIEW_HALF = 5.0, 0.4
#: Default camera elevation and azimuth (degrees): right of and a little ahead of a robot heading +x.
ELEV, AZIM = 15.0, -70.0
LIGHT = np.array([0.4, -0.3, 1.0]) / np.linalg.norm([0.4, -0.3, 1.0])
#: Largest side (m) of the tiles a cube's faces and a cylinder's side are cut into.
TILE = 0.04


class Scene(NamedTuple):
    """The log at ``time_s`` (s from its start): ``{child: (parent, parent <- child 4x4)}``
    and ``{topic: {entity id: SceneEntity}}``."""
    time_s: float
    transforms: dict
    entities: dict


def matrix(position, orientation) -> np.ndarray:
    """4x4 transform of a Foxglove position (Vector3) and orientation (Quaternion)."""
    out = np.eye(4)
    out[:3, :3] = Rotation.from_quat((orientation.x, orientation.y, orientation.z, orientation.w)).as_matrix()
    out[:3, 3] = position.x, position.y, position.z
    return out


def world_transforms(transforms: dict, root: str = "world") -> dict:
    """``{frame: root <- frame 4x4}`` of ``{child: (parent, parent <- child 4x4)}``."""
    out = {root: np.eye(4)}
    for frame in transforms:
        chain = [frame]             # up to a frame already resolved, then back down
        while chain[-1] not in out:
            check(chain[-1] in transforms and len(chain) <= len(transforms),
                  f"frame {frame!r} does not reach {root!r}")
            chain.append(transforms[chain[-1]][0])
        for child in reversed(chain[:-1]):
            out[child] = out[transforms[child][0]] @ transforms[child][1]
    return out


def read_scene(path: Path, time_s: float | None = None) -> Scene:
    """The transforms and the entities of the visible scene topics in the MCAP at ``path`` at
    ``time_s`` (default: the middle of the log); ConfigError for a bad file or time."""
    check(path.is_file(), f"no file {path}")
    topics = [t for t, cfg in PANEL["topics"].items() if cfg.get("visible", True)]
    transforms, entities = {}, {}
    try:
        with open(path, "rb") as f:
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            stats = getattr(reader.get_summary(), "statistics", None)
            check(stats is not None, f"{path} has no MCAP summary")
            length = (stats.message_end_time - stats.message_start_time) / 1e9
            time_s = length / 2 if time_s is None else time_s
            check(0 <= time_s <= length, f"--time {time_s} is outside the log (0 to {length:.2f} s)")
            end = stats.message_start_time + round(time_s * 1e9)
            for _, channel, _, msg in reader.iter_decoded_messages(["/tf", *topics], ending_at=end):
                if channel.topic == "/tf":
                    transforms.update({x.child_frame_id: (x.parent_frame_id,
                                                          matrix(x.translation, x.rotation))
                                       for x in msg.transforms})
                    continue
                shown = entities.setdefault(channel.topic, {})
                for deletion in msg.deletions:      # type 1: every entity, 0: the matching id
                    shown.clear() if deletion.type == 1 else shown.pop(deletion.id, None)
                shown.update({e.id: e for e in msg.entities})
    except (McapError, EOFError) as err:
        raise ConfigError(f"{path} is not a readable MCAP file ({err})") from None
    check(transforms, f"{path} has no /tf message by {time_s} s")
    return Scene(time_s, transforms, entities)


def _grid_quads(grid: np.ndarray) -> list:
    """Quads between neighbouring points of a (rows, cols, 3) grid."""
    return [grid[[i, i, i + 1, i + 1], [j, j + 1, j + 1, j]]
            for i in range(grid.shape[0] - 1) for j in range(grid.shape[1] - 1)]


def _steps(length: float) -> np.ndarray:
    """-0.5 to 0.5 in steps of at most ``TILE`` / ``length``."""
    return np.linspace(-0.5, 0.5, int(np.ceil(length / TILE)) + 1 if length > 0 else 2)


def _rings(radius: np.ndarray, height: np.ndarray, size: np.ndarray) -> np.ndarray:
    """(rings, 17, 3) points of a surface of revolution about z, scaled by ``size``."""
    phi = np.linspace(0, 2 * np.pi, 17)
    return np.stack([np.outer(radius, np.cos(phi)), np.outer(radius, np.sin(phi)),
                     np.repeat(height[:, None], phi.size, 1)], -1) * size


def _triangle_indices(prim, num_points: int) -> np.ndarray:
    """(n, 3) point indices of a triangle list (without indices: consecutive points)."""
    indices = np.array(prim.indices, dtype=int) if len(prim.indices) else np.arange(num_points)
    return indices[: len(indices) // 3 * 3].reshape(-1, 3)


def local_faces(kind: str, prim) -> list:
    """Faces (arrays of points) of one primitive in its pose's frame."""
    if kind == "triangles":
        points = np.array([[p.x, p.y, p.z] for p in prim.points]).reshape(-1, 3)
        return list(points[_triangle_indices(prim, len(points))])
    size = np.array([prim.size.x, prim.size.y, prim.size.z])
    if kind == "cubes":             # faces in tiles, so that depth sorting holds near other geoms
        faces = []
        for axis, side in product(range(3), (-0.5, 0.5)):
            u, v = (a for a in range(3) if a != axis)
            grid = np.full((*(_steps(size[a]).size for a in (u, v)), 3), side)
            grid[..., u], grid[..., v] = np.meshgrid(_steps(size[u]), _steps(size[v]), indexing="ij")
            faces += _grid_quads(grid * size)
        return faces
    if kind == "spheres":
        theta = np.linspace(0, np.pi, 9)
        return _grid_quads(_rings(0.5 * np.sin(theta), 0.5 * np.cos(theta), size))
    z = _steps(size[2])
    scale = prim.bottom_scale + (z + 0.5) * (prim.top_scale - prim.bottom_scale)
    rings = _rings(0.5 * scale, z, size)
    return _grid_quads(rings) + [ring[:-1] for ring, s in zip(rings[[0, -1]], scale[[0, -1]]) if s > 0]


def entity_faces(entity, frame: np.ndarray) -> tuple:
    """``(faces, rgba)`` of an entity's primitives in world coordinates (``frame``: world <-
    the entity's frame); a triangle list's point colours average per face."""
    faces, colours = [], []
    for kind in ("cubes", "spheres", "cylinders", "triangles"):
        for prim in getattr(entity, kind):
            pose = frame @ matrix(prim.pose.position, prim.pose.orientation)
            local = local_faces(kind, prim)
            faces += [face @ pose[:3, :3].T + pose[:3, 3] for face in local]
            if kind == "triangles" and len(prim.colors) == len(prim.points) > 0:
                rgba = np.array([[c.r, c.g, c.b, c.a] for c in prim.colors])
                colours += list(rgba[_triangle_indices(prim, len(rgba))].mean(1))
            else:
                colours += [np.array([prim.color.r, prim.color.g, prim.color.b, prim.color.a])] * len(local)
    return faces, colours


def clip_square(face: np.ndarray, lo, hi) -> np.ndarray | None:
    """``face`` clipped (Sutherland-Hodgman) to the xy square ``lo``-``hi``; None if nothing is left."""
    for axis, sign, edge in ((0, 1, lo[0]), (0, -1, hi[0]), (1, 1, lo[1]), (1, -1, hi[1])):
        inside = sign * (face[:, axis] - edge)          # >= 0 inside
        out = []
        for k, nxt in enumerate(np.roll(np.arange(len(face)), -1)):
            if inside[k] >= 0:
                out.append(face[k])
            if (inside[k] >= 0) != (inside[nxt] >= 0):
                out.append(face[k] + (face[nxt] - face[k]) * inside[k] / (inside[k] - inside[nxt]))
        if len(out) < 3:
            return None
        face = np.array(out)
    return face


def scene_layers(scene: Scene, frames: dict, centre) -> list:
    """``[(faces, colours)]`` in drawing order: each terrain entity clipped to the square of half
    side ``CROP_HALF`` around ``centre`` (the lowest top first), then all the bodies in one
    layer that mplot3d sorts by depth."""
    terrain, bodies = [], ([], [])
    lo, hi = centre[:2] - CROP_HALF, centre[:2] + CROP_HALF
    for topic, entities in sorted(scene.entities.items()):
        for entity in entities.values():
            check(entity.frame_id in frames, f"entity {entity.id!r}: no transform for {entity.frame_id!r}")
            faces, colours = entity_faces(entity, frames[entity.frame_id])
            if topic != TERRAIN_TOPIC:
                bodies[0].extend(faces)
                bodies[1].extend(colours)
                continue
            near = [(f, c) for f, c in zip(faces, colours)         # bounding box meets the square
                    if np.all(f[:, :2].max(0) >= lo) and np.all(f[:, :2].min(0) <= hi)]
            kept = [(cut, c) for f, c in near if (cut := clip_square(f, lo, hi)) is not None]
            if kept:
                top = max(f[:, 2].max() for f, _ in kept)
                terrain.append((top, [f for f, _ in kept], [c for _, c in kept]))
    return [layer[1:] for layer in sorted(terrain, key=lambda layer: layer[0])] + [bodies]


def _shaded(faces: list, colours: list) -> np.ndarray:
    """Face colours darkened by the angle between the face's normal and ``LIGHT``."""
    normals = np.array([np.cross(f, np.roll(f, -1, 0)).sum(0) for f in faces])     # area vectors
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
    out = np.array(colours, dtype=float)
    out[:, :3] *= (0.45 + 0.55 * np.abs(normals @ LIGHT))[:, None]
    return out


def draw(scene: Scene, out: Path, elev: float = ELEV, azim: float = AZIM, size_px=(1000, 700)) -> Path:
    """Draw ``scene`` into the PNG ``out``, centred on the layout's followed frame, over the
    layout's 1 m ground grid."""
    frames = world_transforms(scene.transforms)
    follow = PANEL["followTf"]
    check(follow in frames, f"the log has no {follow!r} frame")
    centre = frames[follow][:3, 3]
    lo, hi = centre[:2] - CROP_HALF, centre[:2] + CROP_HALF
    grid = ([[(x, lo[1], 0.002), (x, hi[1], 0.002)] for x in np.arange(np.ceil(lo[0]), hi[0])]
            + [[(lo[0], y, 0.002), (hi[0], y, 0.002)] for y in np.arange(np.ceil(lo[1]), hi[1])])
    fig = Figure(figsize=(size_px[0] / 100, size_px[1] / 100), dpi=100)
    ax = fig.add_axes((0, 0, 1, 1), projection="3d", computed_zorder=False)
    ax.add_collection3d(Line3DCollection(grid, colors=PANEL["layers"]["grid"]["color"], linewidths=0.8,
                                         zorder=0.5, clip_on=False), autolim=False)
    layers = scene_layers(scene, frames, centre)
    for z, (faces, colours) in enumerate(layers):
        if faces:               # edges in the face colour: no seams between neighbouring faces
            shaded = _shaded(faces, colours)
            ax.add_collection3d(Poly3DCollection(faces, facecolors=shaded, edgecolors=shaded, zorder=z,
                                                 linewidths=0.3 if z == len(layers) - 1 else 1.0,
                                                 clip_on=False), autolim=False)
    ax.set(**{f"{axis}lim": (c - VIEW_HALF, c + VIEW_HALF) for axis, c in zip("xyz", centre)})
    ax.set_box_aspect((1, 1, 1))
    ax.set_proj_type("persp", focal_length=1 / np.tan(np.radians(PANEL["cameraState"]["fovy"]) / 2))
    ax.view_init(elev=elev, azim=azim)
    ax.set_axis_off()
    fig.text(0.02, 0.02, f"t = {scene.time_s:.2f} s", fontsize=11)
    # mplot3d pads faces of fewer points with unset (masked) ones, which may overflow when projected
    with np.errstate(over="ignore", invalid="ignore"), atomic_path(out) as tmp:
        fig.savefig(tmp, format="png")
    return out


def main(argv=None) -> int:
    """``python -m dhal_jax.io.scene_preview ROLLOUT.mcap``: a PNG of the log's 3D scene."""
    parser = OneLineParser(prog="python -m dhal_jax.io.scene_preview", description=main.__doc__)
    parser.add_argument("mcap", help="rollout MCAP (python -m dhal_jax.play writes rollout.mcap)")
    parser.add_argument("--time", type=float, default=None,
                        help="log time in s from the start (default: the middle)")
    parser.add_argument("--out", default=None, help="PNG path (default scene.png beside the MCAP)")
    parser.add_argument("--elev", type=float, default=ELEV, help="camera elevation in degrees")
    parser.add_argument("--azim", type=float, default=AZIM, help="camera azimuth in degrees")
    try:
        args = parser.parse_args(argv)      # a bad argument: ConfigError, one line
        path = Path(args.mcap)
        out = Path(args.out) if args.out else path.with_name("scene.png")
        draw(read_scene(path, args.time), out, args.elev, args.azim)
    except (OSError, ValueError) as err:     # ConfigError is a ValueError
        return print_error(err)
    print(out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

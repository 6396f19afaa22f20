"""Writes mjcf/rough.png and mjcf/scene_rough.xml: the rough-ground training world (seed 1).

One height field ("floor", 0.1 m cells, 561 x 401 samples = 56 m x 40 m) holds 15 patches of
8 m x 8 m on a 5 x 3 grid (x by y, the middle patch centred on the origin) inside an 8 m wide
level margin, closed by a 0.32 m rim along the outer edge. Every patch has a level start pad
at its centre (level within at least 1 m of it); the scene lists the pads in its custom numeric
``spawn_pads`` (x y z of each pad centre), where the env's reset puts the robot and board
(``EnvConfig.spawn_pads``). Patch kinds (``s`` = Chebyshev distance from the patch centre,
``h0`` = the level ground between patches, world z = 0):

    flat              level ground
    bumps_3cm/_4cm    smoothed uniform noise (as make_uneven.py, another random field) from
                      0 to 3 cm (scene_uneven.xml's range) or 4 cm; level within 1 m of the
                      centre, blending in by 1.5 m and out over the patch's outer 0.5 m
    ramp_up_5/10deg   a square pit: the pad sits 1.8 m x tan(a) (0.1575, 0.3175 m) below h0,
                      ramps of a degrees (scene_slope.xml's incline is 10) rise from s = 1 m
                      to s = 2.8 m, then level h0 to the patch edge
    ramp_down_5/10deg the same as a hill: the pad on top, the ramps falling to h0
    step_up_1/2cm     a square band raised by 1 or 2 cm (scene_step.xml's step is 1.5 cm) from
                      s = 1.2 m to s = 2.8 m: from the pad one step up, then one step down
    step_down_1/2cm   the same band sunk by 1 or 2 cm: one step down, then one step up

Heights are whole levels of 2.5 mm (the PNG's 8 bits over 0.6375 m, level 127 = h0): the
10 degree pit's pad is level 0 and the rim level 255, so MuJoCo's normalisation of the image
to [0, 1] keeps every level exact. A height-field step rises over one 0.1 m cell.
Run: python mjcf/make_rough.py
"""

from pathlib import Path

import imageio.v3 as iio
import numpy as np

SEED = 1                    # make_uneven.py's test terrain uses seed 0
CELL = 0.1                  # m
PATCH = 8.0                 # m, side of a patch
COLS, ROWS = 5, 3           # patches along x, along y
MARGIN = 8.0                # m of level ground around the patches
RIM = 0.2                   # m, width of the rim at the outer edge
LEVEL = 0.0025              # m per PNG level
BASE = 127                  # PNG level of the ground between patches (world z = 0)
PAD = 1.0                   # m, Chebyshev half width of the level start pad
RAMP_LENGTH = 1.8           # m, horizontal run of a pit's or hill's ramps
STEP_BAND = (1.2, 2.8)      # m, Chebyshev distances of a step patch's two steps from its centre
BUMP_FLAT, BUMP_BLEND, BUMP_EDGE = 1.0, 0.5, 0.5   # m: level disc, blend-in, fade-out at the edge
SMOOTH = 3                  # box-filter half width of the bumps, in cells

#: Patch kinds, rows from -y to +y, columns from -x to +x (the middle one is at the origin).
LAYOUT = (
    ("ramp_down_5deg", "step_down_1cm", "bumps_3cm", "flat", "ramp_up_10deg"),
    ("step_down_2cm", "bumps_4cm", "flat", "step_up_2cm", "bumps_3cm"),
    ("flat", "ramp_up_5deg", "step_up_1cm", "ramp_down_10deg", "bumps_4cm"),
)
KINDS = ("flat", "bumps_3cm", "bumps_4cm", "ramp_up_5deg", "ramp_up_10deg", "ramp_down_5deg",
         "ramp_down_10deg", "step_up_1cm", "step_up_2cm", "step_down_1cm", "step_down_2cm")

HALF_X = COLS * PATCH / 2 + MARGIN      # 28 m
HALF_Y = ROWS * PATCH / 2 + MARGIN      # 20 m
NX = int(round(2 * HALF_X / CELL)) + 1  # 561 samples along x
NY = int(round(2 * HALF_Y / CELL)) + 1  # 401 samples along y
N_PATCH = int(round(PATCH / CELL)) + 1  # 81 samples across a patch, edges shared


def kind_parameter(kind: str) -> float:
    """The kind's size: bump and step heights in m, ramp angles in degrees (0 for flat)."""
    if kind == "flat":
        return 0.0
    value = kind.rsplit("_", 1)[1]
    return float(value[:-3]) if value.endswith("deg") else float(value[:-2]) / 100


def ramp_levels(degrees: float) -> int:
    """Height of a pit's or hill's pad below or above the ground, in levels."""
    return int(round(RAMP_LENGTH * np.tan(np.radians(degrees)) / LEVEL))


def patch_centres():
    """(ROWS, COLS, 2) centre x, y of every patch (m)."""
    xs = (np.arange(COLS) - (COLS - 1) / 2) * PATCH
    ys = (np.arange(ROWS) - (ROWS - 1) / 2) * PATCH
    return np.stack(np.meshgrid(xs, ys), axis=-1)


def _bumps(rng, s, r, height):
    """Smoothed noise on one patch's samples, 0..``height`` levels, level on the pad."""
    noise = rng.uniform(size=(N_PATCH + 2 * SMOOTH, N_PATCH + 2 * SMOOTH))
    kernel = np.ones(2 * SMOOTH + 1) / (2 * SMOOTH + 1)
    rows = np.apply_along_axis(lambda v: np.convolve(v, kernel, "valid"), 1, noise)
    smooth = np.apply_along_axis(lambda v: np.convolve(v, kernel, "valid"), 0, rows)
    smooth = (smooth - smooth.min()) / (smooth.max() - smooth.min())
    mask = (np.clip((r - BUMP_FLAT) / BUMP_BLEND, 0, 1)
            * np.clip((PATCH / 2 - s) / BUMP_EDGE, 0, 1))
    field = smooth * mask
    return np.round(height * field / field.max())


def patch_levels(kind: str, rng) -> np.ndarray:
    """(N_PATCH, N_PATCH) levels relative to BASE of one patch ([y, x], centre in the middle)."""
    local = (np.arange(N_PATCH) - N_PATCH // 2) * CELL
    dx, dy = np.meshgrid(local, local)
    s = np.round(np.maximum(np.abs(dx), np.abs(dy)), 6)
    r = np.hypot(dx, dy)
    size = kind_parameter(kind)
    if kind == "flat":
        return np.zeros_like(s)
    if kind.startswith("bumps"):
        return _bumps(rng, s, r, round(size / LEVEL))
    if kind.startswith("ramp"):
        depth = ramp_levels(size)
        rise = np.round(depth * np.clip((s - PAD) / RAMP_LENGTH, 0, 1))
        return rise - depth if kind.startswith("ramp_up") else depth - rise
    step = round(size / LEVEL) * (1 if kind.startswith("step_up") else -1)
    return np.where((s >= STEP_BAND[0]) & (s < STEP_BAND[1]), step, 0)


def height_map(seed: int = SEED):
    """(levels (NY, NX) uint8, rows along +y; pads: list of (kind, x, y, z))."""
    rng = np.random.default_rng(seed)
    levels = np.full((NY, NX), BASE, np.int64)
    rim = int(round(RIM / CELL))
    levels[:rim], levels[-rim:], levels[:, :rim], levels[:, -rim:] = 255, 255, 255, 255
    pads = []
    for row, kinds in enumerate(LAYOUT):
        for col, kind in enumerate(kinds):
            x, y = patch_centres()[row, col]
            ix, iy = int(round((x + HALF_X) / CELL)), int(round((y + HALF_Y) / CELL))
            half = N_PATCH // 2
            patch = BASE + patch_levels(kind, rng)
            levels[iy - half:iy + half + 1, ix - half:ix + half + 1] = patch
            pads.append((kind, float(x), float(y), float((patch[half, half] - BASE) * LEVEL)))
    assert levels.min() == 0 and levels.max() == 255, "the levels must span 0..255 (normalisation)"
    return levels.astype(np.uint8), pads


def scene_xml(pads) -> str:
    table = "\n".join(f"    {kind:<16} x {x:6.1f}  y {y:5.1f}  pad z {z:+.4f}" for kind, x, y, z in pads)
    data = "  ".join(f"{x:g} {y:g} {z:.4f}" for _, x, y, z in pads)
    size = f"{HALF_X:g} {HALF_Y:g} {255 * LEVEL:g} 0.1"
    return f"""<!--
  Rough-ground training scene (not an evaluation scenario), written by make_rough.py (seed 1):
  one {2 * HALF_X:g} m x {2 * HALF_Y:g} m height field ("floor", rough.png, {CELL:g} m cells) of {ROWS * COLS} patches of
  {PATCH:g} m x {PATCH:g} m on a {COLS} x {ROWS} grid, each with a level start pad at its centre, in an {MARGIN:g} m
  level margin with a {(255 - BASE) * LEVEL:.2f} m rim at the edge. The ground between patches is at z = 0.
  Patches (kind, centre, pad height):
{table}
  spawn_pads: x y z of each pad centre (the env's reset picks one per episode,
  EnvConfig.spawn_pads). Same robot, board and options as scene_flat.xml.
-->
{mujoco_xml("rough", "rough.png", size, f"{-BASE * LEVEL:g}", data, len(pads))}"""


def mujoco_xml(name: str, file: str, size: str, floor_z: str, pads: str, n_pads: int,
               geoms: str = "", contact: str = "") -> str:
    """The ``<mujoco>`` element of a pad scene on the height field ``file`` (make_rough.py and
    make_course.py): robot, board, floor, start pads, floor pairs, and any more ground
    ``geoms`` and ``contact`` pairs (MJCF lines)."""
    contact = f"\n  <contact>\n{contact}\n  </contact>" if contact else ""
    return f"""<mujoco model="go1 skateboard {name}">
  <include file="go1.xml"/>
  <include file="world.xml"/>
  <asset>
    <hfield name="{name}" file="{file}" size="{size}"/>
  </asset>
  <worldbody>
    <geom name="floor" type="hfield" hfield="{name}" pos="0 0 {floor_z}" material="grid"
          rgba="0.75 0.78 0.85 1"/>{geoms}
  </worldbody>
  <custom>
    <numeric name="spawn_pads" size="{3 * n_pads}" data="{pads}"/>
  </custom>
  <include file="pairs_floor.xml"/>{contact}
</mujoco>
"""


if __name__ == "__main__":
    here = Path(__file__).resolve().parent
    levels, pads = height_map()
    iio.imwrite(here / "rough.png", np.flipud(levels))     # image top = +y (MuJoCo's row order)
    (here / "scene_rough.xml").write_text(scene_xml(pads))

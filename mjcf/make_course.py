"""Writes mjcf/course.bin and mjcf/scene_course.xml: the obstacle-course training world.

The rough scene (make_rough.py) at the size of the test scenes' obstacles. One height field
("floor", 0.1 m cells, MuJoCo's binary format: int32 rows, int32 columns, float32 heights in
metres, rows from -y) of three parts, in an 8 m level margin closed by a 0.32 m rim:

    core        the rough scene's 15 patches of 8 m x 8 m (make_rough.LAYOUT, its seed, its
                heights), centred on the origin
    long ramps  a row of four 14 m x 14 m patches on the +y side: ``long_up_5deg``,
                ``long_up_10deg`` (square pits, the pad 6 m x tan(a) below the ground, ramps
                rising from s = 1 m to s = 7 m: the test ramp's 6 m at its 10 degrees) and
                ``long_down_5deg``, ``long_down_10deg`` (the same as hills)
    steps       a level strip on the -y side with the box ``step_plate`` (6 m along x, 12 m
                across, top 1.5 cm above the ground; the env draws each episode's height from
                ``EnvConfig.step_height_range``): a vertical step up, as in the single-step
                test scene, and one down at its far edge; four pads 1 m and 2 m before it

Every pad lists in the custom numeric ``spawn_pads`` (x y z), where the env's reset puts the
robot and board, heading +x. Run: python mjcf/make_course.py
"""

import importlib.util
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent


def _rough():
    spec = importlib.util.spec_from_file_location("make_rough", HERE / "make_rough.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


rough = _rough()

CELL = rough.CELL
MARGIN = rough.MARGIN
RIM, RIM_HEIGHT = rough.RIM, (255 - rough.BASE) * rough.LEVEL     # 0.2 m wide, 0.32 m high
CORE_HALF = np.array([rough.COLS * rough.PATCH / 2, rough.ROWS * rough.PATCH / 2])   # 20, 12 m
LONG_PATCH = 14.0                   # m, side of a long-ramp patch
LONG_PAD, LONG_RAMP = 1.0, 6.0      # m: level pad half width, horizontal run of the ramps
LONG_KINDS = ("long_up_5deg", "long_up_10deg", "long_down_5deg", "long_down_10deg")
STEP_STRIP = 14.0                   # m, depth (y) of the level strip holding the step plate
PLATE_HALF = (3.0, 6.0, 0.05)       # m, half sizes of the step plate box
STEP_HEIGHT = 0.015                 # m, the plate's top above the ground (nominal)
STEP_PAD_GAPS = (1.0, 2.0)          # m from a pad to the plate's near edge
STEP_PAD_YS = (-3.0, 3.0)           # m, pads' y offsets from the plate's centre line

LONG_Y = CORE_HALF[1] + LONG_PATCH / 2                   # 19 m
STEP_Y = -(CORE_HALF[1] + STEP_STRIP / 2)                # -19 m
HALF_X = max(CORE_HALF[0], len(LONG_KINDS) * LONG_PATCH / 2) + MARGIN    # 36 m
HALF_Y = CORE_HALF[1] + max(LONG_PATCH, STEP_STRIP) + MARGIN             # 34 m
NX = int(round(2 * HALF_X / CELL)) + 1
NY = int(round(2 * HALF_Y / CELL)) + 1
N_LONG = int(round(LONG_PATCH / CELL)) + 1
PLATE_XY = (0.0, STEP_Y)                                 # m, the step plate's centre


def long_centres() -> np.ndarray:
    """(4, 2) centre x, y of the long-ramp patches, from -x to +x."""
    xs = (np.arange(len(LONG_KINDS)) - (len(LONG_KINDS) - 1) / 2) * LONG_PATCH
    return np.stack([xs, np.full_like(xs, LONG_Y)], axis=-1)


def long_patch(kind: str) -> np.ndarray:
    """(N_LONG, N_LONG) heights (m) of one long-ramp patch, 0 at its edge."""
    local = (np.arange(N_LONG) - N_LONG // 2) * CELL
    dx, dy = np.meshgrid(local, local)
    s = np.round(np.maximum(np.abs(dx), np.abs(dy)), 6)
    slope = np.tan(np.radians(rough.kind_parameter(kind)))
    rise = np.clip(s - LONG_PAD, 0.0, LONG_RAMP) * slope
    return rise - LONG_RAMP * slope if kind.startswith("long_up") else LONG_RAMP * slope - rise


def step_pads() -> list:
    x0 = PLATE_XY[0] - PLATE_HALF[0]
    return [("step_up", x0 - gap, STEP_Y + dy, 0.0) for gap in STEP_PAD_GAPS for dy in STEP_PAD_YS]


def _paste(z, x, y, patch):
    ix, iy = int(round((x + HALF_X) / CELL)), int(round((y + HALF_Y) / CELL))
    half = patch.shape[0] // 2
    z[iy - half:iy + half + 1, ix - half:ix + half + 1] = patch


def height_map():
    """(heights (NY, NX) float32 in m, rows along +y, world z; pads: list of (kind, x, y, z))."""
    rng = np.random.default_rng(rough.SEED)
    z = np.zeros((NY, NX))
    rim = int(round(RIM / CELL))
    z[:rim], z[-rim:], z[:, :rim], z[:, -rim:] = RIM_HEIGHT, RIM_HEIGHT, RIM_HEIGHT, RIM_HEIGHT
    pads = []
    half = rough.N_PATCH // 2
    for row, kinds in enumerate(rough.LAYOUT):
        for col, kind in enumerate(kinds):
            x, y = rough.patch_centres()[row, col]
            patch = rough.patch_levels(kind, rng) * rough.LEVEL
            _paste(z, x, y, patch)
            pads.append((kind, float(x), float(y), float(patch[half, half])))
    for kind, (x, y) in zip(LONG_KINDS, long_centres()):
        patch = long_patch(kind)
        _paste(z, x, y, patch)
        pads.append((kind, float(x), float(y), float(patch[N_LONG // 2, N_LONG // 2])))
    return z.astype(np.float32), pads + step_pads()


def write_binary(path: Path, z: np.ndarray) -> None:
    """MuJoCo's custom height-field file, heights shifted to start at 0 (the geom's z adds the
    lowest height back)."""
    with open(path, "wb") as f:
        np.array(z.shape, np.int32).tofile(f)
        (z - z.min()).astype(np.float32).tofile(f)


def scene_xml(z: np.ndarray, pads) -> str:
    table = "\n".join(f"    {kind:<16} x {x:6.1f}  y {y:6.1f}  pad z {h:+.4f}" for kind, x, y, h in pads)
    data = "  ".join(f"{x:g} {y:g} {h:.6f}" for _, x, y, h in pads)
    lo, hi = float(z.min()), float(z.max())
    px, py = PLATE_XY
    plate_geom = (f'\n    <geom name="step_plate" type="box" size="{PLATE_HALF[0]:g} {PLATE_HALF[1]:g} {PLATE_HALF[2]:g}" '
                  f'pos="{px:g} {py:g} {STEP_HEIGHT - PLATE_HALF[2]:g}"\n          material="grid" rgba="0.6 0.6 0.7 1"/>')
    pairs = "\n".join(
        f'    <pair name="{g}-step_plate" geom1="{g}" geom2="step_plate" condim="3" friction="1 1"/>'
        for g in ("wheel_fl", "wheel_fr", "wheel_rl", "wheel_rr", "FR_foot", "RR_foot", "RL_foot"))
    return f"""<!--
  Obstacle-course training scene (not an evaluation scenario), written by make_course.py:
  one {2 * HALF_X:g} m x {2 * HALF_Y:g} m height field ("floor", course.bin, {CELL:g} m cells): the rough
  scene's 15 patches at the centre, a row of four {LONG_PATCH:g} m long-ramp patches on the +y side
  (6 m ramps of 5 and 10 degrees, up out of pits and down off hills), and a level strip on
  the -y side with the box "step_plate" ({2 * PLATE_HALF[0]:g} m x {2 * PLATE_HALF[1]:g} m, top {100 * STEP_HEIGHT:g} cm up; the env
  sets each episode's height, EnvConfig.step_height_range), in an {MARGIN:g} m level margin
  with a {RIM_HEIGHT:.2f} m rim at the edge. The ground between patches is at z = 0.
  Pads (kind, x, y, z):
{table}
  spawn_pads: x y z of each pad (the env's reset picks one per episode,
  EnvConfig.spawn_pads). Same robot, board and options as scene_flat.xml.
-->
{rough.mujoco_xml("course", "course.bin", f"{HALF_X:g} {HALF_Y:g} {hi - lo:.6g} 0.1", f"{lo:.6g}", data,
                  len(pads), geoms=plate_geom, contact=pairs)}"""


if __name__ == "__main__":
    heights, pad_list = height_map()
    write_binary(HERE / "course.bin", heights)
    (HERE / "scene_course.xml").write_text(scene_xml(heights, pad_list))

"""Writes mjcf/uneven.png, the height map of scene_uneven.xml (deterministic: seed 0).

Smoothed uniform noise on a 201 x 601 grid (0.1 m cells: 20 m across y, 60 m along x from
x = -10 m to 50 m, so that an episode's ride at the fastest command stays on it), scaled to
the full 0..255 range (the hfield's size sets 0..3 cm); a disc of radius 1 m around the
start (the origin) is flat at the lowest level so both reset keyframes stand on level ground.
Run: python mjcf/make_uneven.py
"""

from pathlib import Path

import imageio.v3 as iio
import numpy as np

CELL = 0.1
X_RANGE = (-10.0, 50.0)     # m, the field's extent along the riding direction
Y_HALF = 10.0               # m
FLAT_RADIUS = 1.0
SMOOTH = 3                  # box-filter half width in cells


def height_map(seed: int = 0) -> np.ndarray:
    """(rows along y, columns along x) uint8 heights, 0 in the flat start disc."""
    nrow = round(2 * Y_HALF / CELL) + 1
    ncol = round((X_RANGE[1] - X_RANGE[0]) / CELL) + 1
    noise = np.random.default_rng(seed).uniform(size=(nrow + 2 * SMOOTH, ncol + 2 * SMOOTH))
    kernel = np.ones(2 * SMOOTH + 1) / (2 * SMOOTH + 1)
    rows = np.apply_along_axis(lambda r: np.convolve(r, kernel, "valid"), 1, noise)
    smooth = np.apply_along_axis(lambda c: np.convolve(c, kernel, "valid"), 0, rows)
    smooth = (smooth - smooth.min()) / (smooth.max() - smooth.min())
    x = X_RANGE[0] + CELL * np.arange(ncol)
    y = -Y_HALF + CELL * np.arange(nrow)
    r = np.hypot(*np.meshgrid(x, y))
    ramp = np.clip((r - FLAT_RADIUS) / 0.5, 0.0, 1.0)
    return np.round(255 * smooth * ramp).astype(np.uint8)


if __name__ == "__main__":
    iio.imwrite(Path(__file__).with_name("uneven.png"), height_map())

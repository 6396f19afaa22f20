"""Writes mjcf/uneven.png, the height map of scene_uneven.xml (deterministic: seed 0).

Smoothed uniform noise on a 201 x 201 grid (20 m x 20 m, 0.1 m cells), scaled to the full
0..255 range (the hfield's size sets 0..3 cm); a disc of radius 1 m around the start is
flat at the lowest level so both reset keyframes stand on level ground.
Run: python mjcf/make_uneven.py
"""

from pathlib import Path

import imageio.v3 as iio
import numpy as np

N = 201
CELL = 0.1
FLAT_RADIUS = 1.0
SMOOTH = 3  # box-filter half width in cells


def height_map(seed: int = 0) -> np.ndarray:
    """(N, N) uint8 heights, 0 in the flat start disc."""
    noise = np.random.default_rng(seed).uniform(size=(N + 2 * SMOOTH, N + 2 * SMOOTH))
    kernel = np.ones(2 * SMOOTH + 1) / (2 * SMOOTH + 1)
    rows = np.apply_along_axis(lambda r: np.convolve(r, kernel, "valid"), 1, noise)
    smooth = np.apply_along_axis(lambda c: np.convolve(c, kernel, "valid"), 0, rows)
    smooth = (smooth - smooth.min()) / (smooth.max() - smooth.min())
    axis = (np.arange(N) - N // 2) * CELL
    r = np.hypot(*np.meshgrid(axis, axis))
    ramp = np.clip((r - FLAT_RADIUS) / 0.5, 0.0, 1.0)
    return np.round(255 * smooth * ramp).astype(np.uint8)


if __name__ == "__main__":
    iio.imwrite(Path(__file__).with_name("uneven.png"), height_map())

"""The test scenes (mjcf/scene_{slope,step,uneven}.xml) hold their obstacle under the whole
ride of an evaluation episode, so that a fast policy meets the terrain, not the scene's edge.

C MuJoCo ray casts straight down along the path and beside it, out to the distance an
episode covers at the fastest training command (``cmd_vx_range``, ``episode_length_s``) plus
a margin; the uneven field's ground lookup (``HeightField``) agrees with the ray casts, and
its PNG is ``mjcf/make_uneven.py``'s output.
"""

import imageio.v3 as iio
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from dhal_jax.envs.config import EnvConfig
from dhal_jax.envs.sim import scene_path
from dhal_jax.envs.terrain import HeightField
from dhal_jax.resources import mjcf_path
from terrain_helpers import generator

_CFG = EnvConfig()
RIDE = max(abs(v) for v in _CFG.cmd_vx_range) * _CFG.episode_length_s + 5.0    # m
XS = np.arange(1.5, RIDE, 0.5)
YS = (-3.0, 0.0, 3.0)           # the path and 3 m to either side of it
PLATEAU_TOP = 1.0419            # scene_slope.xml: the ramp's top, 6 m at 10 degrees from x = 1 m
STEP_TOP = 0.015


def ground(model, data, x, y):
    """(z, geom name) of the first world geom straight below (x, y), or (None, None)."""
    gid = np.array([-1], np.int32)
    dist = mujoco.mj_ray(model, data, np.array([x, y, 3.0]), np.array([0.0, 0.0, -1.0]), None, 1, -1, gid)
    if gid[0] < 0 or model.geom_bodyid[gid[0]] != 0:
        return None, None
    return 3.0 - dist, model.geom(gid[0]).name


def profile(scene):
    model = mujoco.MjModel.from_xml_path(str(scene_path(scene)))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return model, {(x, y): ground(model, data, x, y) for x in XS for y in YS}


def test_a_whole_ride_is_long():
    assert RIDE >= 35.0         # 1.6 m/s for 20 s


def test_the_step_is_the_only_one_along_the_ride():
    _, hits = profile("step")
    assert all(name == "step" and z == pytest.approx(STEP_TOP, abs=1e-4) for z, name in hits.values())


def test_the_slope_climbs_to_a_plateau_that_lasts_the_ride():
    _, hits = profile("slope")
    for (x, _), (z, name) in hits.items():
        assert name in ("ramp", "plateau"), (x, name)
        if x >= 7.5:
            assert name == "plateau" and z == pytest.approx(PLATEAU_TOP, abs=1e-3)
        else:
            assert z == pytest.approx(np.tan(np.radians(10.0)) * (x - 1.0), abs=0.02)


def test_the_uneven_ground_lasts_the_ride_and_its_lookup_agrees():
    model, hits = profile("uneven")
    field = HeightField.of_floor(model)
    points = np.array(list(hits), np.float32)
    z = np.array([h[0] if h[0] is not None else np.nan for h in hits.values()])
    assert {h[1] for h in hits.values()} == {"floor"}
    assert np.all((z >= 0.0) & (z <= 0.03 + 1e-6)) and z.max() - z.min() > 0.01      # bumps all the way
    np.testing.assert_allclose(np.asarray(field.height(jnp.asarray(points))), z, atol=2e-3)
    assert float(field.height(jnp.zeros((2,), jnp.float32))) == pytest.approx(0.0, abs=1e-6)   # level start


def test_the_uneven_png_is_the_generators_output():
    np.testing.assert_array_equal(iio.imread(mjcf_path("uneven.png")), generator("make_uneven").height_map())

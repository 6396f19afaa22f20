"""The obstacle-course training scene (mjcf/make_course.py, mjcf/scene_course.xml).

Its core is the rough scene's patches at their heights; its long ramps have the test slope's
angle and length; its box step stands where its pads face it, at the height each env's model
gives it (``EnvConfig.step_height_range``), in C MuJoCo and in MJX; the shipped files are the
generator's output; MJX resets on its pads stand on the terrain for a few steps. (The pad
keyframes and the ground lookup of both pad scenes: tests/test_terrain.py.)
"""

import dataclasses
import re

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from dhal_jax.config import build_config
from dhal_jax.envs import robot
from dhal_jax.envs.config import EnvConfig
from dhal_jax.envs.mjx_quiet import mjx
from dhal_jax.envs.randomization import nominal_dr, sample_dr
from dhal_jax.envs.sim import SceneIndex, load_scene, scene_path
from dhal_jax.envs.skateboard import SkateboardEnv, keyframe_data
from dhal_jax.envs.terrain import HeightField, spawn_pads, step_plate
from dhal_jax.resources import mjcf_path
from terrain_helpers import generator, hold_reset_pose
from dhal_jax.sim2sim import apply_dr

mc = generator("make_course")
mr = mc.rough


@pytest.fixture(scope="module")
def model():
    return mujoco.MjModel.from_xml_path(str(scene_path("course")))


@pytest.fixture(scope="module")
def field(model):
    return HeightField.of_floor(model)


def around(field, x, y, half, half_y=None):
    """Heights [y, x] of the samples within ``half`` cells of x, y (``half_y`` across y)."""
    ix, iy = np.round((np.array([x, y]) - field.origin) / field.cell).astype(int)
    hy = half if half_y is None else half_y
    return np.asarray(field.z)[iy - hy:iy + hy + 1, ix - half:ix + half + 1]


def test_files_are_the_generators_deterministic_output(model):
    z, pads = mc.height_map()
    assert np.array_equal(z, mc.height_map()[0])
    raw = mjcf_path("course.bin").read_bytes()
    assert np.array_equal(np.frombuffer(raw[:8], np.int32), z.shape)
    np.testing.assert_array_equal(np.frombuffer(raw[8:], np.float32).reshape(z.shape), z - z.min())
    assert scene_path("course").read_text() == mc.scene_xml(z, pads)
    np.testing.assert_allclose(spawn_pads(model), [p[1:] for p in pads], atol=1e-4)
    np.testing.assert_allclose(np.asarray(HeightField.of_floor(model).z), z, atol=1e-5)


def test_the_core_is_the_rough_scene(field):
    rough = HeightField.of_floor(mujoco.MjModel.from_xml_path(str(scene_path("rough"))))
    half = [int(round(h / mc.CELL)) for h in mc.CORE_HALF]
    np.testing.assert_allclose(around(field, 0.0, 0.0, *half), around(rough, 0.0, 0.0, *half), atol=1e-5)


def test_long_ramps_have_the_test_slopes_angle_and_length(field):
    """6 m of ramp at 10 degrees (the slope scene's ramp) and at 5; a level pad at the centre."""
    slope = float(re.search(r'name="ramp".*?euler="0 (-?[\d.]+) 0"', scene_path("slope").read_text()).group(1))
    length = 2 * float(re.search(r'name="ramp" type="box" size="([\d.]+)', scene_path("slope").read_text()).group(1))
    assert mc.LONG_RAMP == pytest.approx(length) and max(map(mr.kind_parameter, mc.LONG_KINDS)) == pytest.approx(
        np.degrees(abs(slope)), abs=1e-3)
    half = mc.N_LONG // 2
    for kind, (x, y) in zip(mc.LONG_KINDS, mc.long_centres()):
        z = around(field, x, y, half)
        profile = z[half, half:]                               # centre to the +x edge, 0.1 m apart
        angle, sign = mr.kind_parameter(kind), (1 if kind.startswith("long_up") else -1)
        assert np.ptp(z[half - 10:half + 11, half - 10:half + 11]) < 1e-6, kind          # the level pad
        rise = sign * (profile[70] - profile[10]) / 6.0
        assert np.degrees(np.arctan(rise)) == pytest.approx(angle, abs=0.05), kind
        assert profile[0] == pytest.approx(-sign * 6.0 * np.tan(np.radians(angle)), abs=1e-5)
        assert np.abs(z[0]).max() < 1e-6 and np.abs(profile[70:]).max() < 1e-6, kind   # patch edge at 0


def test_step_pads_face_the_plate_on_level_ground(model, field):
    plate, half = step_plate(model)
    px, py, pz = model.geom_pos[plate]
    sx, sy, _ = model.geom_size[plate]
    assert pz + half == pytest.approx(mc.STEP_HEIGHT) and half == mc.PLATE_HALF[2]
    assert np.abs(around(field, px, py, int(round((sx + 3) / mc.CELL)), int(round((sy + 1) / mc.CELL)))).max() < 1e-6
    steps = [p for p in mc.height_map()[1] if p[0] == "step_up"]
    gaps = sorted({round(px - sx - x, 6) for _, x, _, _ in steps})
    assert gaps == list(mc.STEP_PAD_GAPS) and all(abs(y - py) < sy - 1.0 for _, _, y, _ in steps)
    assert all(z == 0.0 for *_, z in steps)


def test_the_plate_is_a_vertical_step_for_the_wheels(model):
    """C MuJoCo: the glide keyframe rolled at the plate's edge at 1.5 m/s stops short of it
    when the plate stands 10 cm, and climbs it at the nominal 1.5 cm."""
    plate, half = step_plate(model)
    edge = model.geom_pos[plate, 0] - model.geom_size[plate, 0]
    pad = np.array([edge - 1.0, model.geom_pos[plate, 1], 0.0])
    deck = model.body("deck").id

    def ride(height):
        m = mujoco.MjModel.from_xml_path(str(scene_path("course")))
        m.geom_pos[plate, 2] = height - half
        d = keyframe_data(m, "glide", pad)
        for j in np.flatnonzero(m.jnt_type == mujoco.mjtJoint.mjJNT_FREE):
            d.qvel[m.jnt_dofadr[j]] = 1.5
        for _ in range(400):                                   # 2 s
            d.ctrl[:] = robot.GLIDE_POSE
            mujoco.mj_step(m, d)
        return d.xpos[deck]

    assert ride(0.10)[0] < edge                               # a wall
    climbed = ride(mc.STEP_HEIGHT)
    assert climbed[0] > edge + 0.6 and climbed[2] > 0.015      # the whole board is up


def test_each_env_draws_its_step_height():
    cfg = EnvConfig(scene="course")
    keys = jax.random.split(jax.random.PRNGKey(0), 64)
    heights = np.asarray(jax.vmap(lambda k: sample_dr(k, cfg).step_height)(keys))
    lo, hi = cfg.step_height_range
    assert lo <= heights.min() and heights.max() <= hi and np.ptp(heights) > 0.5 * (hi - lo)
    assert float(nominal_dr(cfg).step_height) == pytest.approx(0.015)
    off = dataclasses.replace(cfg, randomize_step_height=False)
    assert float(sample_dr(keys[0], off).step_height) == pytest.approx(0.015)
    # the plate's draw has its own key: the other parameters are those of a scene without it
    flat = sample_dr(keys[0], EnvConfig())
    same = sample_dr(keys[0], cfg)
    assert all(np.array_equal(getattr(flat, f), getattr(same, f)) for f in ("friction", "rolling_force", "kp_scale"))


@pytest.fixture(scope="module")
def course_env():
    return SkateboardEnv(EnvConfig(scene="course", obs_noise=False))


def test_the_env_model_raises_the_plate_and_mjx_collides_with_it(course_env):
    env = course_env
    plate, half = env.plate
    assert SkateboardEnv(EnvConfig(scene="rough")).plate is None
    dr = nominal_dr(env.config)
    assert float(env.env_model(dr.replace(step_height=jnp.float32(0.012))).geom_pos[plate, 2]) == pytest.approx(
        0.012 - half)
    on_plate = np.array([*env.mj_model.geom_pos[plate, :2], 0.0])
    d = mjx.put_data(env.mj_model, keyframe_data(env.mj_model, "glide", on_plate))
    contacts = jax.jit(lambda h: mjx.forward(env.env_model(dr.replace(step_height=h)), d)._impl.contact)
    low, high = contacts(jnp.float32(0.0)), contacts(jnp.float32(0.015))
    wheels = {env.mj_model.geom(w).id for w in robot.WHEEL_GEOMS}
    on = np.array([plate in g and bool(wheels & set(g)) for g in np.asarray(low.geom).tolist()])
    assert on.sum() >= 4
    # the keyframe stands on z = 0: a 1.5 cm plate under it presses 1.5 cm into the wheels
    assert np.min(np.asarray(high.dist)[on]) == pytest.approx(np.min(np.asarray(low.dist)[on]) - 0.015, abs=2e-3)


def test_resets_on_long_ramp_and_step_pads_stand_on_the_terrain(course_env):
    env = course_env
    keys = jax.random.split(jax.random.PRNGKey(0), 48)
    states = jax.jit(jax.vmap(env.reset))(keys)
    xy = np.asarray(states.info["sim"].base_pos)[:, None, :2]
    pads = np.argmin(np.linalg.norm(xy - env.pads[None, :, :2], axis=-1), axis=1)
    kinds = [p[0] for p in mc.height_map()[1]]
    wanted = [i for i, p in enumerate(pads) if kinds[p].startswith(("long", "step_up"))]
    assert {kinds[pads[i]] for i in wanted} >= {"step_up"} and any(kinds[pads[i]].startswith("long") for i in wanted)
    pick = np.array(wanted[:4])
    height, _ = hold_reset_pose(env, jax.tree.map(lambda x: x[pick], states))
    assert np.all((0.18 < height) & (height < 0.3)), height


def test_recipe_course_is_recipe_rough_on_the_course():
    rough, course = build_config("recipe_rough"), build_config("recipe_course")
    assert course.env == dataclasses.replace(rough.env, scene="course", foot_ground_timeconst=0.01, max_contacts=20)
    assert dataclasses.replace(course, preset="recipe_rough", env=rough.env) == rough
    lean = load_scene(course.env)
    names = [lean.pair(i).name for i in range(lean.npair)]
    assert "trunk-floor" not in names and sum(n.endswith("-step_plate") for n in names) == 7
    assert mjx.make_data(lean)._impl.contact.dist.shape[0] == 20


def test_sim2sim_raises_the_plate_as_the_env_does():
    cfg = EnvConfig(scene="course")
    base, model = load_scene(cfg), load_scene(cfg)
    plate, half = step_plate(model)
    apply_dr(model, base, SceneIndex.build(model), nominal_dr(cfg).replace(step_height=jnp.float32(0.018)))
    assert model.geom_pos[plate, 2] + half == pytest.approx(0.018)

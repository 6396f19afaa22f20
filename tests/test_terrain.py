"""The rough training scene (mjcf/make_rough.py, mjcf/scene_rough.xml) and resets on its pads.

The height map holds every patch kind at its intended heights, comparable to the test
scenes' slope and step; the shipped PNG and scene are the generator's output; the ground
lookup agrees with MuJoCo's ray casts; every pad holds both keyframes (C MuJoCo). In MJX,
resets on the rough scene start on several pads (the same key, the same pads) standing on
the terrain, a few steps keep every wheel on the ground, and on the flat scene the reset is
the padless one bit for bit. One jitted ``vmap(step)`` over 4 envs (the compile dominates).
"""

import copy
import re

import imageio.v3 as iio
import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from dhal_jax import eval as ev
from dhal_jax.envs import robot, skateboard
from dhal_jax.envs.config import SCENES, EnvConfig
from dhal_jax.envs.observations import CRITIC_SLICES
from dhal_jax.envs.sim import scene_path
from dhal_jax.envs.skateboard import RESET_KEYS, SkateboardEnv, keyframe_data
from dhal_jax.envs.terrain import HeightField, spawn_pads, step_plate
from dhal_jax.resources import mjcf_path
from terrain_helpers import generator, hold_reset_pose

N_RESET = 16


mr = generator("make_rough")


def load(scene):
    return mujoco.MjModel.from_xml_path(str(scene_path(scene)))


@pytest.fixture(scope="module")
def model():
    return load("rough")


@pytest.fixture(scope="module")
def field(model):
    return HeightField.of_floor(model)


def patches(field):
    """(kind, z (N_PATCH, N_PATCH) [y, x] around the centre, s, r) of every patch."""
    z = np.asarray(field.z)
    half = mr.N_PATCH // 2
    local = (np.arange(mr.N_PATCH) - half) * mr.CELL
    dx, dy = np.meshgrid(local, local)
    s, r = np.round(np.maximum(np.abs(dx), np.abs(dy)), 6), np.hypot(dx, dy)
    for row, kinds in enumerate(mr.LAYOUT):
        for col, kind in enumerate(kinds):
            ix, iy = np.round((mr.patch_centres()[row, col] - field.origin) / field.cell).astype(int)
            yield kind, z[iy - half:iy + half + 1, ix - half:ix + half + 1], s, r


def test_slope_and_step_scenes_set_the_comparison():
    """The test scenes' incline (10 degrees) and step (1.5 cm) that the rough patches bracket."""
    slope = float(re.search(r'name="ramp".*?euler="0 (-?[\d.]+) 0"', scene_path("slope").read_text()).group(1))
    step = 2 * float(re.search(r'name="step".*?size="[\d.]+ [\d.]+ ([\d.]+)"', scene_path("step").read_text()).group(1))
    assert np.degrees(abs(slope)) == pytest.approx(10.0, abs=1e-3) and step == pytest.approx(0.015)
    angles = [mr.kind_parameter(k) for k in mr.KINDS if k.startswith("ramp")]
    steps = [mr.kind_parameter(k) for k in mr.KINDS if k.startswith("step")]
    assert max(angles) == pytest.approx(np.degrees(abs(slope)), abs=1e-3) and min(angles) >= 5.0
    assert all(step / 2 <= h <= 1.5 * step for h in steps)


def test_every_patch_kind_is_laid_out_at_its_heights(field):
    level = mr.LEVEL
    seen = set()
    for kind, z, s, r in patches(field):
        seen.add(kind)
        size, centre = mr.kind_parameter(kind), z[mr.N_PATCH // 2, mr.N_PATCH // 2]
        profile = z[mr.N_PATCH // 2, mr.N_PATCH // 2:]        # centre to the +x edge, 0.1 m apart
        assert np.ptp(z[r <= 1.0 + 1e-6]) < 1e-6, f"{kind}: the start pad is not level"
        assert np.abs(z[s >= 4.0 - 1e-6]).max() < 1e-6, f"{kind}: the patch edge is not at z = 0"
        if kind == "flat":
            assert np.abs(z).max() < 1e-6
        elif kind.startswith("bumps"):
            assert abs(centre) < 1e-6 and z.min() > -1e-6
            assert z.max() == pytest.approx(size, abs=1e-5), kind
            assert np.mean(z[(r > 1.5) & (s < 3.5)] > size / 4) > 0.3, f"{kind}: too few bumps"
        elif kind.startswith("ramp"):
            sign = 1 if kind.startswith("ramp_up") else -1          # up: a pit, down: a hill
            depth = mr.RAMP_LENGTH * np.tan(np.radians(size))
            assert centre == pytest.approx(-sign * depth, abs=level / 2), kind
            rise = sign * (profile[28] - profile[10]) / 1.8
            assert np.degrees(np.arctan(rise)) == pytest.approx(size, abs=0.1), kind
            assert np.abs(profile[28:]).max() < 1e-6
        else:
            sign = 1 if kind.startswith("step_up") else -1
            assert abs(centre) < 1e-6
            jumps = np.flatnonzero(np.abs(np.diff(profile)) > 1e-6)
            assert list(jumps) == [11, 27], f"{kind}: steps at {jumps}"
            assert profile[12:28] == pytest.approx(sign * size, abs=1e-6), kind
    assert seen == set(mr.KINDS)


def test_no_step_or_ramp_is_higher_than_intended(field):
    """Between neighbouring samples inside the rim, no rise beyond the 2 cm step or the 10
    degree ramp's (plus a level); no ground beyond the 10 degree pit's and hill's heights."""
    rim = int(round(mr.RIM / mr.CELL))
    z = np.asarray(field.z)[rim + 1:-rim - 1, rim + 1:-rim - 1]
    most = max(0.02, mr.CELL * np.tan(np.radians(10.0))) + mr.LEVEL
    assert max(np.abs(np.diff(z, axis=0)).max(), np.abs(np.diff(z, axis=1)).max()) <= most
    depth = mr.RAMP_LENGTH * np.tan(np.radians(10.0)) + mr.LEVEL / 2
    assert -depth <= z.min() and z.max() <= depth
    assert np.asarray(field.z)[0].min() == pytest.approx(0.32)       # the rim


def test_files_are_the_generators_deterministic_output(model):
    levels, pads = mr.height_map()
    again, _ = mr.height_map()
    assert np.array_equal(levels, again)
    assert not np.array_equal(levels, mr.height_map(seed=0)[0])     # the seed makes the bumps
    assert mr.SEED != 0                                              # make_uneven.py's test terrain
    assert np.array_equal(iio.imread(mjcf_path("rough.png")), np.flipud(levels))
    assert scene_path("rough").read_text() == mr.scene_xml(pads)
    np.testing.assert_allclose(spawn_pads(model), [p[1:] for p in pads], atol=1e-6)


@pytest.fixture(scope="module", params=["rough", "course"])
def pad_scene(request):
    """(model, its floor) of each scene with start pads."""
    m = load(request.param)
    return m, HeightField.of_floor(m)


def test_ground_lookup_matches_mujoco(pad_scene):
    model, field = copy.copy(pad_scene[0]), pad_scene[1]
    plate = step_plate(model)
    if plate is not None:                # the lookup is the height field's: the course's box aside
        model.geom_pos[plate[0], 2] = -1.0
    d = mujoco.MjData(model)
    d.qpos[2] = 50.0                     # the robot out of the rays' way
    mujoco.mj_forward(model, d)
    rng = np.random.default_rng(0)
    nrow, ncol = field.z.shape
    cells = rng.integers(3, [ncol - 3, nrow - 3], size=(40, 2)) * field.cell + field.origin
    off_grid = np.concatenate([rng.uniform([-20, -12], [20, 12], size=(40, 2)),     # the patches
                               rng.uniform([-27, 12], [27, 19], size=(20, 2))])     # course: long ramps
    geom = np.zeros(1, np.int32)
    for points, tol in ((cells, 1e-5), (off_grid, 3e-3)):    # off the samples: bilinear vs triangles
        for xy, h in zip(points, np.asarray(field.height(jnp.asarray(points, jnp.float32)))):
            dist = mujoco.mj_ray(model, d, np.array([*xy, 2.0]), np.array([0, 0, -1.0]), None, 1, -1, geom)
            assert model.geom(geom[0]).name == "floor"
            assert h == pytest.approx(2.0 - dist, abs=tol), xy
    pads = spawn_pads(model)       # float32 heights of a 2 m tall field (course) are good to ~2e-6 m
    np.testing.assert_allclose(field.height(jnp.asarray(pads[:, :2])), pads[:, 2], atol=1e-5)


def test_every_pad_holds_both_keyframes(pad_scene):
    """C MuJoCo: on every pad each keyframe starts as on the flat floor (shifted by the pad)
    and, its pose held for 0.5 s, keeps all four wheels on the ground."""
    model, field = pad_scene
    flat = load("flat")
    wheels = {model.geom(w).id for w in robot.WHEEL_GEOMS}
    floor, trunk = model.geom("floor").id, model.body("trunk").id
    for name in RESET_KEYS:
        ref = keyframe_data(flat, name)
        for pad in spawn_pads(model):
            d = keyframe_data(model, name, pad)
            np.testing.assert_allclose(d.xpos[trunk], ref.xpos[trunk] + pad, atol=1e-6)
            ground = [c for c in d.contact[:d.ncon] if floor in (c.geom1, c.geom2)]
            assert min(c.dist for c in ground) > -2e-3, (name, pad)       # no initial penetration
            for _ in range(100):
                mujoco.mj_step(model, d)
            touching = {c.geom1 if c.geom2 == floor else c.geom2 for c in d.contact[:d.ncon]
                        if floor in (c.geom1, c.geom2)}
            assert wheels <= touching, (name, pad)
            height = d.xpos[trunk, 2] - float(field.height(jnp.asarray(d.xpos[trunk, :2], jnp.float32)))
            assert 0.2 < height < 0.3, (name, pad, height)


def test_only_the_training_scenes_have_pads_and_eval_scenarios_keep_their_scenes():
    assert [s for s in SCENES if spawn_pads(load(s)) is not None] == ["rough", "course"]
    assert [s for s in SCENES if HeightField.of_floor(load(s)) is not None] == ["uneven", "rough", "course"]
    base = EnvConfig(scene="rough")
    for scenario in ev.SCENARIOS:
        cfg = ev.scenario_config(base, scenario)
        assert cfg.scene == (scenario if scenario in ("slope", "step", "uneven") else "flat")
    assert ev.scenario_config(base, "slope").spawn_pads      # on, but no pads there: the origin


# --- MJX ---
@pytest.fixture(scope="module")
def env():
    return SkateboardEnv(EnvConfig(scene="rough", obs_noise=False))


@pytest.fixture(scope="module")
def reset_fn(env):
    return jax.jit(jax.vmap(env.reset))


@pytest.fixture(scope="module")
def resets(reset_fn):
    return reset_fn(jax.random.split(jax.random.PRNGKey(0), N_RESET))


def pad_of(env, states):
    """Index of the pad under each env's trunk."""
    xy = np.asarray(states.info["sim"].base_pos)[:, None, :2]
    return np.argmin(np.linalg.norm(xy - env.pads[None, :, :2], axis=-1), axis=1)


def test_resets_start_on_several_pads(env, resets):
    pads = pad_of(env, resets)
    assert len(set(pads)) >= 6 and np.abs(env.pads[pads, 2]).max() > 0.1
    flat = load("flat")
    ref = {k: keyframe_data(flat, k) for k in RESET_KEYS}
    sim = resets.info["sim"]
    glide = np.asarray(resets.info["contacts"].on_board[:, robot.LEGS.index("FR")]) > 0.5
    for i, pad in enumerate(pads):
        key = ref["glide" if glide[i] else "push"]
        start = key.xpos[flat.body("trunk").id] + env.pads[pad]
        np.testing.assert_allclose(np.asarray(sim.base_pos[i]), start, atol=1e-5)
        # terrain-relative critic: the feet heights are the flat keyframe's
        feet_z = key.geom_xpos[[flat.geom(g).id for g in robot.FOOT_GEOMS], 2]
        critic = np.asarray(resets.obs["critic"][i])
        np.testing.assert_allclose(critic[CRITIC_SLICES["feet_height"]], 5 * feet_z, atol=1e-4)
    np.testing.assert_allclose(np.asarray(jax.vmap(env.ground_height)(sim)),
                               np.repeat(env.pads[pads, 2:], 4, axis=1), atol=1e-6)


def test_the_same_key_gives_the_same_pads(env, reset_fn, resets):
    keys = jax.random.split(jax.random.PRNGKey(0), N_RESET)
    again = reset_fn(keys)
    assert np.array_equal(np.asarray(again.info["sim"].base_pos), np.asarray(resets.info["sim"].base_pos))
    other = reset_fn(jax.random.split(jax.random.PRNGKey(1), N_RESET))
    assert not np.array_equal(pad_of(env, other), pad_of(env, resets))


def test_a_few_steps_stand_on_the_terrain(env, resets):
    pads = pad_of(env, resets)
    order = np.argsort(-np.abs(env.pads[pads, 2]), kind="stable")     # pit and hill pads first
    first = {}
    for i in order:
        first.setdefault(pads[i], i)
    pick = np.array(list(first.values())[:4])
    state = jax.tree.map(lambda x: x[pick], resets)
    height, state = hold_reset_pose(env, state)
    base = np.asarray(state.info["sim"].base_pos)
    assert np.all((0.18 < height) & (height < 0.3)), height
    np.testing.assert_allclose(base[:, :2], env.pads[pads[pick], :2], atol=0.05)


def test_flat_reset_is_the_padless_reset(monkeypatch):
    """Flat: no pads, no height field, ground 0; a single pad at (0, 0, 0) would give the
    same reset bit for bit (the spawn offset is exactly zero)."""
    keys = jax.random.split(jax.random.PRNGKey(3), 8)
    flat = SkateboardEnv(EnvConfig(obs_noise=False))
    assert flat.pads is None and flat.terrain is None
    assert SkateboardEnv(EnvConfig(scene="rough", spawn_pads=False)).pads is None
    monkeypatch.setattr(skateboard, "spawn_pads", lambda model: np.zeros((1, 3), np.float32))
    padded = SkateboardEnv(EnvConfig(obs_noise=False))
    assert padded.pads.shape == (1, 3)
    a, b = jax.jit(jax.vmap(flat.reset))(keys), jax.jit(jax.vmap(padded.reset))(keys)
    assert flat.ground_height(a.info["sim"]) == 0.0
    assert jax.tree.structure(a) == jax.tree.structure(b)
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
        assert np.array_equal(np.asarray(x), np.asarray(y))

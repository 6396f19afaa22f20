"""The scene preview: transforms composed to the world, the log read at a time, the PNG, bad input."""

import json
import os
import struct
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import mujoco
import numpy as np
import pytest
from matplotlib.image import imread

from dhal_jax.config_utils import ConfigError
from dhal_jax.io import scene_preview as sp
from dhal_jax.io.foxglove_scene import scene_groups
from dhal_jax.io.mcap_log import FOXGLOVE_LAYOUT, write_rollout_mcap
from rollout_fakes import flat_model, synthetic_rollout

ROOT = Path(__file__).resolve().parent.parent
DT = 0.02


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    model = flat_model()
    steps = synthetic_rollout(length=12, seed=2, dt=DT, model=model)
    return model, steps, write_rollout_mcap(tmp_path_factory.mktemp("scene") / "rollout.mcap", steps, model)


def _pose(xyz, quat_xyzw=(0.0, 0.0, 0.0, 1.0)):
    position = SimpleNamespace(**dict(zip("xyz", xyz)))
    return position, SimpleNamespace(**dict(zip("xyzw", quat_xyzw)))


def test_transforms_compose_parent_first():
    """A child translated in a rotated, translated parent: world <- parent <- child, not the reverse."""
    half = np.sqrt(0.5)
    transforms = {"base": ("world", sp.matrix(*_pose((1, 0, 0), (0, 0, half, half)))),   # 90 deg about z
                  "arm": ("base", sp.matrix(*_pose((1, 0, 0), (half, 0, 0, half)))),    # 90 deg about x
                  "tip": ("arm", sp.matrix(*_pose((0, 1, 0))))}
    world = sp.world_transforms(transforms)
    np.testing.assert_allclose(world["arm"][:3, 3], [1, 1, 0], atol=1e-12)      # base's x is world y
    np.testing.assert_allclose(world["tip"][:3, 3], [1, 1, 1], atol=1e-12)      # arm's y is base's z
    np.testing.assert_allclose(world["tip"][:3, :3] @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    for broken in ({"a": ("b", np.eye(4)), "b": ("a", np.eye(4))}, {"a": ("nowhere", np.eye(4))}):
        with pytest.raises(ConfigError, match="does not reach 'world'"):
            sp.world_transforms(broken)


def test_terrain_faces_are_clipped_to_the_square():
    big = np.array([[-25.0, -25, 0], [25, -25, 0], [25, 25, 0], [-25, 25, 0]])
    cut = sp.clip_square(big, np.array([2.0, -1]), np.array([4.0, 1]))
    assert cut[:, 0].min() == 2 and cut[:, 0].max() == 4 and cut[:, 1].min() == -1 and cut[:, 1].max() == 1
    assert sp.clip_square(big + [60, 0, 0], np.array([0.0, 0]), np.array([1.0, 1])) is None


def test_the_scene_at_a_time_is_the_latest_step_at_or_before_it(log):
    model, steps, path = log
    data = mujoco.MjData(model)
    for t in (0, 7):
        scene = sp.read_scene(path, (t + 0.5) * DT)
        assert set(scene.entities) == {"/scene/terrain", "/scene/bodies"}     # collision hidden
        frames = sp.world_transforms(scene.transforms)
        data.qpos[:] = steps["qpos"][t]
        mujoco.mj_kinematics(model, data)
        for body in (1, model.nbody - 1):
            name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, body)
            np.testing.assert_allclose(frames[name][:3, 3], data.xpos[body], atol=1e-6)
        deck = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "deck")
        faces, colours = sp.entity_faces(scene.entities["/scene/bodies"]["deck"], frames["deck"])
        np.testing.assert_allclose(np.concatenate(faces).mean(0), data.geom_xpos[deck], atol=1e-6)
        np.testing.assert_allclose(colours[0][:3], model.geom_rgba[deck][:3], rtol=1e-6)
    assert len(sp.read_scene(path).entities["/scene/bodies"]) == len(scene_groups(model)["bodies"])


def test_the_panel_is_the_shipped_layouts():
    assert sp.PANEL == json.loads(FOXGLOVE_LAYOUT.read_text())["configById"]["3D!scene"]


def test_preview_writes_a_png_of_the_requested_size(log, tmp_path, capsys):
    _, _, path = log
    assert sp.main([str(path), "--time", "0.1", "--out", str(tmp_path / "a" / "scene.png")]) == 0
    png = (tmp_path / "a" / "scene.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and struct.unpack(">II", png[16:24]) == (1000, 700)
    image = imread(tmp_path / "a" / "scene.png")
    yellow = (image[..., 0] > 0.5) & (image[..., 1] > 0.5) & (image[..., 2] < 0.3)     # the wheels
    assert yellow.sum() > 50
    assert capsys.readouterr().out.strip() == str(tmp_path / "a" / "scene.png")
    assert sp.main([str(path), "--elev", "60", "--azim", "30"]) == 0
    assert path.with_name("scene.png").is_file()


@pytest.mark.parametrize("case", ["missing", "not_mcap", "late", "early", "bad_flag", "unwritable"])
def test_bad_input_is_one_line_and_status_2(log, tmp_path, capsys, case):
    _, _, path = log
    (tmp_path / "notes.txt").write_text("not a log\n")
    argv = {"missing": [str(tmp_path / "none.mcap")],
            "not_mcap": [str(tmp_path / "notes.txt")],
            "late": [str(path), "--time", "99"],
            "early": [str(path), "--time", "-0.5"],
            "bad_flag": [str(path), "--time", "soon"],
            "unwritable": [str(path), "--out", str(tmp_path / "notes.txt" / "scene.png")]}[case]
    assert sp.main(argv + (["--out", str(tmp_path / "x.png")] if case != "unwritable" else [])) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1, err
    assert not (tmp_path / "x.png").exists()


def test_the_module_runs_as_a_command(tmp_path):
    (tmp_path / "notes.txt").write_text("not a log\n")
    proc = subprocess.run([sys.executable, "-m", "dhal_jax.io.scene_preview", str(tmp_path / "notes.txt")],
                          capture_output=True, text=True, cwd=ROOT, timeout=120,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert proc.returncode == 2 and proc.stderr.startswith("error: ") and proc.stderr.count("\n") == 1
    assert "Traceback" not in proc.stderr

"""MCAP rollout logs (foxglove-sdk): channels, schemas, the 3D scene, decoded values, layout."""

import json
import re

import mujoco
import numpy as np
import pytest
from mcap.decoder import DecoderFactory as McapDecoderFactory
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from dhal_jax.envs import robot
from dhal_jax.resources import mjcf_path
from dhal_jax.io import foxglove_scene as scene
from dhal_jax.io.mcap_log import (FOXGLOVE_LAYOUT, JSON_CHANNELS, MODE_BODY, TYPED_CHANNELS, json_schema,
                                  write_rollout_mcap)
from dhal_jax.io.record import DYNAMICS_NAMES
from dhal_jax.io.style import mode_color
from rollout_fakes import flat_model, synthetic_rollout

STATIC = set(scene.STATIC_TOPICS)
SCENE_TOPICS = ("/scene/terrain", "/scene/bodies", "/scene/collision")
SCHEMAS = {"/tf": "foxglove.FrameTransforms", "/joint_states": "foxglove.JointStates",
           **{t: "foxglove.SceneUpdate" for t in SCENE_TOPICS}}


class JsonDecoderFactory(McapDecoderFactory):
    def decoder_for(self, message_encoding, schema):
        return json.loads if message_encoding == "json" else None


def read_log(path):
    """``(summary, [(topic, log_time, decoded message)])``: protobuf messages decoded by
    ``mcap-protobuf-support``, JSON ones by ``json.loads``."""
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory(), JsonDecoderFactory()])
        return reader.get_summary(), [(ch.topic, msg.log_time, decoded) for _, ch, msg, decoded
                                      in reader.iter_decoded_messages(log_time_order=True)]


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    model = flat_model()
    steps = synthetic_rollout(length=25, num_modes=3, seed=1, model=model)
    path = write_rollout_mcap(tmp_path_factory.mktemp("mcap") / "rollout.mcap", steps, model)
    summary, messages = read_log(path)
    return model, steps, summary, messages


def _on(messages, topic):
    return [m for m in messages if m[0] == topic]


def test_channels_and_schemas(log):
    _, _, summary, _ = log
    topics = {ch.topic: ch for ch in summary.channels.values()}
    assert set(topics) == set(TYPED_CHANNELS) | set(JSON_CHANNELS)
    for topic, ch in topics.items():
        schema = summary.schemas[ch.schema_id]
        if topic in SCHEMAS:
            assert schema.name == SCHEMAS[topic]
            assert schema.encoding == ch.message_encoding == "protobuf"
        else:
            assert ch.message_encoding == "json" and schema.encoding == "jsonschema"
            parsed = json.loads(schema.data)
            assert schema.name == parsed["title"] == JSON_CHANNELS[topic][0]
            assert parsed["type"] == "object" and parsed["required"]


def test_message_counts(log):
    _, steps, summary, messages = log
    counts = summary.statistics.channel_message_counts
    for ch in summary.channels.values():
        assert counts[ch.id] == (1 if ch.topic in STATIC else len(steps["time"])), ch.topic
    assert len(messages) == sum(counts.values())


def test_every_body_has_a_transform_that_matches_forward_kinematics(log):
    model, steps, _, messages = log
    data = mujoco.MjData(model)
    names = [scene.body_name(model, b) for b in range(model.nbody)]
    for t in (0, 13):
        _, stamp, tf = _on(messages, "/tf")[t]
        assert stamp == int(round(steps["time"][t] * 1e9))
        by_child = {x.child_frame_id: x for x in tf.transforms}
        assert set(by_child) == set(names[1:])
        data.qpos[:] = steps["qpos"][t]
        mujoco.mj_kinematics(model, data)
        pos, quat = {"world": np.zeros(3)}, {"world": np.array([1.0, 0, 0, 0])}
        for b in range(1, model.nbody):       # parents come before children in MuJoCo
            x = by_child[names[b]]
            parent = names[model.body_parentid[b]]
            assert x.parent_frame_id == parent
            offset, q = np.zeros(3), np.zeros(4)
            r, v = x.rotation, x.translation
            mujoco.mju_rotVecQuat(offset, [v.x, v.y, v.z], quat[parent])
            mujoco.mju_mulQuat(q, quat[parent], [r.w, r.x, r.y, r.z])
            pos[names[b]], quat[names[b]] = pos[parent] + offset, q
            np.testing.assert_allclose(pos[names[b]], data.xpos[b], atol=1e-9)
            np.testing.assert_allclose(q, data.xquat[b], atol=1e-9)


def test_scene_entities_cover_every_geom_and_the_trunk_shows_the_mode(log):
    model, steps, _, messages = log
    entities = {}
    for topic in SCENE_TOPICS:
        for e in _on(messages, topic)[0][2].entities:
            assert e.id not in entities
            entities[e.id] = e
    assert set(entities) == {scene.geom_label(model, g) for g in range(model.ngeom)}
    for g in range(model.ngeom):
        e = entities[scene.geom_label(model, g)]
        assert e.frame_id == scene.body_name(model, model.geom_bodyid[g])
        assert len(e.cubes) + len(e.spheres) + len(e.cylinders) + len(e.triangles) >= 1
    trunk = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, MODE_BODY)
    trunk_box = next(scene.geom_label(model, g) for g in range(model.ngeom)
                     if model.geom_bodyid[g] == trunk and model.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX)
    for t, (_, _, update) in enumerate(_on(messages, "/scene/bodies")):
        assert len(update.entities) == len(scene.scene_groups(model)["bodies"])
        c = {e.id: e for e in update.entities}[trunk_box].cubes[0].color
        np.testing.assert_allclose([c.r, c.g, c.b], mode_color(int(steps["mode"][t])), rtol=1e-6)


_EVERY_TYPE = """
<mujoco>
  <asset>
    <hfield name="bumps" nrow="3" ncol="4" size="1.5 1 0.2 0.1" elevation="0 0 0 0  0 1 0 0  0 0 0 0"/>
    <mesh name="tetra" vertex="0 0 0  1 0 0  0 1 0  0 0 1"/>
    <texture name="checker" type="2d" builtin="checker" rgb1="1 1 1" rgb2="0 0 0" width="8" height="8"/>
    <material name="mat" texture="checker" rgba="1 0 0 1"/>
  </asset>
  <worldbody>
    <geom name="ground" type="plane" size="0 0 1" material="mat"/>
    <geom name="bumps" type="hfield" hfield="bumps" pos="5 0 0"/>
    <body name="trunk" pos="0 0 1">
      <freejoint/>
      <geom name="box" type="box" size="0.1 0.2 0.3"/>
      <geom name="ball" type="sphere" size="0.05" pos="0 0 0.5"/>
      <geom name="egg" type="ellipsoid" size="0.1 0.2 0.3" group="3"/>
      <geom name="can" type="cylinder" size="0.1 0.4"/>
      <geom name="pill" type="capsule" size="0.1 0.4" euler="0 90 0"/>
      <geom name="tetra" type="mesh" mesh="tetra"/>
    </body>
  </worldbody>
</mujoco>
"""


def test_every_geom_type_becomes_foxglove_primitives(tmp_path):
    model = mujoco.MjModel.from_xml_string(_EVERY_TYPE)
    path = write_rollout_mcap(tmp_path / "types.mcap", synthetic_rollout(length=3, model=model), model)
    _, messages = read_log(path)
    prims = {}
    for topic in SCENE_TOPICS:
        prims.update({e.id: e for e in _on(messages, topic)[0][2].entities})
    size = lambda p: [p.size.x, p.size.y, p.size.z]        # noqa: E731
    np.testing.assert_allclose(size(prims["box"].cubes[0]), [0.2, 0.4, 0.6])
    np.testing.assert_allclose(size(prims["ball"].spheres[0]), [0.1] * 3)
    assert prims["ball"].spheres[0].pose.position.z == pytest.approx(0.5)
    np.testing.assert_allclose(size(prims["egg"].spheres[0]), [0.2, 0.4, 0.6])
    can = prims["can"].cylinders[0]
    np.testing.assert_allclose(size(can), [0.2, 0.2, 0.8])
    assert can.bottom_scale == can.top_scale == 1.0
    pill = prims["pill"]
    np.testing.assert_allclose(size(pill.cylinders[0]), [0.2, 0.2, 0.8])
    ends = sorted(s.pose.position.x for s in pill.spheres)
    np.testing.assert_allclose(ends, [-0.4, 0.4], atol=1e-6)      # capsule axis turned onto x
    ground = prims["ground"].triangles[0]
    assert len(ground.indices) == 6 and max(p.x for p in ground.points) == scene.PLANE_HALF_SIZE
    bumps = prims["bumps"].triangles[0]
    assert len(bumps.points) == len(bumps.colors) == 12 and len(bumps.indices) == 3 * 2 * 2 * 3
    peak = max(bumps.points, key=lambda p: p.z)                   # row 1 (y = 0), column 1
    np.testing.assert_allclose([peak.x, peak.y, peak.z], [-0.5, 0.0, 0.2], atol=1e-6)
    assert bumps.pose.position.x == pytest.approx(5.0)
    assert len(prims["tetra"].triangles[0].indices) == 3 * model.mesh_facenum[0]
    # the plane's material colour, tinted by the checker's mean (half white, half black)
    c = ground.color
    np.testing.assert_allclose([c.r, c.g, c.b, c.a], [0.5, 0, 0, 1], atol=0.01)
    assert scene.scene_groups(model) == {"terrain": [0, 1], "bodies": [2, 3, 5, 6, 7], "collision": [4]}


@pytest.mark.parametrize("name", ["flat", "step", "slope", "uneven"])
def test_every_scenario_scene_is_drawable(name):
    model = mujoco.MjModel.from_xml_path(str(mjcf_path(f"scene_{name}.xml")))
    groups = scene.scene_groups(model)
    assert sorted(sum(groups.values(), [])) == list(range(model.ngeom))
    for g in groups["terrain"]:
        assert scene.geom_primitives(model, g)


def test_decoded_values_match(log):
    _, steps, _, messages = log
    t = 9
    joints = _on(messages, "/joint_states")[t][2].joints
    assert [j.name for j in joints] == list(robot.JOINT_NAMES)
    np.testing.assert_allclose([j.effort for j in joints], steps["tau"][t], rtol=1e-6)
    np.testing.assert_allclose([j.position for j in joints], steps["q"][t], rtol=1e-6)
    mode = _on(messages, "/automaton/mode")[t][2]
    assert mode["mode"] == steps["mode"][t]
    np.testing.assert_allclose(mode["probabilities"], steps["mode_probs"][t], rtol=1e-6)
    dyn = _on(messages, "/automaton/dynamics")[t][2]
    np.testing.assert_allclose([dyn["predicted"][n] for n in DYNAMICS_NAMES],
                               steps["predicted_dynamics"][t], rtol=1e-6)
    np.testing.assert_allclose(dyn["error_norm"], np.linalg.norm(
        steps["predicted_dynamics"][t] - steps["actual_dynamics"][t]), rtol=1e-5)
    contacts = _on(messages, "/contacts")[t][2]
    assert contacts["num_feet_on_board"] == int(steps["foot_board_contact"][t].sum())
    reward = _on(messages, "/reward")[t][2]
    np.testing.assert_allclose(reward["total"], steps["reward"][t].sum(), rtol=1e-5)
    assert _on(messages, "/episode")[-1][2]["done"] is True


def test_json_schema_of_a_message():
    schema = json_schema({"mode": 2, "p": [0.5, 0.5], "ok": True, "sub": {"x": 1.0}}, "dhal.X", "d")
    assert schema["title"] == "dhal.X" and schema["required"] == ["mode", "p", "ok", "sub"]
    assert schema["properties"]["mode"] == {"type": "integer"}
    assert schema["properties"]["p"] == {"type": "array", "items": {"type": "number"}}
    assert schema["properties"]["ok"] == {"type": "boolean"}
    assert schema["properties"]["sub"]["properties"]["x"] == {"type": "number"}


def _leaves(node):
    return [node] if isinstance(node, str) else _leaves(node["first"]) + _leaves(node["second"])


def _resolve(message, path: str):
    for field, index in re.findall(r"\.(\w+)|\[(\d+)\]", path):
        message = message[field] if field else message[int(index)]
    return message


def test_layout_panels_read_channels_of_the_log(log):
    model, _, _, messages = log
    layout = json.loads(FOXGLOVE_LAYOUT.read_text())
    assert sorted(_leaves(layout["layout"])) == sorted(layout["configById"])
    first = {}
    for topic, _, msg in messages:
        first.setdefault(topic, msg)
    three_d = layout["configById"]["3D!scene"]
    assert set(three_d["topics"]) == set(SCENE_TOPICS)
    assert three_d["followTf"] in {scene.body_name(model, b) for b in range(model.nbody)}
    paths = [p["value"] for cfg in layout["configById"].values() for p in cfg.get("paths", [])]
    assert len(paths) >= 10
    for path in paths:
        topic = re.match(r"(/[\w/]+)", path).group(1)
        assert isinstance(_resolve(first[topic], path[len(topic):]), (int, float)), path
    probs = layout["configById"]["Plot!modes"]["paths"]
    for k, series in enumerate(probs):
        assert series["color"] == "#%02x%02x%02x" % tuple(round(255 * c) for c in mode_color(k))


def test_bad_shape_is_rejected_without_touching_the_file(tmp_path):
    model = flat_model()
    path = tmp_path / "rollout.mcap"
    write_rollout_mcap(path, synthetic_rollout(length=5, model=model), model)
    before = path.read_bytes()
    for field, cut in (("q", np.s_[:, :11]), ("qpos", np.s_[:, :-1])):
        steps = synthetic_rollout(length=5, model=model)
        steps[field] = steps[field][cut]
        with pytest.raises(ValueError, match=f"'{field}'"):
            write_rollout_mcap(path, steps, model)
    assert path.read_bytes() == before


def test_crash_mid_write_leaves_old_log(tmp_path):
    model = flat_model()
    path = tmp_path / "rollout.mcap"
    write_rollout_mcap(path, synthetic_rollout(length=5, model=model), model)
    before = path.read_bytes()
    steps = synthetic_rollout(length=5, model=model)
    steps["mode"] = steps["mode"].astype(object)
    steps["mode"][3] = "boom"      # int("boom") raises halfway through the messages
    with pytest.raises(ValueError):
        write_rollout_mcap(path, steps, model)
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["rollout.mcap"]

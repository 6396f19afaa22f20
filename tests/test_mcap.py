"""MCAP rollout logs: channels, schemas, counts, decoded values, atomic writes."""

import json

import mujoco
import numpy as np
import pytest
from mcap.reader import make_reader

from dhal_jax.envs import robot
from dhal_jax.resources import mjcf_path
from dhal_jax.io.mcap_log import DYNAMICS_NAMES, channel_schemas, scene_boxes, write_rollout_mcap
from dhal_jax.io.style import mode_color
from rollout_fakes import synthetic_rollout

TOPICS = {"/tf", "/joint_states", "/command", "/phase", "/automaton/mode", "/automaton/dynamics",
          "/contacts", "/reward", "/episode"}


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    steps = synthetic_rollout(length=25, num_modes=3, seed=1)
    path = write_rollout_mcap(tmp_path_factory.mktemp("mcap") / "rollout.mcap", steps)
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        messages = [(ch.topic, msg.log_time, json.loads(msg.data))
                    for _, ch, msg in reader.iter_messages(log_time_order=True)]
    return steps, path, summary, messages


def test_channels_and_schemas(log):
    _, _, summary, _ = log
    topics = {ch.topic: ch for ch in summary.channels.values()}
    assert set(topics) == TOPICS
    for ch in topics.values():
        schema = summary.schemas[ch.schema_id]
        assert ch.message_encoding == "json" and schema.encoding == "jsonschema"
        parsed = json.loads(schema.data)
        assert parsed["type"] == "object" and parsed["required"]
    assert summary.schemas[topics["/tf"].schema_id].name == "foxglove.FrameTransforms"


def test_message_counts(log):
    steps, _, summary, messages = log
    counts = summary.statistics.channel_message_counts
    for ch in summary.channels.values():
        assert counts[ch.id] == len(steps["time"])
    assert len(messages) == len(TOPICS) * len(steps["time"])


def _first(messages, topic, index):
    return [m for m in messages if m[0] == topic][index]


def test_decoded_values_match(log):
    steps, _, _, messages = log
    t = 9
    _, stamp, tf = _first(messages, "/tf", t)
    assert stamp == int(round(steps["time"][t] * 1e9))
    trunk = {x["child_frame_id"]: x for x in tf["transforms"]}["trunk"]
    assert trunk["parent_frame_id"] == "world"
    np.testing.assert_allclose([trunk["translation"][k] for k in "xyz"], steps["base_pos"][t], rtol=1e-6)
    np.testing.assert_allclose([trunk["rotation"][k] for k in "wxyz"], steps["base_quat"][t], rtol=1e-6)
    joints = _first(messages, "/joint_states", t)[2]
    assert joints["name"] == list(robot.JOINT_NAMES)
    np.testing.assert_allclose(joints["effort"], steps["tau"][t], rtol=1e-6)
    mode = _first(messages, "/automaton/mode", t)[2]
    assert mode["mode"] == steps["mode"][t]
    np.testing.assert_allclose(mode["probabilities"], steps["mode_probs"][t], rtol=1e-6)
    dyn = _first(messages, "/automaton/dynamics", t)[2]
    np.testing.assert_allclose([dyn["predicted"][n] for n in DYNAMICS_NAMES],
                               steps["predicted_dynamics"][t], rtol=1e-6)
    np.testing.assert_allclose(dyn["error_norm"], np.linalg.norm(
        steps["predicted_dynamics"][t] - steps["actual_dynamics"][t]), rtol=1e-5)
    contacts = _first(messages, "/contacts", t)[2]
    assert contacts["num_feet_on_board"] == int(steps["foot_board_contact"][t].sum())
    reward = _first(messages, "/reward", t)[2]
    np.testing.assert_allclose(reward["total"], steps["reward"][t].sum(), rtol=1e-5)
    assert _first(messages, "/episode", len(steps["time"]) - 1)[2]["done"] is True


def test_schema_lists_mode_count():
    schema = channel_schemas(5)["/automaton/mode"][1]
    assert schema["properties"]["probabilities"]["maxItems"] == 5


def test_bad_shape_is_rejected_without_touching_the_file(tmp_path):
    path = tmp_path / "rollout.mcap"
    write_rollout_mcap(path, synthetic_rollout(length=5))
    before = path.read_bytes()
    steps = synthetic_rollout(length=5)
    steps["q"] = steps["q"][:, :11]
    with pytest.raises(ValueError, match="'q'"):
        write_rollout_mcap(path, steps)
    assert path.read_bytes() == before


def test_crash_mid_write_leaves_old_log(tmp_path, monkeypatch):
    path = tmp_path / "rollout.mcap"
    write_rollout_mcap(path, synthetic_rollout(length=5))
    before = path.read_bytes()
    steps = synthetic_rollout(length=5)
    steps["mode"] = steps["mode"].astype(object)
    steps["mode"][3] = "boom"      # int("boom") raises halfway through the messages
    with pytest.raises(ValueError):
        write_rollout_mcap(path, steps)
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["rollout.mcap"]


def test_scene_channel_boxes_follow_the_mode(tmp_path):
    model = mujoco.MjModel.from_xml_path(str(mjcf_path("scene_flat.xml")))
    boxes = scene_boxes(model)
    np.testing.assert_allclose(boxes["deck"][2], [0.75, 0.25, 0.02], rtol=1e-6)
    steps = synthetic_rollout(length=12)
    path = write_rollout_mcap(tmp_path / "scene.mcap", steps, boxes)
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        scene = [json.loads(m.data) for _, ch, m in reader.iter_messages(topics=["/scene"])]
    names = {ch.topic: summary.schemas[ch.schema_id].name for ch in summary.channels.values()}
    assert names["/scene"] == "foxglove.SceneUpdate" and len(scene) == 12
    for t, msg in enumerate(scene):
        trunk = {e["id"]: e for e in msg["entities"]}["trunk"]
        assert trunk["frame_id"] == "trunk" and trunk["frame_locked"]
        color = trunk["cubes"][0]["color"]
        np.testing.assert_allclose([color["r"], color["g"], color["b"]], mode_color(int(steps["mode"][t])))

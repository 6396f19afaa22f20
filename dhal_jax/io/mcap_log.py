"""Per-control-step rollout logs as MCAP files that Foxglove opens directly.

Every channel is JSON (schema encoding ``jsonschema``, message encoding ``json``) with a
JSON schema per channel. Poses use Foxglove's own ``foxglove.FrameTransforms`` (exact schema
name), so the 3D panel shows the ``world -> trunk`` and ``world -> deck`` frames. The other
channels (joint states, command, phase indicators, automaton mode, predicted vs actual next
observation, contacts, reward groups, episode) are plain named JSON fields for the plot and
raw-message panels. ``docs/tools.md`` lists the channels.

The writer takes a mapping of numpy arrays with leading time axis ``T`` (``ROLLOUT_FIELDS``),
as produced by ``dhal_jax.rollout.to_numpy``. Files are written to a temporary name and
renamed, so a crash never leaves a half-written log under the final name.
"""

import json
import os
from pathlib import Path

import numpy as np
from mcap.writer import Writer

from dhal_jax.envs import robot
from dhal_jax.envs.rewards import GROUPS as REWARD_GROUPS
from dhal_jax.io.files import atomic_path
from dhal_jax.io.style import mode_color

#: Names of the 33 clean-frame entries (the actor frame without command and last action)
#: followed by the 3 free-foot contacts: the automaton's dynamics target (paper Eq. 3).
DYNAMICS_NAMES = (
    ("roll", "pitch", "angvel_x", "angvel_y", "angvel_z", "gravity_x", "gravity_y", "gravity_z")
    + tuple(f"dq_{j}" for j in robot.JOINT_NAMES)
    + tuple(f"qd_{j}" for j in robot.JOINT_NAMES)
    + ("phase",)
    + tuple(f"contact_{leg}" for leg in robot.FREE_FEET)
)

#: Required arrays (leading axis T) and their trailing shapes; ``K`` is the number of modes.
ROLLOUT_FIELDS = {
    "time": (),
    "base_pos": (3,), "base_quat": (4,), "deck_pos": (3,), "deck_quat": (4,),
    "q": (12,), "qd": (12,), "tau": (12,),
    "command": (3,), "phase": (), "glide_indicator": (), "push_indicator": (),
    "mode": (), "mode_probs": ("K",),
    "predicted_dynamics": (len(DYNAMICS_NAMES),), "actual_dynamics": (len(DYNAMICS_NAMES),),
    "foot_board_contact": (4,), "foot_ground_contact": (4,), "wheel_contact": (4,),
    "reward": (3,), "done": (),
}

_NUM = {"type": "number"}
_TIME = {"type": "object", "title": "time",
         "properties": {"sec": {"type": "integer", "minimum": 0},
                        "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}},
         "required": ["sec", "nsec"]}


def _obj(properties: dict, title: str = "", description: str = "") -> dict:
    out = {"type": "object", "properties": properties, "required": list(properties)}
    if title:
        out["title"] = title
    if description:
        out["description"] = description
    return out


def _named(names, item) -> dict:
    return _obj({n: item for n in names})


def _num_array(length: int | None = None) -> dict:
    out = {"type": "array", "items": _NUM}
    if length is not None:
        out.update(minItems=length, maxItems=length)
    return out


_VEC3 = _obj({"x": _NUM, "y": _NUM, "z": _NUM}, "foxglove.Vector3")
_QUAT = _obj({"x": _NUM, "y": _NUM, "z": _NUM, "w": _NUM}, "foxglove.Quaternion")
_TRANSFORM = _obj({"timestamp": _TIME, "parent_frame_id": {"type": "string"},
                   "child_frame_id": {"type": "string"}, "translation": _VEC3, "rotation": _QUAT},
                  "foxglove.FrameTransform")
_STRINGS = {"type": "array", "items": {"type": "string"}}
_POSE = _obj({"position": _VEC3, "orientation": _QUAT}, "foxglove.Pose")
_COLOR = _obj({"r": _NUM, "g": _NUM, "b": _NUM, "a": _NUM}, "foxglove.Color")
_CUBE = _obj({"pose": _POSE, "size": _VEC3, "color": _COLOR}, "foxglove.CubePrimitive")
_EMPTY = {"type": "array", "maxItems": 0}
#: Primitive lists of a foxglove.SceneEntity; the log uses only cubes.
_PRIMITIVES = ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts", "models")
_ENTITY = _obj({"timestamp": _TIME, "frame_id": {"type": "string"}, "id": {"type": "string"},
                "lifetime": _TIME, "frame_locked": {"type": "boolean"}, "metadata": _EMPTY,
                **{k: ({"type": "array", "items": _CUBE} if k == "cubes" else _EMPTY)
                   for k in _PRIMITIVES}}, "foxglove.SceneEntity")
SCENE_SCHEMA = _obj({"deletions": _EMPTY, "entities": {"type": "array", "items": _ENTITY}},
                    "foxglove.SceneUpdate", "trunk and deck boxes; the trunk shows the mode colour")
_DECK_COLOR = (0.55, 0.33, 0.16)


def channel_schemas(num_modes: int) -> dict:
    """``{topic: (schema name, JSON schema)}`` of every channel the rollout log writes."""
    bool_map = {"type": "boolean"}
    return {
        "/tf": ("foxglove.FrameTransforms",
                _obj({"transforms": {"type": "array", "items": _TRANSFORM}},
                     "foxglove.FrameTransforms", "world->trunk and world->deck poses")),
        "/joint_states": ("dhal.JointState", _obj(
            {"timestamp": _TIME, "name": _STRINGS, "position": _num_array(12),
             "velocity": _num_array(12), "effort": _num_array(12)},
            "dhal.JointState", "Go1 joints (rad, rad/s, N m), FR FL RR RL x hip thigh calf")),
        "/command": ("dhal.Command", _obj({"vx": _NUM, "vy": _NUM, "yaw_rate": _NUM},
                                          "dhal.Command", "velocity command (m/s, rad/s)")),
        "/phase": ("dhal.Phase", _obj({"phase": _NUM, "glide_indicator": _NUM,
                                       "push_indicator": _NUM},
                                      "dhal.Phase", "phase signal and indicators (Table II)")),
        "/automaton/mode": ("dhal.Mode", _obj(
            {"mode": {"type": "integer", "minimum": 0, "maximum": num_modes - 1},
             "probabilities": _num_array(num_modes)},
            "dhal.Mode", "mode chosen by the hybrid automaton and its softmax probabilities")),
        "/automaton/dynamics": ("dhal.DynamicsPrediction", _obj(
            {"predicted": _named(DYNAMICS_NAMES, _NUM), "actual": _named(DYNAMICS_NAMES, _NUM),
             "error_norm": _NUM},
            "dhal.DynamicsPrediction",
            "decoder output of the selected mode vs the next clean frame and free-foot contacts")),
        "/contacts": ("dhal.Contacts", _obj(
            {"feet_on_board": _named(robot.LEGS, bool_map),
             "feet_on_ground": _named(robot.LEGS, bool_map),
             "wheels_on_ground": _named(robot.WHEEL_GEOMS, bool_map),
             "num_feet_on_board": {"type": "integer", "minimum": 0, "maximum": 4}},
            "dhal.Contacts", "foot-deck, foot-ground and wheel-ground contacts")),
        "/reward": ("dhal.RewardGroups", _obj(
            {g: _NUM for g in REWARD_GROUPS + ("total",)},
            "dhal.RewardGroups", "per-step reward group totals (glide, push, sim2real critics)")),
        "/episode": ("dhal.Episode", _obj({"step": {"type": "integer", "minimum": 0},
                                           "done": bool_map},
                                          "dhal.Episode", "control step index and episode end")),
    }


def scene_boxes(model) -> dict:
    """``{frame: (centre (3,), orientation wxyz (4,), full size (3,))}`` in the frame: the
    largest box geom of the ``trunk`` and ``deck`` bodies (visual or collision)."""
    import mujoco

    out = {}
    for frame in ("trunk", "deck"):
        body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, frame)
        boxes = [g for g in range(model.ngeom) if model.geom_bodyid[g] == body
                 and model.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX] if body >= 0 else []
        if not boxes:
            raise ValueError(f"model has no body {frame!r} with a box geom")
        geom = max(boxes, key=lambda g: float(np.prod(model.geom_size[g])))
        out[frame] = (np.array(model.geom_pos[geom]), np.array(model.geom_quat[geom]),
                      2.0 * np.array(model.geom_size[geom]))
    return out


def _scene_message(boxes: dict, stamp: dict, mode: int) -> dict:

    colors = {"trunk": mode_color(mode), "deck": _DECK_COLOR}
    entities = []
    for frame, (centre, quat, size) in boxes.items():
        r, g, b = colors[frame]
        cube = {"pose": {"position": _xyz(centre), "orientation": _xyzw(quat)},
                "size": _xyz(size), "color": {"r": r, "g": g, "b": b, "a": 0.9}}
        entity = {"timestamp": stamp, "frame_id": frame, "id": frame, "lifetime": _time(0),
                  "frame_locked": True, "metadata": []}
        entity.update({k: [cube] if k == "cubes" else [] for k in _PRIMITIVES})
        entities.append(entity)
    return {"deletions": [], "entities": entities}


def check_rollout_fields(steps: dict) -> int:
    """Validate the arrays of a rollout; returns ``T``. Raises ``ValueError`` naming a problem."""
    missing = [k for k in ROLLOUT_FIELDS if k not in steps]
    if missing:
        raise ValueError(f"rollout lacks field(s) {', '.join(missing)}")
    length = np.shape(steps["time"])[0]
    num_modes = np.shape(steps["mode_probs"])[-1]
    for name, trailing in ROLLOUT_FIELDS.items():
        want = (length,) + tuple(num_modes if d == "K" else d for d in trailing)
        if np.shape(steps[name]) != want:
            raise ValueError(f"rollout field {name!r} has shape {np.shape(steps[name])}, want {want}")
    return length


def _time(ns: int) -> dict:
    return {"sec": int(ns // 1_000_000_000), "nsec": int(ns % 1_000_000_000)}


def _xyz(v) -> dict:
    return {"x": float(v[0]), "y": float(v[1]), "z": float(v[2])}


def _xyzw(wxyz) -> dict:
    return {"x": float(wxyz[1]), "y": float(wxyz[2]), "z": float(wxyz[3]), "w": float(wxyz[0])}


def _floats(v) -> list:
    return [float(x) for x in v]


def step_messages(steps: dict, t: int, stamp_ns: int) -> dict:
    """``{topic: message dict}`` for control step ``t`` of a rollout."""
    stamp = _time(stamp_ns)
    pred = steps["predicted_dynamics"][t]
    act = steps["actual_dynamics"][t]
    board = steps["foot_board_contact"][t] > 0.5
    reward = steps["reward"][t]
    return {
        "/tf": {"transforms": [
            {"timestamp": stamp, "parent_frame_id": "world", "child_frame_id": child,
             "translation": _xyz(steps[f"{key}_pos"][t]), "rotation": _xyzw(steps[f"{key}_quat"][t])}
            for child, key in (("trunk", "base"), ("deck", "deck"))]},
        "/joint_states": {"timestamp": stamp, "name": list(robot.JOINT_NAMES),
                          "position": _floats(steps["q"][t]), "velocity": _floats(steps["qd"][t]),
                          "effort": _floats(steps["tau"][t])},
        "/command": dict(zip(("vx", "vy", "yaw_rate"), _floats(steps["command"][t]))),
        "/phase": {"phase": float(steps["phase"][t]),
                   "glide_indicator": float(steps["glide_indicator"][t]),
                   "push_indicator": float(steps["push_indicator"][t])},
        "/automaton/mode": {"mode": int(steps["mode"][t]),
                            "probabilities": _floats(steps["mode_probs"][t])},
        "/automaton/dynamics": {"predicted": dict(zip(DYNAMICS_NAMES, _floats(pred))),
                                "actual": dict(zip(DYNAMICS_NAMES, _floats(act))),
                                "error_norm": float(np.linalg.norm(pred - act))},
        "/contacts": {"feet_on_board": {leg: bool(c) for leg, c in zip(robot.LEGS, board)},
                      "feet_on_ground": {leg: bool(c > 0.5) for leg, c in
                                         zip(robot.LEGS, steps["foot_ground_contact"][t])},
                      "wheels_on_ground": {w: bool(c > 0.5) for w, c in
                                           zip(robot.WHEEL_GEOMS, steps["wheel_contact"][t])},
                      "num_feet_on_board": int(board.sum())},
        "/reward": {**dict(zip(REWARD_GROUPS, _floats(reward))), "total": float(np.sum(reward))},
        "/episode": {"step": t, "done": bool(steps["done"][t] > 0.5)},
    }


def write_rollout_mcap(path, steps: dict, boxes: dict | None = None, start_ns: int = 0) -> Path:
    """Write a rollout (``ROLLOUT_FIELDS`` arrays) as an MCAP log at ``path``; returns the path.

    ``boxes`` (``scene_boxes(model)``) adds a ``/scene`` channel (``foxglove.SceneUpdate``):
    trunk and deck boxes in their frames, the trunk coloured by the current mode.
    Log and publish times are ``start_ns + time * 1e9`` (simulation time since the start).
    """
    length = check_rollout_fields(steps)
    steps = {k: np.asarray(v) for k, v in steps.items()}
    schemas = channel_schemas(int(steps["mode_probs"].shape[-1]))
    if boxes is not None:
        schemas["/scene"] = ("foxglove.SceneUpdate", SCENE_SCHEMA)
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as stream:
            writer = Writer(stream)
            writer.start(profile="", library="dhal_jax")
            channels = {}
            for topic, (name, schema) in schemas.items():
                sid = writer.register_schema(name=name, encoding="jsonschema",
                                             data=json.dumps(schema).encode())
                channels[topic] = writer.register_channel(topic=topic, message_encoding="json",
                                                          schema_id=sid)
            for t in range(length):
                stamp = start_ns + int(round(float(steps["time"][t]) * 1e9))
                messages = step_messages(steps, t, stamp)
                if boxes is not None:
                    messages["/scene"] = _scene_message(boxes, _time(stamp), int(steps["mode"][t]))
                for topic, message in messages.items():
                    writer.add_message(channels[topic], log_time=stamp, publish_time=stamp,
                                       data=json.dumps(message).encode(), sequence=t)
            writer.finish()
            stream.flush()
            os.fsync(stream.fileno())
    return Path(path)

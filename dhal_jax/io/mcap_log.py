"""Per-control-step rollout logs as MCAP files for Foxglove, written with ``foxglove-sdk``.

Foxglove's own schemas (protobuf, through the SDK's typed channels) carry the 3D scene and the
joints: ``/tf`` (``foxglove.FrameTransforms``: every body of the MuJoCo model relative to its
parent, from the recorded ``qpos``), ``/scene/terrain``, ``/scene/bodies`` and
``/scene/collision`` (``foxglove.SceneUpdate``: every geom, ``dhal_jax.io.foxglove_scene``;
the trunk in the automaton's mode colour) and ``/joint_states`` (``foxglove.JointStates``).
The DHAL signals are JSON channels for the plot panels: command, phase and indicators
(paper Table II), mode and mode probabilities, predicted vs actual next frame (Eqs. 3, 6-7),
contacts, reward groups, episode. ``dhal_jax/assets/foxglove_layout.json`` lays them out.

The writer takes a mapping of numpy arrays with leading time axis ``T`` (``ROLLOUT_FIELDS``),
as produced by ``dhal_jax.rollout.episode``. Files are written to a temporary name and
renamed, so a crash never leaves a half-written log under the final name.
"""

import os
from pathlib import Path

import foxglove
import mujoco
import numpy as np
from foxglove import channels as fc
from foxglove import messages as fm

from dhal_jax.envs import robot
from dhal_jax.envs.rewards import GROUPS as REWARD_GROUPS
from dhal_jax.io import foxglove_scene as scene
from dhal_jax.io.files import atomic_path
from dhal_jax.io.record import DYNAMICS_NAMES, check_rollout_fields
from dhal_jax.io.style import mode_color
from dhal_jax.resources import package_path

#: The Foxglove layout (3D scene, mode/phase plots, predicted vs actual) for these logs.
FOXGLOVE_LAYOUT = package_path("assets", "foxglove_layout.json")
#: The body whose geoms show the automaton's mode colour (the LED of paper Fig. 3c).
MODE_BODY = "trunk"

#: ``{topic: (schema title, description)}`` of the JSON channels.
JSON_CHANNELS = {
    "/command": ("dhal.Command", "velocity command (m/s, rad/s)"),
    "/phase": ("dhal.Phase", "phase signal and glide/push indicators (paper Table II)"),
    "/automaton/mode": ("dhal.Mode", "mode chosen by the hybrid automaton, 0-based, and its "
                                     "softmax probabilities (paper Sec. III-B)"),
    "/automaton/dynamics": ("dhal.DynamicsPrediction", "decoder output of the selected mode vs "
                            "the next clean frame and free-foot contacts (paper Eqs. 3, 6-7)"),
    "/contacts": ("dhal.Contacts", "foot-deck, foot-ground and wheel-ground contacts"),
    "/reward": ("dhal.RewardGroups", "per-step reward group totals (glide, push, sim2real critics)"),
    "/episode": ("dhal.Episode", "control step index and episode end"),
}
#: Typed channels (Foxglove schemas) and their SDK channel classes.
TYPED_CHANNELS = {
    "/tf": fc.FrameTransformsChannel, "/joint_states": fc.JointStatesChannel,
    "/scene/terrain": fc.SceneUpdateChannel, "/scene/bodies": fc.SceneUpdateChannel,
    "/scene/collision": fc.SceneUpdateChannel,
}


def json_schema(sample, title: str = "", description: str = "") -> dict:
    """JSON schema of a message built from plain numbers, booleans, strings, lists and dicts."""
    if isinstance(sample, dict):
        out = {"type": "object", "properties": {k: json_schema(v) for k, v in sample.items()},
               "required": list(sample)}
        out.update({k: v for k, v in (("title", title), ("description", description)) if v})
        return out
    if isinstance(sample, list):
        return {"type": "array", "items": json_schema(sample[0]) if sample else {}}
    kinds = ((bool, "boolean"), (int, "integer"), (float, "number"), (str, "string"))
    return {"type": next(name for kind, name in kinds if isinstance(sample, kind))}


def _floats(v) -> list:
    return [float(x) for x in v]


def json_messages(steps: dict, t: int) -> dict:
    """``{topic: message dict}`` of the JSON channels for control step ``t`` of a rollout."""
    pred = steps["predicted_dynamics"][t]
    act = steps["actual_dynamics"][t]
    board = steps["foot_board_contact"][t] > 0.5
    reward = steps["reward"][t]
    return {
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


def joint_states(steps: dict, t: int, stamp_ns: int) -> fm.JointStates:
    """The 12 Go1 joints (rad, rad/s, N m) at control step ``t``."""
    rows = zip(robot.JOINT_NAMES, steps["q"][t], steps["qd"][t], steps["tau"][t])
    joints = [fm.JointState(name=name, position=float(q), velocity=float(qd), effort=float(tau))
              for name, q, qd, tau in rows]
    return fm.JointStates(timestamp=scene.timestamp(stamp_ns), joints=joints)


def write_rollout_mcap(path, steps: dict, model, start_ns: int = 0) -> Path:
    """Write a rollout (``ROLLOUT_FIELDS`` arrays, ``qpos`` of ``model``, the ``mujoco.MjModel``
    the rollout ran in) as an MCAP log at ``path``; returns the path.

    Log times are ``start_ns + time * 1e9`` (simulation time since the start); the static
    scene (terrain, collision geoms) is written once, at the first step, the moving bodies at
    every step with the ``MODE_BODY`` geoms in the mode's colour.
    """
    check_rollout_fields(steps, model.nq)
    steps = {k: np.asarray(v) for k, v in steps.items()}
    stamps = [start_ns + int(round(float(t) * 1e9)) for t in steps["time"]]
    data = mujoco.MjData(model)
    model_scene = scene.ModelScene(model, MODE_BODY)
    static = model_scene.static_updates(stamps[0])
    first = json_messages(steps, 0)
    context = foxglove.Context()     # this file's own channels, apart from any other log
    with atomic_path(path) as tmp, open(tmp, "wb") as stream:
        with foxglove.open_mcap(stream, context=context):
            typed = {topic: cls(topic, context=context) for topic, cls in TYPED_CHANNELS.items()
                     if topic not in scene.STATIC_TOPICS or topic in static}
            plain = {topic: foxglove.Channel(topic, schema=json_schema(first[topic], *info),
                                             context=context)
                     for topic, info in JSON_CHANNELS.items()}
            for topic, update in static.items():
                typed[topic].log(update, log_time=stamps[0])
            for t, stamp in enumerate(stamps):
                data.qpos[:] = steps["qpos"][t]
                mujoco.mj_kinematics(model, data)
                mode_rgba = (*mode_color(int(steps["mode"][t])), 1.0)
                typed["/tf"].log(scene.frame_transforms(model, data, stamp), log_time=stamp)
                typed["/joint_states"].log(joint_states(steps, t, stamp), log_time=stamp)
                typed["/scene/bodies"].log(model_scene.bodies_update(stamp, mode_rgba), log_time=stamp)
                for topic, message in json_messages(steps, t).items():
                    plain[topic].log(message, log_time=stamp)
        stream.flush()
        os.fsync(stream.fileno())
    return Path(path)

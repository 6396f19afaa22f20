"""Writes the ``glide`` and ``push`` keyframes of mjcf/go1.xml (deterministic, plain MuJoCo).

For each pose (robot.GLIDE_POSE, robot.DEFAULT_POSE): level trunk, deck levelled through the
ball joint (its quaternion = inverse of the FL calf's world orientation), trunk height so the
lowest of the wheels (and, for push, the right feet) touches the flat floor; then 1.5 s of
simulation with the servos holding the pose, and the settled qpos (x, y and wheel angles
zeroed) is stored with ctrl = the pose. Run: python mjcf/make_keyframes.py
"""

import re
import sys
from pathlib import Path

import mujoco
import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
from dhal_jax.envs import robot  # noqa: E402

SETTLE_S = 1.5
POSES = {"glide": (robot.GLIDE_POSE, ()), "push": (robot.DEFAULT_POSE, ("FR", "RR"))}


def settled_qpos(m, pose, grounded_feet):
    d = mujoco.MjData(m)
    qadr = [m.jnt_qposadr[m.joint(n).id] for n in robot.JOINT_NAMES]
    ball = m.jnt_qposadr[m.joint("deck_ball").id]
    d.qpos[qadr] = pose
    mujoco.mj_kinematics(m, d)
    d.qpos[ball:ball + 4] = d.xquat[m.body("FL_calf").id] * np.array([1, -1, -1, -1])
    mujoco.mj_kinematics(m, d)
    low = [d.geom_xpos[m.geom(w).id][2] - m.geom_size[m.geom(w).id][0] for w in robot.WHEEL_GEOMS]
    low += [d.geom_xpos[m.geom(f"{leg}_foot").id][2] - 0.02 for leg in grounded_feet]
    d.qpos[2] -= min(low)
    d.ctrl[:] = pose
    for _ in range(int(round(SETTLE_S / m.opt.timestep))):
        mujoco.mj_step(m, d)
    q = d.qpos.copy()
    q[0:2] = 0.0
    for wheel in robot.WHEEL_GEOMS:
        q[m.jnt_qposadr[m.joint(wheel).id]] = 0.0
    return q


def keyframes_xml(m):
    lines = []
    for name, (pose, feet) in POSES.items():
        q = settled_qpos(m, pose, feet)
        lines.append(f'    <key name="{name}" qpos="{" ".join(f"{v:.5g}" for v in q)}"\n'
                     f'         ctrl="{" ".join(f"{v:.5g}" for v in pose)}"/>\n')
    return "".join(lines)


if __name__ == "__main__":
    go1 = HERE / "go1.xml"
    text = go1.read_text()
    model = mujoco.MjModel.from_xml_path(str(HERE / "scene_flat.xml"))
    text = re.sub(r"(  <keyframe>\n).*?(  </keyframe>)", lambda k: k.group(1) + keyframes_xml(model) + k.group(2),
                  text, flags=re.S)
    go1.write_text(text)

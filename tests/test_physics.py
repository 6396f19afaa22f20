"""Physics of the MJCF models (plain C MuJoCo: fast, no compile).

The board coasts on its wheels and stops with them locked, the trucks spring back, the FL
foot stays on its ball joint, the keyframes hold their poses (glide: four feet on the deck,
four wheels on the ground; push: right feet on the ground), an open-loop paddle of the right
legs pushes the board forward or back, the board rolls over the step, a rider holding the
glide pose rolls back down the slope scene's ramp, and the model's numbers are the robot
constants of dhal_jax.envs.robot.
"""

import mujoco
import numpy as np
import pytest

from dhal_jax.resources import mjcf_path
from dhal_jax.envs import robot
from dhal_jax.envs.config import SCENES

DT = 0.005


def load(name):
    return mujoco.MjModel.from_xml_path(str(mjcf_path(name)))


def run(m, d, seconds, each=None):
    for i in range(int(round(seconds / m.opt.timestep))):
        if each is not None:
            each(i, d)
        mujoco.mj_step(m, d)


def coast_distance(m, v0=2.0, seconds=2.0):
    """Distance the lone board rolls in ``seconds`` after a push to ``v0`` along +x."""
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    d.qvel[0] = v0
    run(m, d, seconds)
    return d


def keyframe(m, name):
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key(name).id)
    mujoco.mj_forward(m, d)
    return d


def contact_pairs(m, d):
    names = set()
    for c in d.contact[:d.ncon]:
        names.add(frozenset((m.geom(c.geom1).name, m.geom(c.geom2).name)))
    return names


def deck_frame_offsets(m, d):
    """Feet minus their deck markers, in the deck frame (4, 3)."""
    rot = d.xmat[m.body("deck").id].reshape(3, 3)
    feet = np.stack([d.geom_xpos[m.geom(g).id] for g in robot.FOOT_GEOMS])
    targets = np.stack([d.site_xpos[m.site(s).id] for s in robot.TARGET_SITES])
    return (feet - targets) @ rot


@pytest.fixture(scope="module")
def flat():
    return load("scene_flat.xml")


def test_board_coasts_upright_and_locked_wheels_stop_it():
    m = load("board_alone.xml")
    d = coast_distance(m)
    deck_up = d.xmat[m.body("deck").id].reshape(3, 3)[:, 2]
    assert d.qpos[0] > 2.0, f"free board rolled only {d.qpos[0]:.2f} m"
    assert deck_up[2] > 0.999 and abs(d.qpos[2] - 0.125) < 0.005
    locked = load("board_alone.xml")
    for wheel in robot.WHEEL_GEOMS:
        locked.dof_damping[locked.jnt_dofadr[locked.joint(wheel).id]] = 1e5
    d_locked = coast_distance(locked)
    assert d_locked.qpos[0] < 0.25 * d.qpos[0], "locked wheels should stop the board"


@pytest.mark.parametrize("truck", ["front_truck", "rear_truck"])
def test_tilted_truck_springs_back(truck):
    m = load("board_alone.xml")
    d = mujoco.MjData(m)
    adr = m.jnt_qposadr[m.joint(truck).id]
    d.qpos[adr] = 0.05
    run(m, d, 0.5)
    assert abs(d.qpos[adr]) < 0.003
    assert np.ptp(m.jnt_range[m.joint(truck).id]) == pytest.approx(0.1)


def test_fl_foot_stays_on_deck_under_random_actions(flat):
    m = flat
    d = keyframe(m, "glide")
    rng = np.random.default_rng(0)
    fl_foot, deck = m.geom("FL_foot").id, m.body("deck").id
    gaps = []

    def random_targets(i, d):
        if i % 4 == 0:
            d.ctrl[:] = robot.DEFAULT_POSE + robot.ACTION_SCALE * rng.uniform(-3, 3, 12)
        gaps.append(np.linalg.norm(d.geom_xpos[fl_foot] - d.xpos[deck]))

    run(m, d, 1.0, random_targets)
    assert max(gaps) < 1e-6


@pytest.mark.parametrize("scene", SCENES)
def test_glide_keyframe_holds_pose_on_the_board(scene):
    m = load(f"scene_{scene}.xml")
    d = keyframe(m, "glide")
    np.testing.assert_allclose(d.ctrl, robot.GLIDE_POSE, atol=1e-6)
    run(m, d, 1.5)
    pairs = contact_pairs(m, d)
    for wheel in robot.WHEEL_GEOMS:
        assert frozenset((wheel, "floor")) in pairs, f"{wheel} left the ground"
    for leg in robot.FREE_FEET:
        assert frozenset((f"{leg}_foot", "deck")) in pairs, f"{leg} foot left the deck"
    offsets = deck_frame_offsets(m, d)
    assert np.all(np.linalg.norm(offsets[:, :2], axis=1) < 0.06), offsets
    assert d.xpos[m.body("trunk").id][2] > 0.24
    assert d.xmat[m.body("trunk").id][8] > 0.99


def test_push_keyframe_stands_with_right_feet_on_ground(flat):
    m = flat
    d = keyframe(m, "push")
    np.testing.assert_allclose(d.ctrl, robot.DEFAULT_POSE, atol=1e-6)
    run(m, d, 1.5)
    pairs = contact_pairs(m, d)
    assert frozenset(("FR_foot", "floor")) in pairs and frozenset(("RR_foot", "floor")) in pairs
    assert frozenset(("RL_foot", "deck")) in pairs
    assert d.xpos[m.body("trunk").id][2] > 0.2
    assert d.xmat[m.body("trunk").id][8] > 0.99


def paddle(m, lift_sign, seconds=3.0, freq=3.0, sweep=0.35, lift=0.6):
    """Mean deck velocity (x, y) of an open-loop push from the push keyframe: the right legs
    (FR, RR, in antiphase) sweep their thighs by +-``sweep`` rad and flex the calf by ``lift``
    rad on one half of the stroke (``lift_sign`` picks which half); the left legs hold."""
    d = keyframe(m, "push")
    start = d.xpos[m.body("deck").id].copy()
    base = robot.DEFAULT_POSE

    def gait(i, d):
        q = base.copy()
        for leg, offset in ((robot.LEGS.index("FR"), 0.0), (robot.LEGS.index("RR"), np.pi)):
            angle = 2 * np.pi * freq * i * m.opt.timestep + offset
            q[3 * leg + 1] = base[3 * leg + 1] + sweep * np.sin(angle)
            q[3 * leg + 2] = base[3 * leg + 2] - lift * max(0.0, lift_sign * np.cos(angle))
        d.ctrl[:] = q

    run(m, d, seconds, gait)
    return (d.xpos[m.body("deck").id] - start)[:2] / seconds, d


def test_right_legs_can_push_the_board_both_ways(flat):
    """Pushing is physically possible: a crude open-loop paddle (no learning) moves robot and
    board at ~0.3 m/s, forward or backward by the half of the stroke the feet are lifted on
    (measured: +0.30 / -0.11 m/s at 3 Hz), with the FL foot on its ball joint throughout."""
    forward, d = paddle(flat, lift_sign=-1)
    backward, _ = paddle(flat, lift_sign=+1)
    assert forward[0] > 0.2 and abs(forward[1]) < 0.1
    assert backward[0] < -0.05
    assert d.xmat[flat.body("trunk").id][8] > 0.9                       # upright


def test_board_rolls_over_the_step():
    m = load("scene_step.xml")
    d = keyframe(m, "glide")
    d.qvel[0] = 1.5
    deck = m.body("deck").id
    run(m, d, 2.0)
    step_top = 2 * m.geom_size[m.geom("step").id][2]
    assert d.xpos[deck][0] > 1.0 + 0.6, "board did not get past the step"
    assert d.xpos[deck][2] == pytest.approx(0.125 + step_top, abs=0.01)
    assert d.xmat[m.body("trunk").id][8] > 0.99


def test_a_gliding_rider_rolls_back_down_the_ramp():
    """On the 10 degree ramp robot and board in the glide pose slow down at g sin 10 degrees
    (1.70 m/s^2: rolling loses next to nothing), so a glide phase (2/3 of a 4 s cycle) costs
    4.5 m/s: the slope is climbed in the push phases, or not at all."""
    m = load("scene_slope.xml")
    d = keyframe(m, "glide")
    for j in np.flatnonzero(m.jnt_type == mujoco.mjtJoint.mjJNT_FREE):
        d.qvel[m.jnt_dofadr[j]] = 3.0
    deck = m.body("deck").id
    xs = []

    def hold(i, d):
        d.ctrl[:] = robot.GLIDE_POSE
        if i % 20 == 0:
            xs.append(d.xpos[deck][0])

    run(m, d, 5.0, hold)
    x = np.array(xs)
    t = np.arange(len(x)) * 20 * m.opt.timestep
    v = np.gradient(x, t)
    climbing = (x > 1.6) & (v > 0.1)
    slope = np.polyfit(t[climbing], v[climbing], 1)[0]
    assert slope == pytest.approx(-9.81 * np.sin(np.radians(10.0)), rel=0.08)
    assert 2.0 < x.max() < 4.5 and x[-1] < x.max() - 2.0                 # up the ramp, then back down
    assert d.xmat[m.body("trunk").id][8] > 0.95                          # riding, not fallen


def test_model_numbers_match_robot_constants(flat):
    m = flat
    jids = [m.joint(n).id for n in robot.JOINT_NAMES]
    np.testing.assert_allclose(m.jnt_range[jids, 0], robot.JOINT_LOWER, atol=1e-6)
    np.testing.assert_allclose(m.jnt_range[jids, 1], robot.JOINT_UPPER, atol=1e-6)
    assert [m.joint(m.actuator_trnid[i, 0]).name for i in range(m.nu)] == list(robot.JOINT_NAMES)
    np.testing.assert_allclose(m.actuator_forcerange[:, 1], robot.TORQUE_LIMIT, atol=1e-6)
    np.testing.assert_allclose(m.actuator_gainprm[:, 0], robot.KP)
    np.testing.assert_allclose(m.actuator_biasprm[:, 2], -robot.KD)
    assert m.body_mass[m.body("trunk").id] == pytest.approx(6.204)
    assert m.body_subtreemass[m.body("deck").id] == pytest.approx(1.0 + 2 * 0.5 + 4 * 0.2)
    assert m.opt.timestep == DT
    for leg, offset in zip(robot.LEGS, robot.TARGET_OFFSETS):
        np.testing.assert_allclose(m.site_pos[m.site(f"target_{leg}").id], offset, atol=1e-6)
    wheel_ids = [m.geom(w).id for w in robot.WHEEL_GEOMS]
    assert all(m.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE for g in wheel_ids)
    assert np.all(m.geom_contype == 0) and np.all(m.geom_conaffinity == 0), "contacts must be explicit pairs"


def test_upside_down_trunk_lands_on_the_floor(flat):
    """The trunk's collision capsule meets the floor (the undesired-collision pair exists)."""
    m = flat
    d = keyframe(m, "glide")
    d.qpos[2] = 0.3
    d.qpos[3:7] = [0.0, 1.0, 0.0, 0.0]   # rolled 180 deg: back down
    run(m, d, 1.0)
    assert frozenset(("trunk", "floor")) in contact_pairs(m, d)
    assert d.xpos[m.body("trunk").id][2] < 0.1
    shins = {f"{leg}_calf" for leg in robot.FREE_FEET}
    pairs = [{m.geom(m.pair_geom1[i]).name, m.geom(m.pair_geom2[i]).name} for i in range(m.npair)]
    with_deck = {name for p in pairs if "deck" in p for name in p} - {"deck"}
    assert with_deck == shins | {f"{leg}_foot" for leg in robot.FREE_FEET}

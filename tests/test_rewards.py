"""The three reward groups, each term on hand-built states (paper Table II, appendix)."""

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dhal_jax.envs import robot
from dhal_jax.envs.config import EnvConfig
from dhal_jax.envs.contacts import Contacts, contacts_init, detect_contacts
from dhal_jax.envs.phase import PhaseState
from dhal_jax.envs.rewards import GROUPS, TERM_WEIGHTS, RewardWeights, compute_rewards, contact_number
from sim_frames import DECK_HEIGHT, glide_frame, quat

DT = EnvConfig().control_dt
W = RewardWeights()
GLIDE, PUSH = 0.8, 0.3
PHASE = PhaseState(t=jnp.float32(0.0), period=jnp.float32(4.0), glide=jnp.float32(GLIDE),
                   push=jnp.float32(PUSH), still=jnp.float32(0.0))
COMMAND = jnp.array([1.0, 0.0, 0.5], jnp.float32)
ZERO_ACTION = jnp.zeros(12, jnp.float32)


@functools.lru_cache(maxsize=None)
def _rewards_fn(clip):
    cfg = EnvConfig(clip_group_rewards=clip)
    return jax.jit(functools.partial(compute_rewards, cfg=cfg, weights=W, dt=DT))


def _contacts(sim):
    return detect_contacts(sim, contacts_init(), EnvConfig())


def rewards(sim, prev=None, action=ZERO_ACTION, last_action=ZERO_ACTION, contacts=None, phase=PHASE,
            command=COMMAND, clip=True):
    prev = sim if prev is None else prev
    contacts = _contacts(sim) if contacts is None else contacts
    groups, terms = _rewards_fn(clip)(sim, prev, action, last_action, contacts, phase, command)
    return jax.tree.map(float, groups), jax.tree.map(float, terms)


def _flags(on_board, ground=(0, 0, 0, 0)):
    return Contacts(on_board=jnp.asarray(on_board, jnp.float32), ground=jnp.asarray(ground, jnp.float32),
                    wheels=jnp.ones(4, jnp.float32), free_feet=jnp.zeros(3), free_feet_raw=jnp.zeros(3))


def test_term_names_and_weights_match_the_appendix():
    expected = {
        "glide/feet_on_board": 0.3, "glide/contact_num": 0.3, "glide/feet_distance": 1.8,
        "glide/joint_pos": 1.2, "glide/hip_pos": 1.2,
        "push/lin_vel": 1.6, "push/ang_vel": 0.8, "push/hip_pos": 0.6, "push/orientation": -2.0,
        # our experiment switches, off by default (not in the table)
        "push/feet_ground": 0.0, "push/stance": 0.0, "push/feet_distance": 0.0, "push/joint_pos": 0.0,
        "sim2real/wheel_contact": 0.8, "sim2real/board_height": 1.0, "sim2real/joint_acc": -2.5e-7,
        "sim2real/collisions": -1.0, "sim2real/action_rate": -0.22, "sim2real/delta_torques": -1.0e-7,
        "sim2real/torques": -1.0e-5, "sim2real/lin_vel_z": -0.1, "sim2real/ang_vel_xy": -0.01,
        "sim2real/base_orientation": -25.0,
    }
    assert {k: getattr(W, v) for k, v in TERM_WEIGHTS.items()} == expected
    _, terms = rewards(glide_frame())
    assert set(terms) == set(expected)


def test_perfect_glide_state():
    """Feet on markers, glide pose, level, at rest, wheels down, body 0.15 m above the deck."""
    _, t = rewards(glide_frame(), command=jnp.zeros(3))
    g = GLIDE * DT
    assert t["glide/feet_on_board"] == pytest.approx(0.3 * 4 * g)
    assert t["glide/contact_num"] == pytest.approx(0.3 * 16 * g)       # 2 * (4 + 4) - 0
    assert t["glide/feet_distance"] == pytest.approx(1.8 * g)
    assert t["glide/joint_pos"] == pytest.approx(1.2 * g)
    assert t["glide/hip_pos"] == pytest.approx(1.2 * g)
    assert t["sim2real/wheel_contact"] == pytest.approx(0.8 * DT)
    assert t["sim2real/board_height"] == pytest.approx(1.0 * DT)
    for name in ("joint_acc", "collisions", "action_rate", "delta_torques", "torques", "lin_vel_z",
                 "ang_vel_xy", "base_orientation"):
        assert t[f"sim2real/{name}"] == pytest.approx(0.0, abs=1e-9), name
    # at rest with a zero command both tracking terms are exp(0) = 1
    assert t["push/lin_vel"] == pytest.approx(1.6 * PUSH * DT)
    assert t["push/ang_vel"] == pytest.approx(0.8 * PUSH * DT)


@pytest.mark.parametrize("on_board,ground,expected", [
    ((1, 1, 1, 1), (0, 0, 0, 0), 16.0),   # 2 * (4 + 4)
    ((0, 1, 1, 1), (1, 0, 0, 0), 4.0),    # FR pushing on the ground: 2 * 3 - (1 + 1)
    ((1, 1, 1, 0), (0, 0, 0, 1), 6.0),    # RL off: no penalty (only FR, RR are penalised)
    ((1, 1, 0, 1), (0, 0, 1, 0), 4.0),    # RR off and on the ground
    ((0, 0, 0, 0), (1, 1, 1, 1), -4.0),   # all off: 0 - (2 + 2)
])
def test_contact_number(on_board, ground, expected):
    assert float(contact_number(_flags(on_board, ground))) == expected
    _, t = rewards(glide_frame(), contacts=_flags(on_board, ground))
    assert t["glide/contact_num"] == pytest.approx(0.3 * expected * GLIDE * DT)
    assert t["glide/feet_on_board"] == pytest.approx(0.3 * sum(on_board) * GLIDE * DT)


def test_feet_distance_over_free_feet():
    sim = glide_frame()
    offsets = jnp.array([[0.1, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.2, 0.0], [0.0, 0.0, -0.05]])
    _, t = rewards(sim.replace(feet_pos=sim.feet_pos + offsets))
    # FR 0.1 + RR 0.2 + RL 0.05; the FL foot (on the ball joint) does not count
    assert t["glide/feet_distance"] == pytest.approx(1.8 * np.exp(-3 * 0.35) * GLIDE * DT, rel=1e-5)


def test_joint_and_hip_pose_terms():
    delta = np.full(12, 0.1, np.float32)
    delta[robot.HIP_IDX] = 0.2
    _, t = rewards(glide_frame(q=robot.GLIDE_POSE + delta))
    assert t["glide/joint_pos"] == pytest.approx(1.2 * np.exp(-(4 * 0.04 + 8 * 0.01)) * GLIDE * DT, rel=1e-5)
    assert t["glide/hip_pos"] == pytest.approx(1.2 * np.exp(-4 * 0.04) * GLIDE * DT, rel=1e-5)
    # push hips track the default pose: glide hips are 0.4 rad from it -> exp(-4 * 0.16)
    _, t = rewards(glide_frame())
    assert t["push/hip_pos"] == pytest.approx(0.6 * np.exp(-0.64) * PUSH * DT, rel=1e-5)
    _, t = rewards(glide_frame(q=robot.DEFAULT_POSE))
    assert t["push/hip_pos"] == pytest.approx(0.6 * PUSH * DT)


@pytest.mark.parametrize("yaw", [0.0, np.pi / 2])
def test_velocity_tracking_in_body_frame(yaw):
    v_world = [0.5 * np.cos(yaw), 0.5 * np.sin(yaw), 0.0]     # body vx = 0.5
    sim = glide_frame(base_quat=quat(0.0, 0.0, yaw), base_linvel=v_world, base_angvel=[0.0, 0.0, 0.1])
    _, t = rewards(sim)
    assert t["push/lin_vel"] == pytest.approx(1.6 * np.exp(-0.25 / 0.5) * PUSH * DT, rel=1e-5)
    assert t["push/ang_vel"] == pytest.approx(0.8 * np.exp(-0.16 / 0.2) * PUSH * DT, rel=1e-5)


def test_orientation_terms():
    roll, pitch = 0.3, -0.2
    sim = glide_frame(base_quat=quat(roll, pitch, 1.0))
    g_xy2 = 1.0 - (np.cos(roll) * np.cos(pitch)) ** 2
    _, t = rewards(sim)
    assert t["push/orientation"] == pytest.approx(-2.0 * g_xy2 * PUSH * DT, rel=1e-5)
    assert t["sim2real/base_orientation"] == pytest.approx(-25.0 * g_xy2 * DT, rel=1e-5)


def test_sim2real_terms():
    prev = glide_frame()
    qd = np.zeros(12, np.float32)
    qd[:3] = [2.0, -3.0, 15.0]                  # the 15 rad/s change is clipped to 10
    tau = np.zeros(12, np.float32)
    tau[[0, 5]] = [3.0, -4.0]
    sim = glide_frame(base_pos=[0.0, 0.0, DECK_HEIGHT + 0.15 + 0.1], qd=qd, tau=tau, base_linvel=[0.0, 0.0, 2.0],
                      base_angvel=[2.0, -0.5, 0.0], collision_force=[0.0, 0.05, 0.2, 5.0],
                      wheel_ground_force=[30.0, 30.0, 30.0, 0.0])
    action = jnp.zeros(12).at[:2].set([3.0, 4.0])
    _, t = rewards(sim, prev=prev, action=action)
    assert t["sim2real/wheel_contact"] == 0.0
    assert t["sim2real/board_height"] == pytest.approx(np.exp(-4 * 0.1) * DT, rel=1e-4)
    assert t["sim2real/joint_acc"] == pytest.approx(-2.5e-7 * (4 + 9 + 100) / DT ** 2 * DT, rel=1e-5)
    assert t["sim2real/collisions"] == pytest.approx(-1.0 * 2 * DT)
    assert t["sim2real/action_rate"] == pytest.approx(-0.22 * 5.0 * DT, rel=1e-6)
    assert t["sim2real/delta_torques"] == pytest.approx(-1e-7 * 25.0 * DT, rel=1e-6)
    assert t["sim2real/torques"] == pytest.approx(-1e-5 * 25.0 * DT, rel=1e-6)
    assert t["sim2real/lin_vel_z"] == pytest.approx(-0.1 * 1.5 ** 2 * DT, rel=1e-6)
    assert t["sim2real/ang_vel_xy"] == pytest.approx(-0.01 * (1.0 + 0.25) * DT, rel=1e-6)
    # delta torques against a non-zero previous torque, action rate against the last action
    _, t = rewards(sim, prev=prev.replace(tau=jnp.asarray(tau) + 1.0), action=action, last_action=action)
    assert t["sim2real/delta_torques"] == pytest.approx(-1e-7 * 12.0 * DT, rel=1e-6)
    assert t["sim2real/action_rate"] == 0.0


def test_indicators_gate_glide_and_push_groups():
    sim = glide_frame()
    _, on = rewards(sim)
    _, off = rewards(sim, phase=PHASE.replace(glide=jnp.float32(0.0), push=jnp.float32(1.0)))
    for name in on:
        group = name.split("/")[0]
        scale = {"glide": 0.0, "push": 1.0 / PUSH, "sim2real": 1.0}[group]
        assert off[name] == pytest.approx(on[name] * scale, rel=1e-5, abs=1e-12), name


def test_groups_sum_their_terms_and_clip_at_zero():
    calm = glide_frame()
    groups, terms = rewards(calm, clip=False)
    for group in GROUPS:
        total = sum(v for k, v in terms.items() if k.startswith(group + "/"))
        assert groups[group] == pytest.approx(total, rel=1e-5)
        assert total > 0
    # a violent, tilted state: sim2real and push totals go negative
    wild = glide_frame(base_quat=quat(0.8, 0.5, 0.0), tau=np.full(12, 30.0), wheel_ground_force=np.zeros(4),
                       collision_force=np.full(4, 10.0), base_pos=[0.0, 0.0, 1.0])
    raw, terms = rewards(wild, prev=calm, command=jnp.array([1.6, 0.0, 0.8]), clip=False)
    clipped, _ = rewards(wild, prev=calm, command=jnp.array([1.6, 0.0, 0.8]), clip=True)
    assert raw["sim2real"] < 0 and clipped["sim2real"] == 0.0
    assert raw["sim2real"] == pytest.approx(sum(v for k, v in terms.items() if k.startswith("sim2real/")), rel=1e-5)
    assert clipped["glide"] == pytest.approx(raw["glide"]) and raw["glide"] > 0


def test_weights_scale_terms_linearly():
    sim = glide_frame()
    doubled = dataclasses.replace(W, feet_distance=3.6)
    fn = jax.jit(functools.partial(compute_rewards, cfg=EnvConfig(), weights=doubled, dt=DT))
    _, terms = fn(sim, sim, ZERO_ACTION, ZERO_ACTION, _contacts(sim), PHASE, COMMAND)
    _, base = rewards(sim)
    assert float(terms["glide/feet_distance"]) == pytest.approx(2 * base["glide/feet_distance"])


def test_phase_must_be_the_phase_state():
    sim = glide_frame()
    with pytest.raises(TypeError, match="PhaseState"):
        compute_rewards(sim, sim, ZERO_ACTION, ZERO_ACTION, _contacts(sim), jnp.float32(0.5), COMMAND,
                        EnvConfig(), W, DT)


@pytest.mark.parametrize("on_board,ground,expected", [
    ((0, 1, 0, 1), (1, 0, 1, 0), 2.0),    # push stance: FR, RR on the ground
    ((0, 1, 1, 1), (1, 0, 0, 0), 1.0),    # FR alone pushing
    ((1, 1, 1, 1), (1, 0, 1, 0), 0.0),    # on the deck (a ground flag there does not count)
    ((0, 0, 0, 0), (0, 1, 0, 1), 0.0),    # only left feet on the ground
])
def test_push_feet_ground(on_board, ground, expected):
    """The optional push-phase contact term counts FR, RR on the ground off the deck."""
    weights = dataclasses.replace(W, push_feet_ground=0.5)
    cfg = EnvConfig()
    _, t = compute_rewards(glide_frame(), glide_frame(), ZERO_ACTION, ZERO_ACTION,
                           _flags(on_board, ground), PHASE, COMMAND, cfg, weights, DT)
    assert float(t["push/feet_ground"]) == pytest.approx(0.5 * expected * PUSH * DT)
    _, t0 = rewards(glide_frame(), contacts=_flags(on_board, ground))
    assert t0["push/feet_ground"] == 0.0                 # weight 0 by default (paper table)


@pytest.mark.parametrize("on_board,ground,expected", [
    ((0, 1, 0, 1), (1, 0, 1, 0), 1.0),    # push stance: FR and RR on the ground
    ((1, 1, 0, 1), (0, 0, 1, 0), 0.0),    # RR alone kicking, FR on the deck
    ((0, 1, 1, 1), (1, 0, 0, 0), 0.0),    # FR alone
    ((0, 1, 0, 1), (1, 0, 0, 0), 0.0),    # both off the deck, RR in the air
])
def test_push_stance(on_board, ground, expected):
    """The optional stance term pays only while both right feet are on the ground."""
    weights = dataclasses.replace(W, push_stance=0.7)
    _, t = compute_rewards(glide_frame(), glide_frame(), ZERO_ACTION, ZERO_ACTION,
                           _flags(on_board, ground), PHASE, COMMAND, EnvConfig(), weights, DT)
    assert float(t["push/stance"]) == pytest.approx(0.7 * expected * PUSH * DT)
    _, t0 = rewards(glide_frame(), contacts=_flags(on_board, ground))
    assert t0["push/stance"] == 0.0                      # weight 0 by default


def _pushing_feet_at(dx=0.0, lateral=robot.PUSH_FOOT_LATERAL, height=robot.FOOT_RADIUS):
    """Glide frame with FR, RR moved to deck-frame (x + dx, y + lateral) of their markers at
    world height ``height`` (level deck, so deck and world axes agree)."""
    sim = glide_frame()
    feet = np.asarray(sim.feet_pos).copy()
    for i in (robot.LEGS.index("FR"), robot.LEGS.index("RR")):
        feet[i] += (dx, lateral, 0.0)
        feet[i, 2] = height
    return glide_frame(feet_pos=feet)


@pytest.mark.parametrize("dx", [0.0, 0.12, -0.2])
def test_push_feet_distance_pays_the_stance_beside_the_deck(dx):
    """1 with both right feet on the ground beside the deck, wherever along the stroke (x)."""
    weights = dataclasses.replace(W, push_feet_distance=0.9)
    sim = _pushing_feet_at(dx)
    _, t = compute_rewards(sim, sim, ZERO_ACTION, ZERO_ACTION, _flags((0, 1, 0, 1), (1, 0, 1, 0)),
                           PHASE, COMMAND, EnvConfig(), weights, DT)
    assert float(t["push/feet_distance"]) == pytest.approx(0.9 * PUSH * DT, rel=1e-5)
    assert rewards(sim)[1]["push/feet_distance"] == 0.0      # weight 0 by default


def test_push_feet_distance_falls_off_with_lateral_and_height_error():
    weights = dataclasses.replace(W, push_feet_distance=1.0)

    def value(sim):
        _, t = compute_rewards(sim, sim, ZERO_ACTION, ZERO_ACTION, _flags((1, 1, 1, 1)), PHASE, COMMAND,
                               EnvConfig(), weights, DT)
        return float(t["push/feet_distance"]) / (PUSH * DT)

    # on the deck: each foot 0.17 m inward and DECK_HEIGHT - r above the ground
    on_deck = np.exp(-3 * 2 * np.hypot(0.17, DECK_HEIGHT - robot.FOOT_RADIUS))
    assert value(glide_frame()) == pytest.approx(on_deck, rel=1e-4)
    assert value(_pushing_feet_at(lateral=robot.PUSH_FOOT_LATERAL - 0.1)) == pytest.approx(np.exp(-0.6), rel=1e-4)
    assert value(_pushing_feet_at(height=robot.FOOT_RADIUS + 0.05)) == pytest.approx(np.exp(-0.3), rel=1e-4)


def test_push_joint_pos_pulls_every_joint_to_the_push_pose():
    """Optional mirror of glide/joint_pos: 1 in the push (default) pose, exp(-err^2) off it."""
    weights = dataclasses.replace(W, push_joint_pos=0.8)

    def value(q):
        sim = glide_frame(q=jnp.asarray(q))
        _, t = compute_rewards(sim, sim, ZERO_ACTION, ZERO_ACTION, _flags((1, 1, 1, 1)), PHASE, COMMAND,
                               EnvConfig(), weights, DT)
        return float(t["push/joint_pos"]) / (0.8 * PUSH * DT)

    assert value(robot.DEFAULT_POSE) == pytest.approx(1.0, rel=1e-5)
    off = robot.DEFAULT_POSE.copy()
    off[robot.LEGS.index("FR") * 3 + 2] += 0.5          # FR calf 0.5 rad off: a stroke's swing
    assert value(off) == pytest.approx(np.exp(-0.25), rel=1e-5)
    glide = np.sum((robot.GLIDE_POSE - robot.DEFAULT_POSE) ** 2)
    assert value(robot.GLIDE_POSE) == pytest.approx(np.exp(-glide), rel=1e-4)
    assert rewards(glide_frame())[1]["push/joint_pos"] == 0.0      # weight 0 by default

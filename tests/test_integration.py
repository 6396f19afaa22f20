"""Integration of the MJX skateboard world: does the assembled env give the learner its signals?

One compiled rollout (``rollout`` fixture) of the real env (no noise, no randomisation, no
pushes, glide resets forced) with 6 envs for ``STEPS`` control steps:

- envs 0, 1: hold the glide pose from the glide keyframe (``GLIDE_ACTION``);
- envs 2, 3: uniform random actions in [-3, 3] from the same glide resets;
- envs 4, 5: hold the push (default) pose (action 0) from push-keyframe resets.

The glide reset starts the cycle clock at 0, so with T = 4 s the window covers glide
(steps 1-16), push (17-83) and glide again (84-), and the indicators must switch twice.
Measured values (CPU, this commit) are quoted next to each threshold.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dhal_jax import envs
from dhal_jax.envs import robot
from dhal_jax.envs.observations import CRITIC_SLICES, FRAME_SLICES
from dhal_jax.envs.rewards import GROUPS

STEPS = 120
GLIDE_HOLD, RANDOM, PUSH_HOLD = (0, 1), (2, 3), (4, 5)
MODES = np.array([0, 0, 1, 1, 2, 2])
#: reset key of each env: the random envs start from the glide-hold envs' resets (same command)
RESET_KEYS = np.array([0, 1, 0, 1, 4, 5])
GLIDE_ACTION = np.clip((robot.GLIDE_POSE - robot.DEFAULT_POSE) / robot.ACTION_SCALE,
                       -robot.ACTION_BOUND, robot.ACTION_BOUND).astype(np.float32)
ENV_ARGS = dict(obs_noise=False, randomize=False, push_robots=False)


def _policy_actions(key, t):
    """(6, 12) actions of the three policies (MODES) at step ``t``."""
    rnd = jax.random.uniform(jax.random.fold_in(key, t), (len(MODES), robot.NUM_JOINTS), jnp.float32,
                             -robot.ACTION_BOUND, robot.ACTION_BOUND)
    mode = jnp.asarray(MODES)[:, None]
    return jnp.where(mode == 0, jnp.asarray(GLIDE_ACTION), jnp.where(mode == 1, rnd, 0.0))


def _record(state):
    c = state.info["contacts"]
    clean = CRITIC_SLICES["clean_frame"]
    return dict(metrics=state.metrics, reward=state.reward, done=state.done,
                truncation=state.info["truncation"], command=state.info["command"], on_board=c.on_board, wheels=c.wheels,
                dynamics=state.obs["dynamics"], critic_clean=state.obs["critic"][:, clean],
                terminal_clean=state.info["terminal_critic"][:, clean],
                actor_phase=state.obs["actor"][:, -1, FRAME_SLICES["phase"]][:, 0],
                critic_indicators=state.obs["critic"][:, CRITIC_SLICES["indicators"]])


def _initial_states(glide_env, push_env):
    keys = jax.random.split(jax.random.PRNGKey(0), len(MODES))[jnp.asarray(RESET_KEYS)]
    glide = jax.jit(jax.vmap(glide_env.reset))(keys)
    push = jax.jit(jax.vmap(push_env.reset))(keys)
    is_push = jnp.asarray(MODES == 2)
    return jax.tree.map(lambda g, p: jnp.where(is_push.reshape((-1,) + (1,) * (g.ndim - 1)), p, g),
                        glide, push)


@pytest.fixture(scope="module")
def env():
    return envs.make("skateboard", glide_reset_fraction=1.0, **ENV_ARGS)


@pytest.fixture(scope="module")
def rollout(env):
    """Per-step records (numpy, leading dims (STEPS, 6)) of the three policies."""
    push_env = envs.make("skateboard", glide_reset_fraction=0.0, **ENV_ARGS)
    step = jax.vmap(env.step)
    key = jax.random.PRNGKey(1)

    def body(state, t):
        state = step(state, _policy_actions(key, t))
        return state, _record(state)

    run = jax.jit(lambda s: jax.lax.scan(body, s, jnp.arange(STEPS))[1])
    return jax.tree.map(np.asarray, run(_initial_states(env, push_env)))


def _max_term(env, weight):
    """Largest per-step value of a term whose expression peaks at 1 (weight x dt)."""
    return getattr(env.config.rewards, weight) * env.config.control_dt


def _glide_steps(rollout):
    return rollout["metrics"]["glide_indicator"] > 0.99


def _push_steps(rollout):
    return rollout["metrics"]["push_indicator"] > 0.99


def test_holding_poses_never_terminates(rollout):
    done = rollout["done"]
    # measured: no done for glide- and push-hold; random envs end first at steps 48 and 53
    assert done[:, GLIDE_HOLD + PUSH_HOLD].sum() == 0
    assert np.all(done[:, RANDOM].sum(0) >= 1)
    assert rollout["truncation"].sum() == 0


def test_glide_hold_beats_random_on_glide_reward(rollout):
    per_step = {g: rollout["reward"][g].mean(0) for g in GROUPS}
    # measured (120 steps): glide 0.085 (hold) vs 0.021 / 0.018 (random); sim2real 0.034 vs 0.0
    assert per_step["glide"][list(GLIDE_HOLD)].min() > 2.0 * per_step["glide"][list(RANDOM)].max()
    assert per_step["sim2real"][list(GLIDE_HOLD)].min() > 2.0 * per_step["sim2real"][list(RANDOM)].max()


def test_glide_hold_earns_near_max_glide_terms_in_glide_phase(env, rollout):
    m, g = rollout["metrics"], _glide_steps(rollout)[:, GLIDE_HOLD]
    on_board = rollout["on_board"][:, GLIDE_HOLD].sum(-1)
    assert g.sum() >= 70  # measured: 43 glide steps each
    # measured: 4 feet on board on 100 % of glide steps (random: ~10 %)
    assert np.mean(on_board[g] >= 3) >= 0.9
    assert np.mean(rollout["on_board"][:, RANDOM].sum(-1)[_glide_steps(rollout)[:, RANDOM]] >= 3) < 0.5
    # measured minimum fractions of the maximum: feet_on_board 0.99, contact_num 0.99 (all four
    # on board, no right foot on the ground: 2 x 8; < 1 from the indicator filter's tail),
    # feet_distance 0.72 (the keyframe's feet sit 1.5-3.8 cm from their markers), joint_pos 0.89
    # (calves sag 0.13-0.19 rad under the PD servos), hip_pos 0.99
    fractions = {"feet_on_board": ("feet_on_board", 4.0, 0.95), "contact_num": ("contact_num", 16.0, 0.95),
                 "feet_distance": ("feet_distance", 1.0, 0.6), "joint_pos": ("joint_pos", 1.0, 0.8),
                 "hip_pos": ("glide_hip_pos", 1.0, 0.9)}
    for term, (weight, peak, frac) in fractions.items():
        values = m[f"glide/{term}"][:, GLIDE_HOLD][g]
        assert values.min() >= frac * peak * _max_term(env, weight), term


def test_wheels_stay_on_the_ground_while_holding(env, rollout):
    hold = list(GLIDE_HOLD + PUSH_HOLD)
    # measured: all four wheels on the ground on every step of both hold policies
    assert np.all(rollout["wheels"][:, hold].sum(-1) == 4)
    np.testing.assert_allclose(rollout["metrics"]["sim2real/wheel_contact"][:, hold],
                               _max_term(env, "wheel_contact"), rtol=1e-5)


def test_push_hold_earns_near_max_push_terms_in_push_phase(env, rollout):
    m, p = rollout["metrics"], _push_steps(rollout)[:, PUSH_HOLD]
    assert p.sum() >= 50  # push resets start at T/4: measured 33 push steps each
    # measured: push/hip_pos >= 0.98 of its max; orientation sum g_xy^2 <= 0.0056
    hip = m["push/hip_pos"][:, PUSH_HOLD][p]
    assert hip.min() >= 0.9 * _max_term(env, "push_hip_pos")
    tilt = m["push/orientation"][:, PUSH_HOLD][p] / _max_term(env, "orientation")
    assert tilt.max() < 0.05


def test_indicators_follow_the_phase_and_gate_their_terms(env, rollout):
    m = rollout["metrics"]
    glide, push = m["glide_indicator"], m["push_indicator"]
    np.testing.assert_allclose(glide + push, 1.0, atol=1e-5)
    # glide-reset envs: clock starts at 0; phi = sin(2 pi t / T) after step k is at t = k dt
    t = np.arange(1, STEPS + 1) * env.config.control_dt
    phi = np.sin(2 * np.pi * t / env.config.cycle_period_s)
    # measured: every glide-reset env has a moving command (the phase runs)
    assert np.all(np.linalg.norm(rollout["command"][0, :4], axis=-1) >= env.config.still_threshold)
    for e in GLIDE_HOLD + RANDOM:
        alive = np.cumsum(rollout["done"][:, e]) == 0  # before the first reset
        np.testing.assert_allclose(m["phase"][alive, e], phi[alive], atol=1e-5)
    # the learner sees the same phase (actor's newest frame) and indicators (critic)
    live = rollout["done"] < 0.5
    np.testing.assert_allclose(rollout["actor_phase"][live], m["phase"][live], atol=1e-6)
    np.testing.assert_allclose(rollout["critic_indicators"][live],
                               np.stack([glide, push], -1)[live], atol=1e-6)
    active = glide[:, 0] > 0.5
    switches = np.abs(np.diff(active.astype(int))).sum()
    # measured: 2 switches (glide -> push at step 17, push -> glide at 84), each 1 step behind
    # the raw indicator because of the low-pass filter
    assert switches == 2
    assert np.sum(active != (phi < 0.5)) <= switches
    # each phase's terms vanish in the other phase (measured: <= 6.4e-5 from the LPF tails)
    for group, off in (("push", glide > 0.999), ("glide", push > 0.999)):
        for name, values in m.items():
            if name.startswith(group + "/"):
                assert np.abs(values[off]).max() < 1e-4, name


def test_group_rewards_are_clipped_sums_of_their_terms(env, rollout):
    for group in GROUPS:
        total = sum(v for k, v in rollout["metrics"].items() if k.startswith(group + "/"))
        np.testing.assert_allclose(rollout["reward"][group], np.maximum(total, 0.0), atol=1e-6)


def test_dynamics_target_is_the_pre_reset_clean_frame(rollout):
    dyn, done = rollout["dynamics"], rollout["done"] > 0.5
    np.testing.assert_allclose(dyn[..., :33], rollout["terminal_clean"], atol=1e-6)
    np.testing.assert_allclose(dyn[~done][:, :33], rollout["critic_clean"][~done], atol=1e-6)
    # at auto-resets the observation is the fresh episode's (measured differences 1.0-2.4)
    assert done.sum() >= 2
    assert np.all(np.abs(dyn[done][:, :33] - rollout["critic_clean"][done]).max(-1) > 0.1)
    assert set(np.unique(dyn[..., 33:])) <= {0.0, 1.0}
    # holding either pose presses all three free feet (FR, RR, RL) on deck or ground
    assert np.all(dyn[:, list(GLIDE_HOLD + PUSH_HOLD), 33:] == 1.0)

"""Multi-critic PPO maths (paper appendix A) and the learner's update."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dhal_jax import learner
from dhal_jax.envs.types import ObsSpec
from dhal_jax.ppo import losses
from dhal_jax.ppo.gae import gae
from dhal_jax.training.update import Transition, merge_rewards, update

SPEC = ObsSpec(history=20, frame=6, critic=7, dynamics=5, contacts=2, action=3)
T, N = 4, 32
GAMMA, LAM = 0.9, 0.5
REWARD = np.array([1.0, 2.0, 3.0])
VALUE = np.array([0.5, 1.0, 1.5])
LAST = 2.0


def _gae_one(done, truncation, bootstrap):
    """Three steps, one env, one group."""
    adv, ret = gae(jnp.asarray(REWARD)[:, None, None], jnp.asarray(VALUE)[:, None, None],
                   jnp.asarray(done)[:, None], jnp.asarray(truncation)[:, None],
                   jnp.asarray(bootstrap)[:, None, None], jnp.array([[LAST]]), GAMMA, LAM)
    return np.asarray(adv[:, 0, 0]), np.asarray(ret[:, 0, 0])


def test_gae_hand_computed():
    # no episode end: deltas 1.4, 2.35, 3.3; A = 3.12575, 3.835, 3.3
    adv, ret = _gae_one([0, 0, 0], [0, 0, 0], [0, 0, 0])
    np.testing.assert_allclose(adv, [3.12575, 3.835, 3.3], rtol=1e-6)
    np.testing.assert_allclose(ret, adv + VALUE, rtol=1e-6)
    # failure at t = 1: no bootstrap, recursion cut: A_1 = 2 - 1 = 1, A_0 = 1.4 + 0.45 * 1
    adv, _ = _gae_one([0, 1, 0], [0, 0, 0], [0, 9.0, 0])
    np.testing.assert_allclose(adv, [1.85, 1.0, 3.3], rtol=1e-6)
    # timeout at t = 1 with V(terminal) = 4: r_1 = 2 + 0.9 * 4 = 5.6, A_1 = 4.6, A_0 = 1.4 + 0.45 * 4.6
    adv, _ = _gae_one([0, 1, 0], [0, 1, 0], [0, 4.0, 0])
    np.testing.assert_allclose(adv, [3.47, 4.6, 3.3], rtol=1e-6)


def test_gae_groups_are_independent():
    key = jax.random.key(0)
    k = jax.random.split(key, 3)
    r, v, bv = (jax.random.normal(kk, (5, 2, 3)) for kk in k[:3])
    last = jax.random.normal(k[3], (2, 3))
    done = jnp.array([[0, 0], [1, 0], [0, 0], [0, 1], [0, 0]], jnp.float32)
    trunc = jnp.array([[0, 0], [1, 0], [0, 0], [0, 0], [0, 0]], jnp.float32)
    adv, _ = gae(r, v, done, trunc, bv, last, GAMMA, LAM)
    for g in range(3):
        adv_g, _ = gae(r[..., g:g + 1], v[..., g:g + 1], done, trunc, bv[..., g:g + 1], last[:, g:g + 1], GAMMA, LAM)
        np.testing.assert_allclose(adv[..., g], adv_g[..., 0], rtol=1e-6)


def test_advantage_normalisation_and_weights():
    adv = jax.random.normal(jax.random.key(0), (50, 4, 3)) * jnp.array([0.1, 5.0, 30.0]) + 7.0
    norm = losses.normalise_advantages(adv)
    np.testing.assert_allclose(norm.mean((0, 1)), 0.0, atol=1e-5)
    np.testing.assert_allclose(norm.std((0, 1)), 1.0, rtol=1e-4)
    combined = losses.combine_advantages(jnp.array([[1.0, 2.0, -4.0]]), (0.35, 0.4, 0.25))
    np.testing.assert_allclose(combined, [0.35 + 0.8 - 1.0], rtol=1e-6)


def test_reward_merging_for_single_critics():
    r = jnp.array([[1.0, 2.0, 4.0]])
    np.testing.assert_allclose(merge_rewards(r, learner.LearnerConfig(critic="multi")), r)
    np.testing.assert_allclose(merge_rewards(r, learner.LearnerConfig(critic="single")), [[7.0]])
    np.testing.assert_allclose(merge_rewards(r, learner.LearnerConfig(critic="single_transfer")),
                               [[0.35 + 0.8 + 1.0]], rtol=1e-6)


def test_clipped_losses_known_numbers():
    ratio = jnp.array([1.5, 0.5, 1.1])
    loss, clip_fraction = losses.clipped_surrogate(jnp.log(ratio), jnp.zeros(3), jnp.array([1.0, 1.0, -1.0]), 0.2)
    # terms min(1.5, 1.2) = 1.2, min(0.5, 0.8) = 0.5, min(-1.1, -1.1) = -1.1
    np.testing.assert_allclose(loss, -(1.2 + 0.5 - 1.1) / 3, rtol=1e-5)
    np.testing.assert_allclose(clip_fraction, 2 / 3, rtol=1e-6)
    value = jnp.array([[2.0, 1.1]])
    old = jnp.array([[1.0, 1.0]])
    returns = jnp.array([[3.0, 0.0]])
    # critic 0: max((2-3)^2, (1.2-3)^2) = 3.24; critic 1: max(1.21, 1.21)
    np.testing.assert_allclose(losses.clipped_value_loss(value, old, returns, 0.2), [3.24, 1.21], rtol=1e-5)
    np.testing.assert_allclose(losses.approx_kl(jnp.zeros(4), jnp.zeros(4)), 0.0, atol=1e-7)
    assert losses.approx_kl(jnp.array([0.3, -0.2]), jnp.zeros(2)) > 0


def test_adaptive_lr_rule():
    rule = lambda lr, kl: float(losses.adaptive_lr(jnp.float32(lr), jnp.float32(kl), 0.01, 1.5, 1e-5, 1e-2))
    np.testing.assert_allclose(rule(3e-4, 0.03), 2e-4, rtol=1e-5)
    np.testing.assert_allclose(rule(2e-4, 0.001), 3e-4, rtol=1e-5)
    np.testing.assert_allclose(rule(2e-4, 0.01), 2e-4, rtol=1e-6)
    np.testing.assert_allclose(rule(1.2e-5, 0.5), 1e-5, rtol=1e-5)
    np.testing.assert_allclose(rule(8e-3, 0.0001), 1e-2, rtol=1e-5)


def _batch(ls, cfg, key, reward_fn=None):
    """A rollout of one-step episodes; ``reward_fn(action) -> (T, N)`` glide reward (else the
    three groups are fixed linear functions of the critic observation)."""
    k = jax.random.split(key, 3)
    obs = {"actor": jax.random.normal(k[0], (T, N, SPEC.history, SPEC.frame)),
           "critic": jax.random.normal(k[1], (T, N, SPEC.critic))}
    action, info = learner.act(ls.params, obs, k[2], cfg)
    if reward_fn is None:
        reward = obs["critic"][..., :3] * jnp.array([1.0, -2.0, 0.5])
    else:
        reward = jnp.stack([reward_fn(action), jnp.zeros((T, N)), jnp.zeros((T, N))], -1)
    last = obs["actor"][..., -1, :]
    contacts = (last[..., :SPEC.contacts] > 0).astype(jnp.float32)
    target = jnp.concatenate([last[..., :SPEC.dynamics] * 0.5, contacts], -1)
    return Transition(
        obs=obs, action=info["raw_action"], log_prob=info["log_prob"], value=info["values"], reward=reward,
        done=jnp.ones((T, N)), truncation=jnp.zeros((T, N)), next_dynamics=target,
        bootstrap_value=info["values"], last_value=info["values"][0], mode=info["mode"])


CFG = learner.small_config(num_epochs=2, num_minibatches=4, learning_rate=1e-3, dynamics_lr=3e-3,
                           lr_schedule="fixed")


@pytest.fixture(scope="module")
def jitted():
    jit_update = jax.jit(lambda ls, b, k: update(ls, b, k, CFG))
    batch = jax.jit(lambda ls, k: _batch(ls, CFG, k, lambda a: -jnp.mean((a - 1.5) ** 2, -1)))
    return jit_update, batch


def test_update_runs_and_metrics_are_finite(jitted):
    jit_update, _ = jitted
    ls = learner.init_learner(jax.random.key(0), SPEC, CFG)
    batch = _batch(ls, CFG, jax.random.key(1))
    new, metrics = jit_update(ls, batch, jax.random.key(2))
    expected = {"policy_loss", "entropy", "approx_kl", "clip_fraction", "lr", "dynamics/mse", "dynamics/bce",
                "dynamics/kl", "mode_entropy", "value_loss/glide", "value_loss/push", "value_loss/sim2real",
                "mode_usage/0", "mode_usage/1", "mode_usage/2"}
    assert expected <= set(metrics)
    assert all(np.isfinite(float(v)) for v in metrics.values())
    np.testing.assert_allclose(new.lr, CFG.learning_rate)
    assert int(new.step) == 1
    np.testing.assert_allclose(sum(float(metrics[f"mode_usage/{i}"]) for i in range(3)), 1.0, rtol=1e-5)


def test_update_reduces_losses_on_a_fixed_batch(jitted):
    jit_update, _ = jitted
    ls = learner.init_learner(jax.random.key(0), SPEC, CFG)
    batch = _batch(ls, CFG, jax.random.key(1))
    first = None
    for i in range(10):
        ls, metrics = jit_update(ls, batch, jax.random.key(10 + i))
        first = first or metrics
    for name in ("dynamics/mse", "dynamics/bce", "value_loss/glide", "value_loss/push", "value_loss/sim2real"):
        assert metrics[name] < 0.9 * first[name], name


def test_update_improves_a_bandit(jitted):
    """One-step episodes, glide reward -mean((a - 1.5)^2): the Beta policy's mean moves to 1.5."""
    jit_update, batch_fn = jitted
    ls = learner.init_learner(jax.random.key(0), SPEC, CFG)
    key = jax.random.key(1)
    rewards = []
    for _ in range(25):
        key, kb, ku = jax.random.split(key, 3)
        batch = batch_fn(ls, kb)
        rewards.append(float(batch.reward[..., 0].mean()))
        ls, _ = jit_update(ls, batch, ku)
    assert np.mean(rewards[-3:]) > np.mean(rewards[:3]) + 0.5


@pytest.mark.parametrize("overrides", [dict(critic="single_transfer", policy="gaussian", actor_input="privileged",
                                            num_modes=1, lr_schedule="adaptive")])
def test_update_variants(overrides):
    cfg = dataclasses.replace(CFG, **overrides)
    ls = learner.init_learner(jax.random.key(0), SPEC, cfg)
    batch = _batch(ls, cfg, jax.random.key(1)).replace(mode=None)
    new, metrics = jax.jit(lambda ls, b, k: update(ls, b, k, cfg))(ls, batch, jax.random.key(2))
    assert "value_loss/single_transfer" in metrics and "value_loss/glide" not in metrics
    assert all(np.isfinite(float(v)) for v in metrics.values())
    assert cfg.lr_min <= float(new.lr) <= cfg.lr_max and float(new.lr) != cfg.learning_rate


def test_update_rejects_indivisible_batch():
    cfg = dataclasses.replace(CFG, num_minibatches=5)
    ls = learner.init_learner(jax.random.key(0), SPEC, cfg)
    with pytest.raises(ValueError, match="not divisible"):
        update(ls, _batch(ls, cfg, jax.random.key(1)), jax.random.key(2), cfg)


def test_flat_optimizer_gives_the_same_update(jitted):
    """``flat_optimizer``: the optimisers on raveled parameters make the same step."""
    jit_update, _ = jitted
    flat = dataclasses.replace(CFG, flat_optimizer=True)
    ls = learner.init_learner(jax.random.key(0), SPEC, CFG)
    ls_flat = learner.init_learner(jax.random.key(0), SPEC, flat)
    batch = _batch(ls, CFG, jax.random.key(1))
    new, _ = jit_update(ls, batch, jax.random.key(2))
    new_flat, _ = jax.jit(lambda s, b, k: update(s, b, k, flat))(ls_flat, batch, jax.random.key(2))
    jax.tree.map(lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6),
                 new.params.network, new_flat.params.network)


def test_mode_balance_turns_on_at_its_start_iteration(jitted):
    """``mode_balance_start``: before it the update is the one without the term, from it on
    the term moves the automaton."""
    jit_update, _ = jitted
    ls = learner.init_learner(jax.random.key(0), SPEC, CFG)
    batch = _batch(ls, CFG, jax.random.key(1))
    late = dataclasses.replace(CFG, mode_balance_coef=1.0, mode_balance_start=3)
    late_update = jax.jit(lambda s, b, k: update(s, b, k, late))
    plain, _ = jit_update(ls, batch, jax.random.key(2))
    before, m_before = late_update(ls, batch, jax.random.key(2))
    after, m_after = late_update(ls.replace(step=jnp.int32(3)), batch, jax.random.key(2))
    assert float(m_before["mode_balance_coef"]) == 0.0 and float(m_after["mode_balance_coef"]) == 1.0
    selector = lambda s: jax.tree.leaves(s.params.network["selector"])
    for a, b in zip(selector(plain), selector(before)):
        np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-7)
    assert any(not np.allclose(a, b, rtol=1e-4, atol=1e-6) for a, b in zip(selector(plain), selector(after)))

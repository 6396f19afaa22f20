"""The Sec. V-C baselines' learners: DreamWaQ's estimator (``actor_input="dreamwaq"``) and
PPO-curiosity's history actor with RND (``actor_input="history"``, ``curiosity_coef``)."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dhal_jax import learner
from dhal_jax.config_utils import ConfigError
from dhal_jax.envs.types import ObsSpec
from dhal_jax.models import curiosity
from dhal_jax.rollout import policy_extras
from dhal_jax.training.update import (Transition, add_curiosity, estimator_loss, ppo_loss, prepare_samples,
                                      update)

#: critic[3:5] is the "base velocity": a function of the history, so the estimator can learn it
SPEC = ObsSpec(history=20, frame=6, critic=7, dynamics=5, contacts=2, action=3, velocity_start=3, velocity_size=2)
T, N = 4, 32
DREAMWAQ = learner.small_config(actor_input="dreamwaq", policy="gaussian", num_epochs=2, num_minibatches=4,
                                dynamics_lr=3e-3, lr_schedule="fixed")
HISTORY = learner.small_config(actor_input="history", policy="gaussian", num_epochs=2, num_minibatches=4,
                               dynamics_lr=3e-3, lr_schedule="fixed")
CURIOSITY = dataclasses.replace(HISTORY, curiosity_coef=0.5)


def _obs(key, lead=(T, N)):
    k_hist, k_critic = jax.random.split(key)
    history = jax.random.normal(k_hist, lead + (SPEC.history, SPEC.frame))
    critic = jax.random.normal(k_critic, lead + (SPEC.critic,))
    velocity = jnp.mean(history[..., :2], axis=-2) * 3.0
    return {"actor": history, "critic": critic.at[..., 3:5].set(velocity)}


def _batch(ls, cfg, key, next_frames=None):
    k_obs, k_act, k_next = jax.random.split(key, 3)
    obs = _obs(k_obs)
    _, info = learner.act(ls.params, obs, k_act, cfg)
    if next_frames is None:
        next_frames = jnp.tanh(obs["actor"][..., -1, :SPEC.dynamics])
    contacts = (jax.random.uniform(k_next, (T, N, SPEC.contacts)) < 0.5).astype(jnp.float32)
    return Transition(
        obs=obs, action=info["raw_action"], log_prob=info["log_prob"] - 0.1, value=info["values"],
        reward=obs["critic"][..., :3], done=jnp.zeros((T, N)), truncation=jnp.zeros((T, N)),
        next_dynamics=jnp.concatenate([next_frames, contacts], -1), bootstrap_value=info["values"],
        last_value=info["values"][0], mode=info["mode"])


def _all_zero(tree) -> bool:
    return all(bool(jnp.all(x == 0.0)) for x in jax.tree.leaves(tree))


def _none_zero(tree) -> bool:
    return all(bool(jnp.any(x != 0.0)) for x in jax.tree.leaves(tree))


def _jit_update(cfg):
    return jax.jit(lambda ls, b, k: update(ls, b, k, cfg))


def test_dreamwaq_has_an_estimator_and_no_automaton():
    ls = learner.init_learner(jax.random.key(0), SPEC, DREAMWAQ)
    assert set(ls.params.network) == {"actor", "critics", "estimator"}
    assert set(ls.opt_state) == {"ppo", "dynamics"} and ls.curiosity is None
    obs = _obs(jax.random.key(1), (5,))
    action, info = learner.act(ls.params, obs, jax.random.key(2), DREAMWAQ)
    assert action.shape == (5, SPEC.action) and info["latent"].shape == (5, SPEC.velocity_size + DREAMWAQ.latent_dim)
    np.testing.assert_array_equal(info["mode"], 0)
    np.testing.assert_array_equal(info["mode_probs"], 1.0)
    v_hat, mu, _ = learner.apply_network(ls.params, DREAMWAQ, "estimate", obs["actor"])
    np.testing.assert_array_equal(info["latent"], jnp.concatenate([v_hat, mu], -1))


def test_dreamwaq_ppo_never_reaches_the_estimator_and_its_loss_only_the_estimator():
    ls = learner.init_learner(jax.random.key(0), SPEC, DREAMWAQ)
    batch = _batch(ls, DREAMWAQ, jax.random.key(1))
    samples = prepare_samples(ls.params, batch, DREAMWAQ)
    grads = jax.grad(ppo_loss, has_aux=True)(ls.params, samples, DREAMWAQ)[0].network
    assert _all_zero(grads["estimator"])
    assert _none_zero(grads["actor"]) and _none_zero(grads["critics"])
    assert "estimator" not in learner.ppo_groups(DREAMWAQ)
    grads = jax.grad(estimator_loss, has_aux=True)(ls.params, batch.obs["actor"], batch.obs["critic"],
                                                    batch.next_dynamics, jax.random.key(2), DREAMWAQ)[0].network
    assert _all_zero(grads["actor"]) and _all_zero(grads["critics"])
    assert _none_zero(grads["estimator"])


def test_dreamwaq_estimator_learns_the_velocity_on_a_fixed_batch():
    ls = learner.init_learner(jax.random.key(0), SPEC, DREAMWAQ)
    batch = _batch(ls, DREAMWAQ, jax.random.key(1))
    step = _jit_update(DREAMWAQ)
    first = None
    for i in range(10):
        ls, metrics = step(ls, batch, jax.random.key(10 + i))
        first = first or metrics
    assert all(np.isfinite(float(v)) for v in metrics.values())
    assert metrics["estimator/velocity_mse"] < 0.5 * first["estimator/velocity_mse"]
    assert metrics["estimator/recon_mse"] < first["estimator/recon_mse"]
    assert "dynamics/mse" not in metrics and "mode_usage/0" not in metrics


def test_history_actor_reads_the_history_only():
    ls = learner.init_learner(jax.random.key(0), SPEC, HISTORY)
    assert set(ls.params.network) == {"actor", "critics"} and set(ls.opt_state) == {"ppo"}
    obs = _obs(jax.random.key(1), (4,))
    a1, info = learner.act(ls.params, obs, jax.random.key(2), HISTORY, deterministic=True)
    assert info["latent"].shape == (4, 0)
    older = obs["actor"].at[:, 0].add(1.0)            # the oldest frame changes the action
    a2, _ = learner.act(ls.params, {**obs, "actor": older}, jax.random.key(2), HISTORY, deterministic=True)
    assert not np.allclose(a1, a2)
    a3, _ = learner.act(ls.params, {**obs, "critic": obs["critic"] + 1.0}, jax.random.key(2), HISTORY,
                        deterministic=True)
    np.testing.assert_array_equal(a1, a3)


@pytest.mark.parametrize("cfg", [DREAMWAQ, HISTORY], ids=["dreamwaq", "history"])
def test_rollout_extras_of_the_baselines(cfg):
    """What eval records: DreamWaQ's decoded next frame (no contact prediction), NaN for the
    history actor, and the actor's last hidden layer."""
    ls = learner.init_learner(jax.random.key(0), SPEC, cfg)
    obs = _obs(jax.random.key(1), (3,))
    extras = policy_extras(ls.params, cfg, obs, jnp.zeros((3,), jnp.int32))
    predicted = np.asarray(extras["predicted_dynamics"])
    assert predicted.shape == (3, SPEC.dynamics + SPEC.contacts)
    assert np.all(np.isnan(predicted[:, SPEC.dynamics:]))
    assert np.all(np.isfinite(predicted[:, :SPEC.dynamics])) == (cfg.actor_input == "dreamwaq")
    assert extras["hidden"].shape == (3, cfg.actor_hidden[-1])


def test_rnd_novelty_is_higher_for_frames_it_has_not_seen():
    ls = learner.init_learner(jax.random.key(0), SPEC, CURIOSITY)
    assert {"rnd_target", "rnd_predictor"} <= set(ls.params.network) and "curiosity" in ls.opt_state
    seen = jax.random.normal(jax.random.key(5), (T, N, SPEC.dynamics))
    novel = seen + 3.0
    batch = _batch(ls, CURIOSITY, jax.random.key(1), next_frames=seen)
    target_before = ls.params.network["rnd_target"]
    step = _jit_update(CURIOSITY)
    first = None
    for i in range(15):
        ls, metrics = step(ls, batch, jax.random.key(10 + i))
        first = first or metrics
    assert metrics["curiosity/predictor_loss"] < 0.5 * first["curiosity/predictor_loss"]
    jax.tree.map(np.testing.assert_array_equal, ls.params.network["rnd_target"], target_before)
    on_seen = learner.apply_network(ls.params, CURIOSITY, "novelty", seen)
    on_novel = learner.apply_network(ls.params, CURIOSITY, "novelty", novel)
    assert float(jnp.mean(on_novel)) > 3.0 * float(jnp.mean(on_seen))
    reward_seen = curiosity.intrinsic_reward(on_seen, ls.curiosity)
    reward_novel = curiosity.intrinsic_reward(on_novel, ls.curiosity)
    assert float(jnp.mean(reward_novel)) > 3.0 * float(jnp.mean(reward_seen)) > 0.0
    assert float(ls.curiosity.count) == 15 * T * N
    with_bonus, moments, _ = add_curiosity(ls.params, ls.curiosity, batch, CURIOSITY)
    added = with_bonus.reward - batch.reward
    np.testing.assert_array_equal(added[..., :2], 0.0)               # only the sim2real group
    assert bool(jnp.all(added[..., 2] > 0.0)) and float(moments.count) == 16 * T * N


def test_curiosity_coef_zero_adds_nothing_and_curiosity_enters_ppo_only_through_the_reward():
    """coef 0: no RND parameters, optimiser or moments (the update is the plain one). coef > 0:
    the PPO half of its update equals the plain update on the batch with the bonus added."""
    plain = learner.init_learner(jax.random.key(0), SPEC, HISTORY)
    curious = learner.init_learner(jax.random.key(0), SPEC, CURIOSITY)
    assert set(plain.params.network) == {"actor", "critics"} and set(plain.opt_state) == {"ppo"}
    assert plain.curiosity is None and dataclasses.replace(HISTORY, curiosity_coef=0.0) == HISTORY
    for group in ("actor", "critics"):
        jax.tree.map(np.testing.assert_array_equal, curious.params.network[group], plain.params.network[group])
    batch = _batch(plain, HISTORY, jax.random.key(1))
    with_bonus, _, _ = add_curiosity(curious.params, curious.curiosity, batch, CURIOSITY)
    key = jax.random.key(2)
    new_curious, m_curious = update(curious, batch, key, CURIOSITY)
    new_plain, m_plain = update(plain, with_bonus, key, HISTORY)
    new_without, _ = update(plain, batch, key, HISTORY)
    for group in ("actor", "critics"):
        jax.tree.map(np.testing.assert_array_equal, new_curious.params.network[group],
                     new_plain.params.network[group])
    for name in ("policy_loss", "value_loss/sim2real", "approx_kl"):
        assert float(m_curious[name]) == float(m_plain[name]), name
    assert not np.allclose(new_without.params.network["critics"]["Dense_0"]["kernel"],
                           new_plain.params.network["critics"]["Dense_0"]["kernel"])


def test_baseline_config_validation():
    with pytest.raises(ConfigError, match="actor_input.*dreamwaq, history"):
        learner.LearnerConfig(actor_input="estimator")
    with pytest.raises(ConfigError, match="curiosity_coef must be >= 0"):
        learner.LearnerConfig(curiosity_coef=-0.1)
    with pytest.raises(ValueError, match="velocity target critic\\[6:8\\]"):
        learner.init_learner(jax.random.key(0), dataclasses.replace(SPEC, velocity_start=6), DREAMWAQ)
    # no automaton, no encoder: a history too short for its convolutions is fine
    learner.init_learner(jax.random.key(0), dataclasses.replace(SPEC, history=4), HISTORY)

"""Gradient routing (paper appendix C): PPO never reaches the automaton; the dynamics loss never
reaches actor or critics."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dhal_jax import learner
from dhal_jax.envs.types import ObsSpec
from dhal_jax.training.update import Transition, dynamics_loss, ppo_loss, prepare_samples, update

SPEC = ObsSpec(history=20, frame=6, critic=7, dynamics=5, contacts=2, action=3)
CFG = learner.small_config()


def _all_zero(tree) -> bool:
    return all(bool(jnp.all(x == 0.0)) for x in jax.tree.leaves(tree))


def _none_zero(tree) -> bool:
    return all(bool(jnp.any(x != 0.0)) for x in jax.tree.leaves(tree))


@pytest.fixture(scope="module")
def setup():
    ls = learner.init_learner(jax.random.key(0), SPEC, CFG)
    keys = jax.random.split(jax.random.key(1), 8)
    t, n = 4, 8
    obs = {"actor": jax.random.normal(keys[0], (t, n, SPEC.history, SPEC.frame)),
           "critic": jax.random.normal(keys[1], (t, n, SPEC.critic))}
    _, info = learner.act(ls.params, obs, keys[2], CFG)
    contacts = (jax.random.uniform(keys[3], (t, n, SPEC.contacts)) < 0.5).astype(jnp.float32)
    batch = Transition(
        obs=obs, action=info["raw_action"], log_prob=info["log_prob"] - 0.1, value=info["values"],
        reward=jax.random.normal(keys[4], (t, n, 3)), done=jnp.zeros((t, n)), truncation=jnp.zeros((t, n)),
        next_dynamics=jnp.concatenate([jax.random.normal(keys[5], (t, n, SPEC.dynamics)), contacts], -1),
        bootstrap_value=info["values"], last_value=info["values"][0], mode=info["mode"])
    return ls, batch, obs


def test_ppo_loss_never_reaches_mode_selector(setup):
    ls, batch, _ = setup
    samples = prepare_samples(ls.params, batch, CFG)
    grads, _ = jax.grad(ppo_loss, has_aux=True)(ls.params, samples, CFG)
    g = grads.network
    assert _all_zero(g["selector"])
    assert _all_zero(g["decoders"])
    assert _none_zero(g["actor"]) and _none_zero(g["critics"])
    assert _none_zero(g["encoders"]["mu"])        # PPO reaches the encoders through mu


def test_rollout_log_prob_never_reaches_mode_selector(setup):
    ls, _, obs = setup

    def logp(params):
        _, info = learner.act(params, obs, jax.random.key(5), CFG)
        return jnp.sum(info["log_prob"])

    g = jax.grad(logp)(ls.params).network
    assert _all_zero(g["selector"])
    assert _none_zero(g["encoders"]["mu"])


def test_dynamics_loss_never_reaches_actor_or_critics(setup):
    ls, batch, obs = setup
    grads, _ = jax.grad(dynamics_loss, has_aux=True)(
        ls.params, obs["actor"], batch.next_dynamics, jax.random.key(3), CFG)
    g = grads.network
    assert _all_zero(g["actor"])
    assert _all_zero(g["critics"])
    assert _none_zero(g["selector"]) and _none_zero(g["decoders"]) and _none_zero(g["encoders"])


def test_update_moves_selector_only_through_dynamics(setup):
    """With the dynamics learning rate ~0, an update leaves the automaton (almost) as it was."""
    ls, batch, _ = setup
    cfg = learner.small_config(dynamics_lr=1e-30, num_epochs=1, num_minibatches=2)
    new, _ = update(ls, batch, jax.random.key(4), cfg)
    for old, upd in zip(jax.tree.leaves(ls.params.network["selector"]),
                        jax.tree.leaves(new.params.network["selector"])):
        np.testing.assert_allclose(upd, old, atol=1e-20)
    assert not np.allclose(new.params.network["actor"]["MLP_0"]["Dense_0"]["kernel"],
                           ls.params.network["actor"]["MLP_0"]["Dense_0"]["kernel"])


def test_bfloat16_compute_is_mixed_precision(setup):
    """compute_dtype=bfloat16: same parameters (float32), float32 outputs close to the float32
    networks', the gradient routing unchanged, and an update that stays finite and float32."""
    ls, batch, obs = setup
    cfg16 = learner.small_config(compute_dtype="bfloat16", num_epochs=1, num_minibatches=2)
    a32, i32 = learner.act(ls.params, obs, jax.random.key(6), CFG, deterministic=True)
    a16, i16 = learner.act(ls.params, obs, jax.random.key(6), cfg16, deterministic=True)
    assert a16.dtype == i16["values"].dtype == i16["latent"].dtype == jnp.float32
    np.testing.assert_allclose(a16, a32, atol=0.05)
    np.testing.assert_allclose(i16["latent"], i32["latent"], atol=0.05, rtol=0.05)
    np.testing.assert_allclose(i16["values"], i32["values"], atol=0.05, rtol=0.05)
    assert not np.array_equal(a16, a32)                 # it did compute in bfloat16
    samples = prepare_samples(ls.params, batch, cfg16)
    grads, _ = jax.grad(ppo_loss, has_aux=True)(ls.params, samples, cfg16)
    assert _all_zero(grads.network["selector"]) and _none_zero(grads.network["actor"])
    new, metrics = update(ls, batch, jax.random.key(4), cfg16)
    assert all(x.dtype == jnp.float32 for x in jax.tree.leaves(new.params.network))
    assert all(np.isfinite(v) for v in jax.tree.leaves(metrics))


def test_compute_dtype_is_validated():
    with pytest.raises(ValueError, match="compute_dtype"):
        learner.small_config(compute_dtype="float16")

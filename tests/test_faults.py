"""Physics faults cost nothing: the faulty env alone is reset and counted, and its step is in
no loss (toy env and the learner; the skateboard's fault detection is in test_env.py).

A fault is injected by setting an env's state non-finite before a step. The update on that
batch must not change when every field of the faulty sample is replaced by garbage (only
its ``value``, the critic at the state before the fault, is read by the GAE of the steps
before it), and a weight-0 sample must count as if it were not in the minibatch.
"""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dhal_jax.config import build_config
from dhal_jax.ppo.gae import gae
from dhal_jax.training import step as S
from dhal_jax.training.update import ppo_loss, prepare_samples, update

FAULTY_ENV = 2


@pytest.fixture(scope="module")
def setup():
    cfg = build_config("toy", {"num_envs": "8", "num_steps": "6", "learner.num_minibatches": "2"})
    trainer = S.get_trainer(cfg)
    ts = trainer.init_state(cfg.seed)
    collect = jax.jit(lambda t, k: S.collect(t, k, trainer.env, cfg))
    clean = collect(ts, ts.key)
    phys = ts.env_state.pipeline_state
    faulty = ts.replace(env_state=ts.env_state.replace(
        pipeline_state=phys.replace(v=phys.v.at[FAULTY_ENV].set(jnp.nan))))
    return cfg, ts, clean, collect(faulty, ts.key)


def test_the_faulty_env_alone_is_reset_counted_and_weighted_zero(setup):
    cfg, ts, (clean_carry, clean_batch, clean_metrics), (carry, batch, metrics) = setup
    assert float(clean_metrics["physics_fault"]) == 0.0
    assert float(metrics["physics_fault"]) == 1.0
    weight = np.asarray(batch.weight)
    expected = np.ones((cfg.num_steps, cfg.num_envs))
    expected[0, FAULTY_ENV] = 0.0
    np.testing.assert_array_equal(weight, expected)
    assert float(batch.done[0, FAULTY_ENV]) == 1.0 and float(batch.truncation[0, FAULTY_ENV]) == 0.0
    assert np.all(np.asarray(batch.reward[0, FAULTY_ENV]) == 0.0)
    # reset at the first step, then stepped on: a fresh episode's clock
    assert int(carry[0].pipeline_state.t[FAULTY_ENV]) == cfg.num_steps - 1
    others = np.arange(cfg.num_envs) != FAULTY_ENV
    for a, b in zip(jax.tree.leaves(carry[0].pipeline_state), jax.tree.leaves(clean_carry[0].pipeline_state)):
        np.testing.assert_array_equal(np.asarray(a)[others], np.asarray(b)[others])
    for a, b in zip(jax.tree.leaves(batch.obs), jax.tree.leaves(clean_batch.obs)):
        np.testing.assert_array_equal(np.asarray(a)[:, others], np.asarray(b)[:, others])
    assert all(np.isfinite(float(v)) for v in metrics.values())


def _garbage(batch, t: int, n: int):
    """``batch`` with every per-sample field of step (t, n) but ``value`` and ``weight`` ruined."""
    def ruin(x):
        bad = jnp.nan if jnp.issubdtype(x.dtype, jnp.floating) else 7
        return x.at[t, n].set(bad)
    keep = {"value", "weight", "last_value"}
    return batch.replace(**{name: jax.tree.map(ruin, getattr(batch, name))
                            for name in batch.__dataclass_fields__ if name not in keep})


def test_update_ignores_the_faulty_sample(setup):
    cfg, ts, _, (_, batch, _) = setup
    run = jax.jit(functools.partial(update, cfg=cfg.learner))
    key = jax.random.PRNGKey(3)
    ls, metrics = run(ts.learner, batch, key)
    ls_garbage, metrics_garbage = run(ts.learner, _garbage(batch, 0, FAULTY_ENV), key)
    for a, b in zip(jax.tree.leaves(ls), jax.tree.leaves(ls_garbage)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert {k: float(v) for k, v in metrics.items()} == {k: float(v) for k, v in metrics_garbage.items()}
    assert all(np.isfinite(float(v)) for v in metrics.values())
    # the weight matters: the same garbage with weight 1 poisons the update
    loud = _garbage(batch.replace(weight=jnp.ones_like(batch.weight)), 0, FAULTY_ENV)
    _, metrics_loud = run(ts.learner, loud, key)
    assert not np.isfinite(float(metrics_loud["policy_loss"]))


def test_a_zero_weight_sample_counts_as_removed(setup):
    """PPO loss and gradient of a minibatch with a weight-0 sample = those without it."""
    cfg, ts, _, (_, batch, _) = setup
    lcfg = cfg.learner
    samples = prepare_samples(ts.learner.params, batch.replace(weight=None), lcfg)
    m = samples.weight.shape[0]
    masked = samples.replace(weight=samples.weight.at[5].set(0.0))
    removed = jax.tree.map(lambda x: jnp.delete(x, 5, axis=0), samples)
    grad = jax.jit(jax.grad(ppo_loss, has_aux=True), static_argnums=2)
    g_masked, m_masked = grad(ts.learner.params, masked, lcfg)
    g_removed, m_removed = grad(ts.learner.params, removed, lcfg)
    assert removed.weight.shape == (m - 1,)
    jax.tree.map(lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-7),
                 g_masked.network, g_removed.network)
    for k, v in m_masked.items():
        np.testing.assert_allclose(v, m_removed[k], rtol=1e-5, atol=1e-7, err_msg=k)


def test_gae_bootstraps_the_steps_before_a_fault_from_its_start_state():
    """A weight-0 step at t: A_t = 0 and steps < t see the episode cut at t, with V_t."""
    rng = np.random.default_rng(0)
    t_len, t_fault = 7, 4
    reward, value = rng.normal(size=(t_len, 1, 2)), rng.normal(size=(t_len, 1, 2))
    done, trunc = np.zeros((t_len, 1)), np.zeros((t_len, 1))
    done[t_fault] = 1.0
    boot, last = rng.normal(size=(t_len, 1, 2)), rng.normal(size=(1, 2))
    weight = np.ones((t_len, 1))
    weight[t_fault] = 0.0
    adv, ret = gae(*map(jnp.asarray, (reward, value, done, trunc, boot, last)), 0.99, 0.9, jnp.asarray(weight))
    np.testing.assert_array_equal(np.asarray(adv[t_fault]), 0.0)
    np.testing.assert_allclose(ret[t_fault], value[t_fault], rtol=1e-6)
    cut, _ = gae(*map(jnp.asarray, (reward[:t_fault], value[:t_fault], done[:t_fault], trunc[:t_fault],
                                    boot[:t_fault], value[t_fault])), 0.99, 0.9)
    np.testing.assert_allclose(adv[:t_fault], cut, rtol=1e-6)
    # the faulty step's own reward, done and bootstrap value are not read
    reward[t_fault], done[t_fault], boot[t_fault] = np.nan, 0.0, np.nan
    again, _ = gae(*map(jnp.asarray, (reward, value, done, trunc, boot, last)), 0.99, 0.9, jnp.asarray(weight))
    np.testing.assert_array_equal(np.asarray(again), np.asarray(adv))

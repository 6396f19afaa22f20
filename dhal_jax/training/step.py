"""The pure training step: rollout, GAE, PPO + dynamics update, ``chunk`` iterations in one scan.

The iteration (Fig. 3): ``num_steps`` of ``learner.act`` + vmapped ``env.step`` in a
``lax.scan`` (``rollout``, ``collect``), then ``training.update.update`` (per-critic GAE,
PPO epochs, dynamics loss; ``learn``); ``train_chunk`` scans ``length`` iterations. On
several devices the two halves run in their own ``parallel.Placement.map`` inside the one
jitted chunk; on one device it is a plain jit. A step whose physics faulted (metric
``physics_fault``) enters the batch with weight 0. All randomness comes from
``TrainState.key``: per env and step keys are ``fold_in``s of a global env index, so results
do not depend on how envs are split over devices. ``Trainer`` holds the jitted chunks of one
config (``parallel.Placement``); ``get_trainer`` shares them between configs that differ
only in iterations/chunk/logging fields or the seed.
"""

import dataclasses
import functools
import time
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from dhal_jax import learner as learner_lib
from dhal_jax import parallel
from dhal_jax.config import TrainConfig, make_env
from dhal_jax.envs.batching import vmap_envs
from dhal_jax.envs.types import State
from dhal_jax.io.checkpoints import CheckpointError, load_policy
from dhal_jax.io.metrics import GROUPS
from dhal_jax.training.update import Transition, update


@struct.dataclass
class TrainState:
    learner: Any            # LearnerState
    env_state: State        # batched (num_envs, ...)
    key: jax.Array
    iteration: jax.Array    # int32, iterations done
    env_ids: jax.Array      # (num_envs,) int32 global env index (per-env keys)
    episode_return: jax.Array  # (num_envs, 3) running return per reward group
    episode_length: jax.Array  # (num_envs,) running episode length


def env_keys(key, env_ids):
    """One key per env, independent of how envs are split over devices."""
    return jax.vmap(jax.random.fold_in, in_axes=(None, 0))(key, env_ids)


def _strong(x):
    """Drop weak types so the first jitted call's output matches its input (one compile)."""
    return jnp.asarray(x, dtype=x.dtype)


def reset_env_batch(cfg: TrainConfig, env, key):
    """All ``cfg.num_envs`` envs started from ``key`` (one key per global env index), each
    at a random step of its first episode (``env.start``), so the batch is not in lockstep."""
    env_ids = jnp.arange(cfg.num_envs, dtype=jnp.int32)
    return jax.jit(lambda keys: vmap_envs(env.start, keys))(env_keys(key, env_ids))


def init_train_state(cfg: TrainConfig, env) -> TrainState:
    """Fresh learner and env batch from ``cfg.seed`` (on the default device)."""
    k_learner, k_reset, k_train = jax.random.split(jax.random.PRNGKey(cfg.seed), 3)
    ls = learner_lib.init_learner(k_learner, env.obs_spec, cfg.learner)
    env_ids = jnp.arange(cfg.num_envs, dtype=jnp.int32)
    env_state = reset_env_batch(cfg, env, k_reset)
    ts = TrainState(learner=ls, env_state=env_state, key=k_train, iteration=jnp.int32(0),
                    env_ids=env_ids, episode_return=jnp.zeros((cfg.num_envs, len(GROUPS)), jnp.float32),
                    episode_length=jnp.copy(env_state.metrics["episode_length"]))
    return jax.tree.map(_strong, ts)


def _leaf_shapes(tree) -> dict:
    return {jax.tree_util.keystr(k): v.shape for k, v in jax.tree_util.tree_leaves_with_path(tree)}


def warm_start_params(path, fresh: learner_lib.Params) -> learner_lib.Params:
    """The policy parameters saved under ``path``, checked against the ``fresh`` ones (same
    observation sizes, same network layout); CheckpointError naming the first difference."""
    saved = load_policy(path).params
    if saved.obs_spec != fresh.obs_spec:
        raise CheckpointError(f"init_from={path}: its policy was built for {saved.obs_spec}, "
                              f"this env has {fresh.obs_spec}")
    want, have = _leaf_shapes(fresh.network), _leaf_shapes(saved.network)
    if want != have:
        name = next(k for k in sorted(set(want) | set(have)) if want.get(k) != have.get(k))
        raise CheckpointError(f"init_from={path}: network parameter {name} is {have.get(name)} there, "
                              f"{want.get(name)} in this config")
    network = jax.tree.map(lambda x: jnp.asarray(x, jnp.float32), saved.network)
    return fresh.replace(network=network)


def _stack_groups(d: dict):
    return jnp.stack([d[g] for g in GROUPS], axis=-1)


def is_count_metric(key: str) -> bool:
    """Env metrics logged as counts per iteration (summed over envs and steps), not means."""
    return key in ("physics_fault", "contacts_at_limit") or key.startswith("termination/")


def rollout_step(params, k_roll, env_ids, env, lcfg, carry, t):
    """One control step of all (local) envs: act, step, episode bookkeeping."""
    env_state, ep_ret, ep_len = carry
    keys = env_keys(jax.random.fold_in(k_roll, t), env_ids)
    obs = {"actor": env_state.obs["actor"], "critic": env_state.obs["critic"]}
    with jax.named_scope("act"):
        action, info = jax.vmap(learner_lib.act, in_axes=(None, 0, 0, None))(params, obs, keys, lcfg)
    with jax.named_scope("env_step"):
        nxt = vmap_envs(env.step, env_state, action)
    reward = _stack_groups(nxt.reward)
    done = nxt.done
    ep_ret = ep_ret + reward
    ep_len = ep_len + 1.0
    metrics = {f"reward/{g}": jnp.mean(nxt.reward[g]) for g in GROUPS}
    counted = {k for k in nxt.metrics if is_count_metric(k)}
    metrics.update({k: jnp.mean(v) for k, v in nxt.metrics.items() if k not in counted | {"episode_length"}})
    sums = {k: jnp.sum(nxt.metrics[k]) for k in sorted(counted)}
    sums.update({"episode/count": jnp.sum(done), "episode/length_sum": jnp.sum(ep_len * done)})
    sums.update({f"episode/return_{g}_sum": jnp.sum(ep_ret[:, i] * done) for i, g in enumerate(GROUPS)})
    out = dict(obs=obs, action=info["raw_action"], mode=info["mode"], log_prob=info["log_prob"],
               value=info["values"],
               reward=reward, done=done, truncation=nxt.info["truncation"],
               next_dynamics=nxt.obs["dynamics"], terminal_critic=nxt.info["terminal_critic"],
               weight=1.0 - nxt.metrics["physics_fault"])
    ep_ret = ep_ret * (1.0 - done)[:, None]
    ep_len = ep_len * (1.0 - done)
    return (nxt, ep_ret, ep_len), (out, metrics, sums)


def rollout(ts: TrainState, key, env, cfg: TrainConfig):
    """``num_steps`` steps of all local envs; returns the new carry, step outputs, metrics."""
    step = functools.partial(rollout_step, ts.learner.params, key, ts.env_ids, env, cfg.learner)
    carry = (ts.env_state, ts.episode_return, ts.episode_length)
    carry, (out, metrics, sums) = jax.lax.scan(step, carry, jnp.arange(cfg.num_steps))
    metrics = {k: jnp.mean(v) for k, v in metrics.items()}
    sums = {k: jnp.sum(v) for k, v in sums.items()}
    return carry, out, metrics, sums


def _reduce(metrics: dict, sums: dict, axis_name):
    """Means averaged and sums added over devices (identity on one device)."""
    if axis_name is not None:
        metrics, sums = jax.lax.pmean(metrics, axis_name), jax.lax.psum(sums, axis_name)
    return {**metrics, **sums}


def collect(ts: TrainState, key, env, cfg: TrainConfig, axis_name=None):
    """The rollout of the local envs as the update's ``Transition`` (a physics fault's step
    has weight 0, ``envs.skateboard``); returns ``((env_state, episode_return,
    episode_length), batch, metrics)``, the metrics reduced over ``axis_name``."""
    carry, out, metrics, sums = rollout(ts, key, env, cfg)
    params, lcfg = ts.learner.params, cfg.learner
    batch = Transition(
        obs=out["obs"], action=out["action"], log_prob=out["log_prob"], value=out["value"],
        reward=out["reward"], done=out["done"], truncation=out["truncation"],
        next_dynamics=out["next_dynamics"], mode=out["mode"], weight=out["weight"],
        bootstrap_value=learner_lib.values(params, out["terminal_critic"], lcfg),
        last_value=learner_lib.values(params, carry[0].obs["critic"], lcfg))
    return carry, batch, _reduce(metrics, sums, axis_name)


def learn(ls, batch: Transition, key, cfg: TrainConfig, axis_name=None):
    """``training.update.update`` of the learner on ``batch``; metrics as ``learner/<name>``."""
    ls, metrics = update(ls, batch, key, cfg.learner, axis_name=axis_name)
    return ls, {f"learner/{k}": v for k, v in metrics.items()}


#: ``Transition`` specs of a rollout split over devices along its env axis.
BATCH_SPECS = Transition(**{f.name: parallel.TIME_ENV for f in dataclasses.fields(Transition)}).replace(
    last_value=parallel.ENV)
CARRY_SPECS = (parallel.ENV,) * 3


def _mapped_collect(placement, ts, env, cfg):
    """``collect`` per device; MJX cannot be traced with vma checks (``parallel``)."""
    rep = parallel.REPLICATED
    return placement.map(functools.partial(collect, env=env, cfg=cfg), (parallel.state_specs(ts), rep),
                         (CARRY_SPECS, BATCH_SPECS, rep), check_vma=False)


def train_iteration(ts: TrainState, env, cfg: TrainConfig, placement=None):
    """One PPO iteration: ``collect`` (the rollout), then ``learn`` (GAE + epochs + dynamics
    loss); on several devices (``placement``, default one) each in its own ``Placement.map``
    (``parallel`` module docstring)."""
    placement = placement or parallel.Placement()
    key, k_roll, k_update = jax.random.split(ts.key, 3)
    (env_state, ep_ret, ep_len), batch, metrics = _mapped_collect(placement, ts, env, cfg)(ts, k_roll)
    rep = parallel.REPLICATED
    learn_fn = placement.map(functools.partial(learn, cfg=cfg), (rep, BATCH_SPECS, rep), (rep, rep))
    ls, lmetrics = learn_fn(ts.learner, batch, k_update)
    ts = ts.replace(learner=ls, env_state=env_state, key=key, iteration=ts.iteration + 1,
                    episode_return=ep_ret, episode_length=ep_len)
    return ts, {**metrics, **lmetrics}


def train_chunk(ts: TrainState, env, cfg: TrainConfig, length: int, placement=None):
    """``length`` iterations in one ``lax.scan``; metrics stacked per iteration."""
    body = functools.partial(_scan_iteration, env, cfg, placement)
    out, metrics = jax.lax.scan(body, ts, None, length=length)
    # strong dtypes out as in, so the next call hits the compile cache
    return jax.tree.map(lambda new, old: jnp.asarray(new, old.dtype), out, ts), metrics


def _scan_iteration(env, cfg, placement, ts, _):
    return train_iteration(ts, env, cfg, placement)


class Trainer:
    """Jitted chunk functions (cached per length) and state placement for one config."""

    def __init__(self, cfg: TrainConfig):
        self.cfg = cfg
        self.env = make_env(cfg)
        self.placement = parallel.Placement(cfg.devices)
        self._chunks = {}
        self.compiled = set()       # chunk lengths compiled ahead of time
        self._rollouts = None

    def init_state(self, seed: int) -> TrainState:
        cfg = dataclasses.replace(self.cfg, seed=seed)
        ts = init_train_state(cfg, self.env)
        if cfg.init_from:
            params = warm_start_params(cfg.init_from, ts.learner.params)
            ts = ts.replace(learner=ts.learner.replace(params=params))
        return self.placement.put(ts)

    def with_fresh_envs(self, ts: TrainState) -> TrainState:
        """``ts`` with every env reset and the episode statistics cleared (resuming from a
        checkpoint saved with ``checkpoint_env_state=False``)."""
        key = jax.random.fold_in(ts.key, ts.iteration)
        env_state = reset_env_batch(self.cfg, self.env, key)
        fresh = ts.replace(env_state=env_state, episode_return=jnp.zeros_like(ts.episode_return),
                           episode_length=jnp.copy(env_state.metrics["episode_length"]))
        return self.placement.put(jax.tree.map(_strong, fresh))

    def abstract_state(self) -> TrainState:
        shapes = jax.eval_shape(functools.partial(init_train_state, self.cfg, self.env))
        return self.placement.abstract(shapes)

    def _chunk_fn(self, ts: TrainState, length: int):
        if length not in self._chunks:
            fn = functools.partial(train_chunk, env=self.env, cfg=self.cfg, length=length,
                                   placement=self.placement)
            self._chunks[length] = self.placement.jit(fn, ts)
        return self._chunks[length]

    def chunk(self, ts: TrainState, length: int):
        """``length`` iterations from ``ts`` (donated): ``(new state, stacked metrics)``."""
        return self._chunk_fn(ts, length)(ts)

    def compile_chunk(self, ts: TrainState, length: int) -> float:
        """Compile the ``length``-iteration chunk ahead of time; returns seconds."""
        if length in self.compiled:
            return 0.0
        start = time.perf_counter()
        self._chunks[length] = self._chunk_fn(ts, length).lower(ts).compile()
        self.compiled.add(length)
        return time.perf_counter() - start

    def chunk_hlo(self, length: int) -> str:
        """Optimised HLO text of the compiled ``length``-iteration chunk (``bench profile``)."""
        if length not in self.compiled:
            raise ValueError(f"no compiled {length}-iteration chunk: call compile_chunk first")
        return self._chunks[length].as_text()

    def _rollout_fn(self, ts: TrainState):
        if self._rollouts is None:
            fn = functools.partial(_rollout_only, env=self.env, cfg=self.cfg, placement=self.placement)
            self._rollouts = self.placement.jit(fn, ts, donate=False)
        return self._rollouts

    def rollout_only(self, ts: TrainState):
        """One rollout without the update (``bench train``'s raw env-step rate); returns
        ``(state, metrics)``; ``ts`` is not donated."""
        return self._rollout_fn(ts)(ts)

    def compile_rollout(self, ts: TrainState) -> float:
        """Compile ``rollout_only`` ahead of time; returns seconds."""
        start = time.perf_counter()
        self._rollouts = self._rollout_fn(ts).lower(ts).compile()
        return time.perf_counter() - start


def _rollout_only(ts, env, cfg, placement):
    (env_state, ep_ret, ep_len), _, metrics = _mapped_collect(placement, ts, env, cfg)(ts, ts.key)
    return ts.replace(env_state=env_state, episode_return=ep_ret, episode_length=ep_len), metrics


@functools.lru_cache(maxsize=4)
def _trainer_for(core: TrainConfig) -> Trainer:
    return Trainer(core)


def get_trainer(cfg: TrainConfig) -> Trainer:
    """A ``Trainer`` shared by configs that differ only in iterations/chunk/logging fields
    or the seed (so tests and resumed runs reuse compiled functions)."""
    core = dataclasses.replace(cfg, iterations=0, chunk=1, checkpoint_every=1,
                               keep_checkpoints=1, tensorboard=False, seed=0)
    return _trainer_for(core)

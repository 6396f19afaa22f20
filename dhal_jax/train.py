"""DHAL training: one pure function per PPO iteration, ``chunk`` of them per ``jit``.

Usage::

    python -m dhal_jax.train --preset paper                      # 4096 envs x 24 steps, MJX
    python -m dhal_jax.train --preset smoke iterations=4 env.randomize=false num_envs=8
    python -m dhal_jax.train --preset toy learner.num_modes=1 --out runs/toy-test
    python -m dhal_jax.train --resume runs/paper-20261213-201500 iterations=6000
    python -m dhal_jax.train --preset paper --devices 8          # data-parallel (parallel.py)
    python -m dhal_jax.train --preset paper num_envs=8192 --print-config   # resolved config only

``key=value`` overrides address ``TrainConfig`` fields; dotted keys reach the nested env and
learner configs (``env.scene=slope``, ``learner.num_modes=3``). ``--out DIR`` (default
``runs/<preset>-<UTC timestamp>``) must not exist; ``--resume DIR`` continues a run from its
latest checkpoint with its saved config, where only iterations/chunk/checkpointing/logging
fields (``RESUMABLE``) and ``--devices`` may change. Bad input prints one ``error: ...`` line
and exits with status 2; a non-finite loss or reward stops the run (status 1) naming the
iteration, keeping the last good checkpoint. Ctrl-C (SIGINT) stops gracefully: the running
chunk finishes and is checkpointed (status 130); a second Ctrl-C aborts at once, keeping the
last periodic checkpoint.

A run directory holds ``config.json`` (resolved config), ``checkpoints/<iteration>/``
(orbax, see ``io/checkpoints.py``), ``metrics.jsonl`` (one record per iteration) and
``tb/`` (TensorBoard). Record keys: ``iteration`` (0-based), ``env_steps`` (total after it),
``env_steps_per_s`` and ``seconds`` (host-side, per chunk), ``reward/<group>`` and
``reward/total`` (mean per env step), every env metric (``glide/<term>``, ``push/<term>``,
``sim2real/<term>``, ``phase``, indicators; mean per step), ``nan_reset`` (env resets after
NaN in the iteration), ``termination/<cause>`` (episodes failed by ``trunk_tilt``,
``board_tilt`` or ``yaw_diff`` in the iteration; one failure can have several causes),
``learner/<name>`` (from ``learner.update``: ``policy_loss``,
``value_loss/<critic>``, ``entropy``, ``approx_kl``, ``clip_fraction``, ``lr``,
``dynamics/{mse,bce,kl}``, ``mode_entropy``, ``mode_usage/<k>``),
``episode/count`` and, when episodes ended in the iteration, ``episode/return_<group>``,
``episode/return`` and ``episode/length`` (means over those episodes). Each env enters its
first episode at a random step (``env.start``, as the reference's ``init_at_random_ep_len``),
so that episode's length counts the skipped steps but its return only what the run earned.

The iteration (Fig. 3): ``num_steps`` of ``learner.act`` + vmapped ``env.step`` in a
``lax.scan``, then ``learner.update`` (per-critic GAE, PPO epochs, dynamics loss). All
randomness comes from ``TrainState.key``: per env and step keys are ``fold_in``s of a global
env index, so results do not depend on how envs are split over devices.
"""

import argparse
import dataclasses
import functools
import json
import math
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any, Optional

import jax
import jax.numpy as jnp
from flax import struct

from dhal_jax import learner as learner_lib
from dhal_jax import parallel
from dhal_jax.config_utils import ConfigError, OneLineParser, check, fields_dict, parse_value, replace_checked, to_dict
from dhal_jax.envs.batching import vmap_envs
from dhal_jax.envs.types import State
from dhal_jax.io.checkpoints import CheckpointError, Checkpointer, load_policy
from dhal_jax.io.metrics import GROUPS, MetricsLogger, RateMeter, progress_line
from dhal_jax.runtime import configure_process

#: Fields that may change when resuming a run (everything else must match the checkpoint).
RESUMABLE = ("iterations", "chunk", "checkpoint_every", "keep_checkpoints", "tensorboard", "devices",
             "checkpoint_env_state")


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    preset: str = "toy"
    env_name: str = "toy_hybrid"
    num_envs: int = 16              # total over all devices
    num_steps: int = 16             # rollout steps per iteration (paper: 24)
    iterations: int = 20
    chunk: int = 5                  # iterations per jitted scan (host logs between chunks)
    checkpoint_every: int = 10      # iterations; also at the end
    keep_checkpoints: int = 3
    # False: checkpoints hold zeros for the env batch (~37 kB per skateboard env otherwise),
    # so a run packs small enough to move between machines; resuming then restarts every
    # env from a fresh reset (learner, key and iteration exact; the env batch is not).
    checkpoint_env_state: bool = True
    # Warm start: a run or checkpoint dir whose policy parameters (networks of the same
    # architecture, for the same observations) replace the fresh ones; optimiser states,
    # learning rate and iteration start fresh. "" = random initialisation.
    init_from: str = ""
    seed: int = 0
    devices: int = 1                # data-parallel devices (the CLI defaults to all local ones)
    tensorboard: bool = True
    env: Any = None                 # the env's config (EnvConfig, or ToyConfig for toy envs)
    learner: Any = None             # LearnerConfig

    def __post_init__(self):
        check(self.num_envs > 0, f"num_envs must be > 0, got {self.num_envs}")
        check(self.num_steps > 0, f"num_steps must be > 0, got {self.num_steps}")
        check(self.iterations >= 0, f"iterations must be >= 0, got {self.iterations}")
        check(self.chunk >= 1, f"chunk must be >= 1, got {self.chunk}")
        check(self.checkpoint_every >= 1, f"checkpoint_every must be >= 1, got {self.checkpoint_every}")
        check(self.keep_checkpoints >= 1, f"keep_checkpoints must be >= 1, got {self.keep_checkpoints}")
        check(self.devices >= 1, f"devices must be >= 1, got {self.devices}")
        check(self.num_envs % self.devices == 0,
              f"num_envs ({self.num_envs}) must be divisible by devices ({self.devices})")

    @property
    def steps_per_iteration(self) -> int:
        return self.num_envs * self.num_steps


#: Presets: TrainConfig fields plus ``env`` / ``learner`` override dicts.
PRESETS = {
    # Paper Sec. IV / appendix: 4096 envs x 24 steps, the paper's learner settings.
    "paper": dict(env_name="skateboard", num_envs=4096, num_steps=24, iterations=5000,
                  chunk=10, checkpoint_every=50, env={}, learner={}),
    # The recipe (docs/training.md): the paper's method with the named departures that make
    # one from-scratch run ride - the four push-stance terms (Sec. III-C asks for the stance,
    # the paper's table has no term for it), the automaton's mode-balance term, a wide batch
    # of the same 98,304 steps per iteration, bfloat16 networks, 4 line-search iterations.
    "recipe": dict(env_name="skateboard", num_envs=8192, num_steps=12, iterations=2500,
                   chunk=10, checkpoint_every=50,
                   env={"solver_ls_iterations": 4,
                        "rewards": {"push_feet_ground": 1.0, "push_stance": 1.0,
                                    "push_feet_distance": 1.8, "push_joint_pos": 1.2}},
                   learner={"mode_balance_coef": 0.1, "compute_dtype": "bfloat16"}),
    # Runs the real MJX world end to end on a 2-core CPU in a few minutes.
    "smoke": dict(env_name="skateboard", num_envs=8, num_steps=24, iterations=6, chunk=2,
                  checkpoint_every=4, env={}, learner={"num_minibatches": 2, "num_epochs": 2}),
    # The toy hybrid system with a small learner (fast tests).
    "toy": dict(env_name="toy_hybrid", num_envs=32, num_steps=16, iterations=40, chunk=2,
                checkpoint_every=10, env={"episode_steps": 50},
                learner=dict(num_minibatches=2, num_epochs=2, selector_hidden=(32, 16),
                             latent_dim=4, encoder_frame_features=8, encoder_channels=(8, 4),
                             encoder_hidden=16, decoder_hidden=(32,), actor_hidden=(64, 64),
                             critic_hidden=(64, 64), learning_rate=1e-3)),
}


# --------------------------------------------------------------------------- configs


def env_defaults(env_name: str):
    """Default config of env ``env_name`` (``ToyConfig`` for toy envs, else ``EnvConfig``)."""
    from dhal_jax.envs import make
    try:
        return make(env_name).config
    except ConfigError:
        raise
    except ValueError as e:  # unknown env name
        raise ConfigError(str(e)) from None


def make_env(cfg: TrainConfig):
    from dhal_jax.envs import make
    return make(cfg.env_name, **fields_dict(cfg.env))


def _set_path(cfg, path: list, text: str, full_key: str):
    """Return ``cfg`` with the dotted ``path`` set from the string ``text``."""
    names = {f.name for f in dataclasses.fields(cfg)}
    head = path[0]
    if head not in names:
        raise ConfigError(f"unknown key {full_key!r}")
    current = getattr(cfg, head)
    if len(path) > 1:
        if not dataclasses.is_dataclass(current):
            raise ConfigError(f"unknown key {full_key!r}")
        return replace_checked(cfg, **{head: _set_path(current, path[1:], text, full_key)})
    if dataclasses.is_dataclass(current):
        raise ConfigError(f"key {full_key!r} is a group; set one of its fields ({full_key}.NAME=...)")
    try:
        value = parse_value(text, current)
    except ConfigError as e:
        raise ConfigError(f"{full_key}: {e}") from None
    return replace_checked(cfg, **{head: value})


def parse_overrides(items) -> dict:
    """``["a=1", "env.b=x"]`` -> ``{"a": "1", "env.b": "x"}``."""
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        check(bool(sep) and bool(key), f"expected key=value, got {item!r}")
        out[key.strip()] = value.strip()
    return out


def apply_overrides(cfg, overrides: dict):
    """``cfg`` (TrainConfig, or any config dataclass) with dotted ``key=text`` overrides applied."""
    for key, text in overrides.items():
        cfg = _set_path(cfg, key.split("."), text, key)
    return cfg


def build_config(preset: str, overrides: Optional[dict] = None, devices: Optional[int] = None) -> TrainConfig:
    """Resolved ``TrainConfig`` of ``preset`` with string ``overrides`` applied."""
    check(preset in PRESETS, f"unknown preset {preset!r}; choose one of {', '.join(PRESETS)}")
    p = dict(PRESETS[preset])
    overrides = dict(overrides or {})
    env_name = overrides.pop("env_name", p.pop("env_name"))
    env_over, learner_over = p.pop("env"), p.pop("learner")
    env_cfg = replace_checked(env_defaults(env_name), **env_over)
    learner_cfg = replace_checked(learner_lib.LearnerConfig(), **learner_over)
    cfg = TrainConfig(preset=preset, env_name=env_name, env=env_cfg, learner=learner_cfg, **p)
    if devices is not None:
        overrides["devices"] = str(devices)
    return apply_overrides(cfg, overrides)


def _from_dict(default, data: dict, where: str):
    """Rebuild a config dataclass from its ``to_dict`` form (tuples from lists, nesting)."""
    unknown = set(data) - {f.name for f in dataclasses.fields(default)}
    check(not unknown, f"unknown {where} key(s) in saved config: {', '.join(sorted(unknown))}")
    values = {}
    for f in dataclasses.fields(default):
        if f.name not in data:
            continue
        current, value = getattr(default, f.name), data[f.name]
        if dataclasses.is_dataclass(current):
            value = _from_dict(current, value, f"{where}.{f.name}")
        elif isinstance(current, tuple):
            value = tuple(tuple(v) if isinstance(v, list) else v for v in value)
        values[f.name] = value
    return dataclasses.replace(default, **values)


def config_from_dict(data: dict) -> TrainConfig:
    """Inverse of ``to_dict(TrainConfig)`` (``config.json``, checkpoint meta)."""
    base = TrainConfig(env=env_defaults(data["env_name"]), learner=learner_lib.LearnerConfig())
    return _from_dict(base, data, "train")


def config_json(cfg: TrainConfig) -> str:
    """The text of a run's ``config.json`` (also what ``--print-config`` prints)."""
    return json.dumps(to_dict(cfg), indent=2) + "\n"


def core_dict(cfg: TrainConfig) -> dict:
    """The part of a config that a checkpoint must match (everything but ``RESUMABLE``)."""
    d = to_dict(cfg)
    for k in RESUMABLE:
        d.pop(k)
    return d


# --------------------------------------------------------------------------- the iteration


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
    return key == "nan_reset" or key.startswith("termination/")


def rollout_step(params, k_roll, env_ids, env, lcfg, carry, t):
    """One control step of all (local) envs: act, step, episode bookkeeping."""
    env_state, ep_ret, ep_len = carry
    keys = env_keys(jax.random.fold_in(k_roll, t), env_ids)
    obs = {"actor": env_state.obs["actor"], "critic": env_state.obs["critic"]}
    with jax.named_scope("act"):
        action, info = jax.vmap(learner_lib.act, in_axes=(None, 0, 0, None))(params, obs, keys, lcfg)
    with jax.named_scope("env_step"):
        nxt = parallel.match_varying(vmap_envs(env.step, env_state, action), env_state)
    reward = _stack_groups(nxt.reward)
    done = nxt.done
    ep_ret = ep_ret + reward
    ep_len = ep_len + 1.0
    metrics = {f"reward/{g}": jnp.mean(nxt.reward[g]) for g in GROUPS}
    counted = {k for k in nxt.metrics if is_count_metric(k)}
    metrics.update({k: jnp.mean(v) for k, v in nxt.metrics.items() if k not in counted | {"episode_length"}})
    sums = {k: jnp.sum(nxt.metrics[k]) for k in counted}
    sums.update({"episode/count": jnp.sum(done), "episode/length_sum": jnp.sum(ep_len * done)})
    sums.update({f"episode/return_{g}_sum": jnp.sum(ep_ret[:, i] * done) for i, g in enumerate(GROUPS)})
    out = dict(obs=obs, action=info["raw_action"], mode=info["mode"], log_prob=info["log_prob"],
               value=info["values"],
               reward=reward, done=done, truncation=nxt.info["truncation"],
               next_dynamics=nxt.obs["dynamics"], terminal_critic=nxt.info["terminal_critic"])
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


def train_iteration(ts: TrainState, env, cfg: TrainConfig, axis_name=None):
    """One PPO iteration: rollout, GAE + epochs + dynamics loss (``learner.update``)."""
    key, k_roll, k_update = jax.random.split(ts.key, 3)
    (env_state, ep_ret, ep_len), out, metrics, sums = rollout(ts, k_roll, env, cfg)
    params, lcfg = ts.learner.params, cfg.learner
    batch = learner_lib.Transition(
        obs=out["obs"], action=out["action"], log_prob=out["log_prob"], value=out["value"],
        reward=out["reward"], done=out["done"], truncation=out["truncation"],
        next_dynamics=out["next_dynamics"], mode=out["mode"],
        bootstrap_value=learner_lib.values(params, out["terminal_critic"], lcfg),
        last_value=learner_lib.values(params, env_state.obs["critic"], lcfg))
    ls, lmetrics = learner_lib.update(ts.learner, batch, k_update, lcfg, axis_name=axis_name)
    metrics.update({f"learner/{k}": jnp.mean(v) for k, v in lmetrics.items()})
    if axis_name is not None:
        metrics = jax.lax.pmean(metrics, axis_name)
        sums = jax.lax.psum(sums, axis_name)
    metrics.update(sums)
    ts = ts.replace(learner=ls, env_state=env_state, key=key, iteration=ts.iteration + 1,
                    episode_return=ep_ret, episode_length=ep_len)
    return ts, metrics


def train_chunk(ts: TrainState, env, cfg: TrainConfig, length: int, axis_name=None):
    """``length`` iterations in one ``lax.scan``; metrics stacked per iteration."""
    body = functools.partial(_scan_iteration, env, cfg, axis_name)
    out, metrics = jax.lax.scan(body, ts, None, length=length)
    # strong dtypes out as in, so the next call hits the compile cache
    return jax.tree.map(lambda new, old: jnp.asarray(new, old.dtype), out, ts), metrics


def _scan_iteration(env, cfg, axis_name, ts, _):
    return train_iteration(ts, env, cfg, axis_name)


# --------------------------------------------------------------------------- host side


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
            fn = functools.partial(train_chunk, env=self.env, cfg=self.cfg, length=length)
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
            self._rollouts = self.placement.jit(_rollout_only, ts, env=self.env, cfg=self.cfg,
                                                donate=False)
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


def _rollout_only(ts, env, cfg, axis_name=None):
    (env_state, ep_ret, ep_len), _, metrics, _ = rollout(ts, ts.key, env, cfg)
    if axis_name is not None:
        metrics = jax.lax.pmean(metrics, axis_name)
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


def chunk_records(metrics: dict, first_iteration: int, cfg: TrainConfig, seconds: float) -> list:
    """Per-iteration JSON records from a chunk's stacked metrics (host numpy)."""
    n = len(next(iter(metrics.values())))
    records = []
    for i in range(n):
        m = {k: float(v[i]) for k, v in metrics.items()}
        it = first_iteration + i
        rec = {"iteration": it, "env_steps": (it + 1) * cfg.steps_per_iteration,
               "env_steps_per_s": n * cfg.steps_per_iteration / seconds, "seconds": seconds / n}
        count = m.pop("episode/count")
        length_sum = m.pop("episode/length_sum")
        returns = {g: m.pop(f"episode/return_{g}_sum") for g in GROUPS}
        rec.update(m)
        rec["reward/total"] = sum(m[f"reward/{g}"] for g in GROUPS)
        rec.update({k: int(v) for k, v in m.items() if is_count_metric(k)})
        rec["episode/count"] = int(count)
        if count > 0:
            for g in GROUPS:
                rec[f"episode/return_{g}"] = returns[g] / count
            rec["episode/return"] = sum(returns.values()) / count
            rec["episode/length"] = length_sum / count
        records.append(rec)
    return records


def first_nonfinite(records: list):
    """``(index, key)`` of the first record with a non-finite value, else ``None``."""
    for i, rec in enumerate(records):
        for k, v in rec.items():
            if isinstance(v, float) and not math.isfinite(v):
                return i, k
    return None


def _chunk_summary(records: list) -> tuple:
    rewards = {g: sum(r[f"reward/{g}"] for r in records) / len(records) for g in GROUPS}
    count = sum(r["episode/count"] for r in records)
    length = sum(r.get("episode/length", 0.0) * r["episode/count"] for r in records)
    return rewards, (length / count if count else None)


class TrainingDiverged(RuntimeError):
    """A loss or reward became NaN/inf; the message names the iteration."""


def run(cfg: TrainConfig, run_dir, resume: bool = False, stream=None, stop=None) -> TrainState:
    """Train ``cfg`` in ``run_dir`` (new, or resumed from its latest checkpoint); progress
    lines go to ``stream`` (default stdout). ``stop`` (a ``GracefulStop``, or anything with a
    ``requested`` flag) ends the run after the chunk during which it was set, checkpointed.
    Returns the final ``TrainState``."""
    run_dir = Path(run_dir)
    trainer = get_trainer(cfg)
    if not resume:
        ts = trainer.init_state(cfg.seed)     # a bad init_from fails before the run dir exists
        run_dir.mkdir(parents=True, exist_ok=False)
    ckpt = Checkpointer(run_dir / "checkpoints", keep=cfg.keep_checkpoints, create=not resume)
    try:
        if resume:
            fresh = None if ckpt.read_meta().get("env_state_saved", True) else ".env_state"
            ts, meta = ckpt.restore(trainer.abstract_state(), fresh_prefix=fresh)
            check_matches(cfg, meta["config"])
            if fresh:
                ts = trainer.with_fresh_envs(ts)
        (run_dir / "config.json").write_text(config_json(cfg))
        logger = MetricsLogger(run_dir, start_iteration=int(ts.iteration),
                               tensorboard=cfg.tensorboard, stream=stream)
        try:
            return _train_loop(trainer, ckpt, logger, ts, cfg, resumed=resume, stop=stop)
        finally:
            logger.close()
    finally:
        ckpt.close()


class GracefulStop:
    """Context: the first SIGINT only sets ``requested`` (the loop stops after its chunk);
    a second one raises KeyboardInterrupt as usual."""

    def __init__(self):
        self.requested = False
        self._previous = None

    def handle(self, signum=None, frame=None):
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True
        print("\nstopping after this chunk, with a checkpoint (Ctrl-C again to abort) ...",
              file=sys.stderr, flush=True)

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():   # signals reach only it
            self._previous = signal.signal(signal.SIGINT, self.handle)
        return self

    def __exit__(self, *exc):
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)
        return False


def _train_loop(trainer: Trainer, ckpt: Checkpointer, logger: MetricsLogger, ts: TrainState,
                cfg: TrainConfig, resumed: bool, stop=None) -> TrainState:
    """Chunks until ``cfg.iterations`` or a ``stop`` request: log, check for NaN,
    checkpoint, print progress."""
    it = int(ts.iteration)
    rate = RateMeter()
    last_saved = it if resumed else None
    while it < cfg.iterations:
        n = min(cfg.chunk, cfg.iterations - it)
        if n not in trainer.compiled:   # keep compilation out of the measured rates
            logger.message(f"compiling a {n}-iteration chunk ...")
            logger.message(f"compiled in {trainer.compile_chunk(ts, n):.1f} s")
        t0 = time.perf_counter()
        new_ts, metrics = trainer.chunk(ts, n)
        metrics = jax.device_get(metrics)
        seconds = time.perf_counter() - t0
        records = chunk_records(metrics, it, cfg, seconds)
        bad = first_nonfinite(records)
        if bad is not None:         # keep the poisoned state out of the checkpoints
            logger.write(records[: bad[0] + 1])
            kept = f"iteration {last_saved}" if last_saved is not None else "none"
            raise TrainingDiverged(f"non-finite {bad[1]} at iteration {records[bad[0]]['iteration']}; "
                                   f"stopped, last good checkpoint: {kept}")
        logger.write(records)
        rate.update(seconds, n)
        ts, prev, it = new_ts, it, it + n
        if it // cfg.checkpoint_every > prev // cfg.checkpoint_every or it == cfg.iterations:
            save_checkpoint(ckpt, ts, cfg, it)
            last_saved = it
        rewards, ep_len = _chunk_summary(records)
        logger.progress(progress_line(it, cfg.iterations, it * cfg.steps_per_iteration,
                                      records[-1]["env_steps_per_s"], rewards, ep_len,
                                      rate.eta(cfg.iterations - it)))
        if stop is not None and stop.requested:
            break
    if last_saved != it:
        save_checkpoint(ckpt, ts, cfg, it)
    return ts


def save_checkpoint(ckpt: Checkpointer, ts: TrainState, cfg: TrainConfig, iteration: int) -> None:
    spec = ts.learner.params.obs_spec
    if not cfg.checkpoint_env_state:
        ts = ts.replace(env_state=jax.tree.map(jnp.zeros_like, ts.env_state))
    meta = {"config": to_dict(cfg), "iteration": iteration,
            "env_state_saved": cfg.checkpoint_env_state,
            "env_steps": iteration * cfg.steps_per_iteration,
            "obs_spec": {f.name: getattr(spec, f.name) for f in dataclasses.fields(spec)}}
    ckpt.save(iteration, ts, ts.learner.params.network, meta)


def check_matches(cfg: TrainConfig, saved: dict) -> None:
    """Raise ``CheckpointError`` unless ``cfg`` equals the checkpoint's config (but RESUMABLE).

    Fields added to the configs after the checkpoint was written take their defaults, so a
    run resumes under a newer version as long as the new options keep their default values."""
    want, have = core_dict(cfg), core_dict(config_from_dict(saved))
    if want != have:
        diff = _first_difference(have, want)
        raise CheckpointError(f"config does not match the checkpoint: {diff}")


def _first_difference(a, b, prefix="") -> str:
    for k in sorted(set(a) | set(b)):
        va, vb = a.get(k), b.get(k)
        if isinstance(va, dict) and isinstance(vb, dict):
            if va != vb:
                return _first_difference(va, vb, f"{prefix}{k}.")
        elif va != vb:
            return f"{prefix}{k} is {va!r} in the checkpoint, {vb!r} in the config"
    return "configs differ"


# --------------------------------------------------------------------------- CLI


def _parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="python -m dhal_jax.train", description="Train DHAL (see module docstring).")
    p.add_argument("--preset", default=None, help=f"one of {', '.join(PRESETS)} (default paper)")
    p.add_argument("--out", default=None, help="new run directory (default runs/<preset>-<time>)")
    p.add_argument("--resume", default=None, metavar="DIR", help="continue the run in DIR")
    p.add_argument("--devices", type=int, default=None, help="data-parallel devices (default all local)")
    p.add_argument("--print-config", action="store_true",
                   help="print the resolved config (config.json's JSON) and exit; writes nothing")
    p.add_argument("overrides", nargs="*", metavar="key=value")
    return p


def resolve_cli(argv) -> tuple:
    """``(cfg, run_dir, resume)`` from the command line; raises ConfigError/CheckpointError."""
    return resolve_args(_parser().parse_args(argv))


def resolve_args(args: argparse.Namespace) -> tuple:
    """``resolve_cli`` for arguments already parsed."""
    overrides = parse_overrides(args.overrides)
    requested = args.devices
    if "devices" in overrides:      # `devices=N` is `--devices N`: checked against the machine
        check(requested is None, "give the device count once: --devices N or devices=N")
        requested = parse_value(overrides.pop("devices"), 1)
    devices = parallel.resolve_devices(requested)
    if args.resume:
        check(args.preset is None and args.out is None, "--resume takes neither --preset nor --out")
        run_dir = Path(args.resume)
        path = run_dir / "config.json"
        if not path.exists():
            raise CheckpointError(f"no config.json in {run_dir}")
        try:
            saved = json.loads(path.read_text())
        except json.JSONDecodeError as e:
            raise CheckpointError(f"corrupt {path}: {e}") from None
        for key in overrides:
            check(key in RESUMABLE, f"cannot change {key!r} when resuming (allowed: {', '.join(RESUMABLE)})")
        cfg = apply_overrides(config_from_dict(saved), dict(overrides, devices=str(devices)))
        return cfg, run_dir, True
    preset = args.preset or "paper"
    cfg = build_config(preset, overrides, devices=devices)
    run_dir = Path(args.out or f"runs/{preset}-{time.strftime('%Y%m%d-%H%M%S', time.gmtime())}")
    check(not run_dir.exists(), f"{run_dir} already exists; pick another --out or use --resume")
    return cfg, run_dir, False


def _fail(message, code: int) -> int:
    print(f"error: {message}", file=sys.stderr)
    return code


def main(argv=None) -> int:
    configure_process()     # XLA flags, before JAX starts a backend
    try:
        parallel.maybe_initialize_distributed()
        args = _parser().parse_args(sys.argv[1:] if argv is None else argv)
        cfg, run_dir, resume = resolve_args(args)
    except (ConfigError, CheckpointError) as e:
        return _fail(e, 2)
    if args.print_config:
        print(config_json(cfg), end="")
        return 0
    print(f"run dir {run_dir} | preset {cfg.preset} | env {cfg.env_name} | "
          f"{cfg.num_envs} envs x {cfg.num_steps} steps | {cfg.iterations} iterations | "
          f"{cfg.devices} device(s)", flush=True)
    resume_hint = f"continue with: python -m dhal_jax.train --resume {run_dir}"
    try:
        with GracefulStop() as stop:
            ts = run(cfg, run_dir, resume=resume, stop=stop)
    except (ConfigError, CheckpointError) as e:     # a checkpoint that cannot be resumed
        return _fail(e, 2)
    except TrainingDiverged as e:
        return _fail(e, 1)
    except KeyboardInterrupt:
        print(f"\ninterrupted; {resume_hint}", file=sys.stderr)
        return 130
    if stop.requested and int(ts.iteration) < cfg.iterations:
        print(f"stopped at iteration {int(ts.iteration)} (checkpointed); {resume_hint}", file=sys.stderr)
        return 130
    print(f"done: {run_dir}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

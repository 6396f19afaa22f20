"""The host loop of a run: chunks, metrics records, progress, checkpoints, resume checks.

``run(cfg, run_dir)`` trains in a new run directory, or resumes one from its latest
checkpoint (a run killed before its first checkpoint starts again from iteration 0).
Record keys of ``metrics.jsonl`` (``chunk_records``): ``iteration`` (0-based),
``env_steps`` (total after it), ``env_steps_per_s`` and ``seconds`` (host-side, per chunk),
``reward/<group>`` and ``reward/total`` (mean per env step), every env metric
(``glide/<term>``, ``push/<term>``, ``sim2real/<term>``, ``phase``, indicators; mean per
step), ``nan_reset`` (env resets after NaN in the iteration), ``termination/<cause>``
(episodes failed by ``trunk_tilt``, ``board_tilt`` or ``yaw_diff`` in the iteration; one
failure can have several causes), ``learner/<name>`` (from ``training.update.update``:
``policy_loss``, ``value_loss/<critic>``, ``entropy``, ``approx_kl``, ``clip_fraction``,
``lr``, ``dynamics/{mse,bce,kl}``, ``mode_entropy``, ``mode_usage/<k>``), ``episode/count``
and, when episodes ended in the iteration, ``episode/return_<group>``, ``episode/return`` and
``episode/length`` (means over those episodes). Each env enters its first episode at a
random step (``env.start``, as the reference's ``init_at_random_ep_len``), so that episode's
length counts the skipped steps but its return only what the run earned.

A non-finite loss or reward stops the run (``TrainingDiverged``) keeping the last good
checkpoint; ``GracefulStop`` turns the first SIGINT into a stop after the running chunk.
"""

import dataclasses
import json
import math
import os
import shutil
import signal
import sys
import threading
import time
from pathlib import Path

import jax
import jax.numpy as jnp

from dhal_jax.config import TrainConfig, config_from_dict, config_json, core_dict
from dhal_jax.config_utils import ConfigError, to_dict
from dhal_jax.io.checkpoints import CheckpointError, Checkpointer
from dhal_jax.io.files import write_text_atomic
from dhal_jax.io.metrics import GROUPS, MetricsLogger, RateMeter, last_logged_iteration, progress_line
from dhal_jax.training.step import Trainer, TrainState, get_trainer, is_count_metric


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
        create_run_dir(run_dir, cfg)
    ckpt = Checkpointer(run_dir / "checkpoints", keep=cfg.keep_checkpoints)
    try:
        if resume:
            ts = resume_state(trainer, ckpt, cfg, run_dir)
            write_text_atomic(run_dir / "config.json", config_json(cfg))    # a kill keeps the old one
        logger = MetricsLogger(run_dir, start_iteration=int(ts.iteration),
                               tensorboard=cfg.tensorboard, stream=stream)
        restored = resume and ckpt.latest_step() is not None
        if resume and not restored:
            logger.message(f"no checkpoint in {ckpt.directory} yet: starting from iteration 0")
        try:
            return _train_loop(trainer, ckpt, logger, ts, cfg, resumed=restored, stop=stop)
        finally:
            logger.close()
    finally:
        ckpt.close()


def create_run_dir(run_dir: Path, cfg: TrainConfig) -> None:
    """``run_dir`` with its ``config.json``, made whole or not at all (built beside it and
    renamed), so that a run killed at any moment can be resumed."""
    run_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = run_dir.with_name(f".{run_dir.name}.{os.getpid()}.tmp")
    tmp.mkdir()
    try:
        (tmp / "config.json").write_text(config_json(cfg))
        if run_dir.exists():
            raise ConfigError(f"{run_dir} already exists; pick another --out or use --resume")
        os.rename(tmp, run_dir)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def first_checkpoint(cfg: TrainConfig) -> int:
    """The iteration of a run's first periodic checkpoint (``_train_loop``'s rule)."""
    it = 0
    while it < cfg.iterations:
        prev, it = it, it + min(cfg.chunk, cfg.iterations - it)
        if it // cfg.checkpoint_every > prev // cfg.checkpoint_every:
            return it
    return cfg.iterations


def resume_state(trainer: Trainer, ckpt: Checkpointer, cfg: TrainConfig, run_dir: Path) -> TrainState:
    """The state a resumed run continues from: its latest checkpoint, checked against
    ``cfg``; or, for a run killed before its first checkpoint was written, the fresh state
    of iteration 0. A run whose log went past its first checkpoint but has none left is
    refused (``CheckpointError``): restarting it would throw its progress away."""
    if ckpt.latest_step() is None:
        logged = last_logged_iteration(run_dir / "metrics.jsonl")
        first = first_checkpoint(_saved_config(run_dir, cfg))
        if logged is not None and logged >= first:
            raise CheckpointError(f"no checkpoint in {ckpt.directory}, but metrics.jsonl logs iteration "
                                  f"{logged}, past the first checkpoint (iteration {first}); start a new run")
        return trainer.init_state(cfg.seed)
    fresh = None if ckpt.read_meta().get("env_state_saved", True) else ".env_state"
    ts, meta = ckpt.restore(trainer.abstract_state(), fresh_prefix=fresh)
    check_matches(cfg, meta["config"])
    return trainer.with_fresh_envs(ts) if fresh else ts


def _saved_config(run_dir: Path, cfg: TrainConfig) -> TrainConfig:
    """The config that wrote the run's log (its ``config.json``; ``cfg`` if unreadable)."""
    try:
        return config_from_dict(json.loads((run_dir / "config.json").read_text()))
    except (OSError, ValueError, KeyError, TypeError):
        return cfg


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


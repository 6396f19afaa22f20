"""The host loop of a run: chunks, metrics records, progress, checkpoints, resume checks.

``run(cfg, run_dir)`` trains in a new run directory, or resumes one from its latest
checkpoint (a run killed before its first checkpoint starts again from iteration 0).
Record keys of ``metrics.jsonl`` (``chunk_records``): ``iteration`` (0-based),
``env_steps`` (total after it), ``env_steps_per_s`` and ``seconds`` (host-side, per chunk),
``reward/<group>`` and ``reward/total`` (mean per env step), every env metric
(``glide/<term>``, ``push/<term>``, ``sim2real/<term>``, ``phase``, indicators; mean per
step), ``physics_fault`` (env resets after a non-finite or blown-up physics state in the
iteration; those steps carry no weight in the update), ``termination/<cause>``
(episodes failed by ``trunk_tilt``, ``board_tilt`` or ``yaw_diff`` in the iteration; one
failure can have several causes), ``learner/<name>`` (from ``training.update.update``:
``policy_loss``, ``value_loss/<critic>``, ``entropy``, ``approx_kl``, ``clip_fraction``,
``lr``, ``dynamics/{mse,bce,kl}``, ``mode_entropy``, ``mode_usage/<k>``; DreamWaQ:
``estimator/{velocity_mse,recon_mse,kl}`` instead; with curiosity also
``curiosity/{novelty,reward,predictor_loss}``), ``episode/count``
and, when episodes ended in the iteration, ``episode/return_<group>``, ``episode/return`` and
``episode/length`` (means over those episodes). Each env enters its first episode at a
random step (``env.start``, as the reference's ``init_at_random_ep_len``), so that episode's
length counts the skipped steps but its return only what the run earned.

Each start or resume appends a line to ``launches.jsonl`` (``record_launch``: time, iteration,
devices, versions).

A non-finite loss or reward stops the run (``TrainingDiverged``) keeping the last good
checkpoint; ``GracefulStop`` turns the first SIGINT into a stop after the running chunk.
"""

import dataclasses
import datetime
import json
import math
import os
import shutil
import signal
import sys
import threading
import time
from importlib import metadata
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp

from dhal_jax.config import TrainConfig, config_from_dict, config_json, core_dict
from dhal_jax.config_utils import ConfigError, to_dict
from dhal_jax.io.checkpoints import CheckpointError, Checkpointer
from dhal_jax.io.files import write_text_atomic
from dhal_jax.io.metrics import GROUPS, MetricsLogger, RateMeter, last_logged_iteration, progress_line
from dhal_jax.runtime import cache_hits, device_description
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


#: One JSON line per start or resume of a run (``record_launch``).
LAUNCHES = "launches.jsonl"
#: Leaf-path prefix of the env batch in a TrainState.
ENV_STATE = ".env_state"


class TrainingDiverged(RuntimeError):
    """A loss or reward became NaN/inf; the message names the iteration."""


def run(cfg: TrainConfig, run_dir, resume: bool = False, stream=None, stop=None,
        on_chunk=None) -> TrainState:
    """Train ``cfg`` in ``run_dir`` (new, or resumed from its latest checkpoint); progress
    lines go to ``stream`` (default stdout). ``stop`` (a ``GracefulStop``, or anything with a
    ``requested`` flag) ends the run after the chunk during which it was set, checkpointed.
    ``on_chunk(iteration, records)``, if given, is called after every chunk, once its records
    are in ``metrics.jsonl`` (a notebook's live view). Returns the final ``TrainState``."""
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
        logger = MetricsLogger(run_dir, start_iteration=int(ts.iteration), tensorboard=cfg.tensorboard,
                               stream=stream, wandb_project=cfg.wandb_project, config=to_dict(cfg))
        restored = resume and ckpt.latest_step() is not None
        if resume and not restored:
            logger.message(f"no checkpoint in {ckpt.directory} yet: starting from iteration 0")
        try:
            return train_loop(trainer, [Run(cfg, ckpt, logger)], ts, resumed=restored, stop=stop,
                              on_chunk=on_chunk)
        finally:
            logger.close()
    finally:
        ckpt.close()


def saved_config(run_dir) -> TrainConfig:
    """The config a run directory was trained with (its ``config.json``); CheckpointError
    naming what is wrong when it is missing, unreadable or not a run config."""
    path = Path(run_dir) / "config.json"
    if not path.is_file():
        raise CheckpointError(f"no config.json in {run_dir}")
    try:
        return config_from_dict(json.loads(path.read_text()))
    except json.JSONDecodeError as e:
        raise CheckpointError(f"corrupt {path}: {e}") from None
    except ConfigError as e:
        raise CheckpointError(f"{path}: {e}") from None
    except (KeyError, TypeError, AttributeError, ValueError) as e:    # valid JSON, not a config
        raise CheckpointError(f"{path} is not a run config ({type(e).__name__}: {e})") from None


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
    """The iteration of a run's first periodic checkpoint (``train_loop``'s rule)."""
    it = 0
    while it < cfg.iterations:
        prev, it = it, it + min(cfg.chunk, cfg.iterations - it)
        if it // cfg.checkpoint_every > prev // cfg.checkpoint_every:
            return it
    return cfg.iterations


def resume_state(trainer: Trainer, ckpt: Checkpointer, cfg: TrainConfig, run_dir: Path) -> TrainState:
    """The state a resumed run continues from: its latest checkpoint (``restore_state``); or,
    for a run killed before its first checkpoint was written, the fresh state of iteration 0.
    A run whose log went past its first checkpoint but has none left is refused
    (``CheckpointError``): restarting it would throw its progress away."""
    if ckpt.latest_step() is None:
        logged = last_logged_iteration(run_dir / "metrics.jsonl")
        first = first_checkpoint(saved_config(run_dir))
        if logged is not None and logged >= first:
            raise CheckpointError(f"no checkpoint in {ckpt.directory}, but metrics.jsonl logs iteration "
                                  f"{logged}, past the first checkpoint (iteration {first}); start a new run")
        return trainer.init_state(cfg.seed)
    return restore_state(trainer, ckpt, cfg)


def restore_state(trainer: Trainer, ckpt: Checkpointer, cfg: TrainConfig, step=None) -> TrainState:
    """The train state of checkpoint ``step`` (default the latest), checked against ``cfg``;
    the env batch starts fresh when the checkpoint holds none (``checkpoint_env_state``) or
    one of another layout (written by a version whose env state had other fields: a note on
    stderr, the learner restored exactly, the episodes not)."""
    saved_envs = ckpt.read_meta(step).get("env_state_saved", True)
    abstract = trainer.abstract_state()
    try:
        ts, meta = ckpt.restore(abstract, step=step, fresh_prefix=None if saved_envs else ENV_STATE)
        fresh = not saved_envs
    except CheckpointError:
        if not saved_envs:
            raise
        ts, meta = ckpt.restore(abstract, step=step, fresh_prefix=ENV_STATE)   # the rest must match
        print("note: the checkpoint's env batch has another layout (an earlier version's env state); "
              "the envs start fresh episodes", file=sys.stderr, flush=True)
        fresh = True
    check_matches(cfg, meta["config"])
    return trainer.with_fresh_envs(ts) if fresh else ts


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


class Run(NamedTuple):
    """One run directory's config, checkpointer and metrics logger."""

    cfg: TrainConfig
    ckpt: Checkpointer
    logger: MetricsLogger


def train_loop(trainer, runs: list, ts: TrainState, resumed: bool, stop=None, unstack=None,
               on_chunk=None) -> TrainState:
    """Chunks until ``cfg.iterations`` or a ``stop`` request: log, check for NaN,
    checkpoint, print progress (on the first run's logger).

    ``runs`` holds one ``Run``; or, for a seed group (``training.seeds``), one per seed, with
    ``ts`` and the chunk's metrics stacked along a leading seed axis that ``unstack(tree, n)``
    splits into ``n`` trees. ``trainer`` compiles and runs the chunks (``compiled``,
    ``compile_chunk``, ``chunk``)."""
    cfg, log = runs[0].cfg, runs[0].logger
    split = (lambda tree: [tree]) if unstack is None else (lambda tree: unstack(tree, len(runs)))
    it = int(jnp.max(ts.iteration))
    for r in runs if it < cfg.iterations else ():
        record_launch(r.logger.path.parent, it)
    rate = RateMeter()
    last_saved = it if resumed else None
    while it < cfg.iterations:
        n = min(cfg.chunk, cfg.iterations - it)
        if n not in trainer.compiled:   # keep compilation out of the measured rates
            log.message(f"compiling a {n}-iteration chunk ...")
            with cache_hits() as hits:
                seconds = trainer.compile_chunk(ts, n)
            log.message(f"compiled in {seconds:.1f} s" + (" (loaded from the compilation cache)" if hits else ""))
        t0 = time.perf_counter()
        new_ts, metrics = trainer.chunk(ts, n)
        metrics = jax.device_get(metrics)
        seconds = time.perf_counter() - t0
        records = [chunk_records(m, it, r.cfg, seconds) for m, r in zip(split(metrics), runs)]
        bad = [(r, recs, first_nonfinite(recs)) for r, recs in zip(runs, records)]
        bad = [b for b in bad if b[2] is not None]
        if bad:                     # keep the poisoned state out of the checkpoints
            r, recs, (index, key) = bad[0]
            for run_, run_records in zip(runs, records):
                run_.logger.write(run_records[: index + 1] if run_ is r else run_records)
            kept = f"iteration {last_saved}" if last_saved is not None else "none"
            who = f"seed {r.cfg.seed}: " if len(runs) > 1 else ""
            raise TrainingDiverged(f"{who}non-finite {key} at iteration {recs[index]['iteration']}; "
                                   f"stopped, last good checkpoint: {kept}")
        for r, recs in zip(runs, records):
            r.logger.write(recs)
        rate.update(seconds, n)
        ts, prev, it = new_ts, it, it + n
        if it // cfg.checkpoint_every > prev // cfg.checkpoint_every or it == cfg.iterations:
            _save_all(runs, split(ts), it)
            last_saved = it
        summaries = [_chunk_summary(recs) for recs in records]
        rewards = {g: sum(s[0][g] for s in summaries) / len(runs) for g in GROUPS}
        lengths = [s[1] for s in summaries if s[1] is not None]
        log.progress(progress_line(it, cfg.iterations, len(runs) * it * cfg.steps_per_iteration,
                                   len(runs) * records[0][-1]["env_steps_per_s"], rewards,
                                   sum(lengths) / len(lengths) if lengths else None,
                                   rate.eta(cfg.iterations - it)))
        if on_chunk is not None:
            on_chunk(it, records[0])
        if stop is not None and stop.requested:
            break
    if last_saved != it:
        _save_all(runs, split(ts), it)
    return ts


def record_launch(run_dir: Path, iteration: int) -> None:
    """Append one line to ``run_dir/launches.jsonl`` per start or resume that trains: when, from which
    iteration, on which devices and with which jax and mujoco (which card trained which
    iterations of a run cut into pieces)."""
    line = {"started": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
            "iteration": iteration, "devices": device_description(), "jax": jax.__version__,
            "mujoco": metadata.version("mujoco")}
    with open(run_dir / LAUNCHES, "a") as f:
        f.write(json.dumps(line) + "\n")


def _save_all(runs: list, states: list, iteration: int) -> None:
    for r, state in zip(runs, states):
        save_checkpoint(r.ckpt, state, r.cfg, iteration)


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


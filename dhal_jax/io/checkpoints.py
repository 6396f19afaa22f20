"""Orbax checkpoints of a training run, and loading a trained policy for eval/play.

A run directory holds ``checkpoints/<iteration>/`` with three orbax items:

- ``train_state``: every non-empty leaf of the ``TrainState`` (orbax cannot store zero-size
  arrays, e.g. empty MJX contact buffers; they are rebuilt from the target's shapes);
- ``policy``: the learner's parameters alone (what eval/play/export need);
- ``meta``: JSON with the resolved training config, the iteration, env steps and the layout
  (path, shape, dtype of every train-state leaf) used to reject a mismatching restore with
  one clear line.

A writing ``Checkpointer`` saves asynchronously: ``save`` returns once the arrays are copied
off the device, and orbax writes the files in the background while training goes on; the
next ``save``, ``wait`` or ``close`` (and any query of the steps) waits for it, and a write
that failed in the background is raised there. Orbax writes each checkpoint into a temporary
folder and renames it when complete, so a run killed mid-save leaves the previous checkpoint
intact (a writing ``Checkpointer`` removes such leftover folders when it opens). A checkpoint
past ``keep`` is first renamed into ``.deleted/`` and then removed, so a kill during the
removal leaves no half-deleted checkpoint among the listed ones. Usage::

    ckpt = Checkpointer(run_dir / "checkpoints", keep=3)
    ckpt.save(step, train_state, train_state.learner.params.network, {"config": cfg_dict})
    state, meta = ckpt.restore(abstract_state)          # latest step
    policy = load_policy("runs/paper-...")               # params, LearnerConfig, env config
"""

import contextlib
import logging
import os
import re
import shutil
import sys
import warnings
from pathlib import Path
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import orbax.checkpoint as ocp
from etils import epath

from dhal_jax.config import config_from_dict
from dhal_jax.envs.types import ObsSpec
from dhal_jax.learner import Params

ITEMS = ("train_state", "policy", "meta")


class CheckpointError(ValueError):
    """A missing, unreadable or mismatching checkpoint (one-line message)."""


def layout(tree) -> list:
    """``[[path, shape, dtype], ...]`` of every leaf of ``tree`` (arrays or ShapeDtypeStructs)."""
    leaves = jax.tree_util.tree_flatten_with_path(tree)[0]
    return [[jax.tree_util.keystr(p), list(x.shape), str(jnp.dtype(x.dtype))] for p, x in leaves]


def _leaf_name(i: int) -> str:
    return f"leaf_{i:05d}"


def _nonempty_leaves(tree) -> dict:
    leaves = jax.tree.leaves(tree)
    return {_leaf_name(i): x for i, x in enumerate(leaves) if _size(x) > 0}


def check_layout(saved: list, wanted: list) -> None:
    """Raise ``CheckpointError`` naming the first leaf where two layouts differ."""
    if len(saved) != len(wanted):
        raise CheckpointError(f"checkpoint does not match the config: it has {len(saved)} "
                              f"state arrays, the config makes {len(wanted)}")
    for s, w in zip(saved, wanted):
        if list(s) != list(w):
            raise CheckpointError(f"checkpoint does not match the config: {s[0]} is "
                                  f"{s[2]}{s[1]} in the checkpoint, {w[2]}{w[1]} in the config")


@contextlib.contextmanager
def _quiet_orbax():
    """Silence orbax's background reports while a failing read or write becomes one line.

    A read that fails on corrupt array files, or a write that fails on a full disk, leaves
    tensorstore work behind. It finishes after orbax closed its event loop, raising "Event
    loop is closed" as unraisable errors; asyncio reports their tasks' exceptions as "never
    retrieved" when it collects them, and orbax's worker threads log their failures (absl
    ERROR records with tracebacks), some at interpreter exit, and a write coroutine that never
    ran is reported as "never awaited" when it is collected. After a failure, these stay
    silenced."""
    hook = sys.unraisablehook
    sys.unraisablehook = lambda *_: None
    absl = logging.getLogger("absl")
    added = _drop_worker_failure not in absl.filters    # a writing Checkpointer keeps it on
    absl.addFilter(_drop_worker_failure)
    try:
        try:
            yield
        finally:
            sys.unraisablehook = hook
            if added:
                absl.removeFilter(_drop_worker_failure)
    except CheckpointError:
        _silence_leftovers()
        raise


def _silence_leftovers() -> None:
    """From now on, drop the reports a failed read's or write's leftover work makes."""
    hook = sys.unraisablehook
    sys.unraisablehook = lambda u: None if _is_closed_loop_error(u.exc_value) else hook(u)
    logging.getLogger("asyncio").addFilter(_drop_never_retrieved)   # a no-op once added
    logging.getLogger("absl").addFilter(_drop_worker_failure)
    warnings.filterwarnings("ignore", message=r"coroutine .* was never awaited", category=RuntimeWarning)


#: Orbax's log reports of a failed background write, which ``Checkpointer.wait`` raises instead.
WORKER_FAILURES = ("_SignalingThread.run() raised an exception", "in background save thread",
                   "Save Finalize thread (save_finalize) failed")


def _drop_worker_failure(record: logging.LogRecord) -> bool:
    """Logging filter: False for orbax's reports of a failed write in a worker thread."""
    message = record.getMessage()
    return not any(m in message for m in WORKER_FAILURES)


def _is_closed_loop_error(error) -> bool:
    return isinstance(error, RuntimeError) and str(error) == "Event loop is closed"


def _drop_never_retrieved(record: logging.LogRecord) -> bool:
    """Logging filter: False for asyncio's "Task/Future exception was never retrieved"."""
    return not record.getMessage().split("\n", 1)[0].endswith("exception was never retrieved")


#: Sub-folder of a checkpoints dir that old checkpoints are renamed into before removal.
DELETED = ".deleted"


class Checkpointer:
    """Saves and restores train states under ``directory`` (one sub-folder per step);
    ``read_only`` for a reader (eval, play): it leaves a running save's folder alone."""

    def __init__(self, directory, keep: int = 3, create: bool = True, read_only: bool = False):
        self.directory = Path(directory).resolve()
        options = ocp.CheckpointManagerOptions(
            max_to_keep=keep, create=create and not read_only, enable_async_checkpointing=not read_only,
            cleanup_tmp_directories=not read_only, todelete_subdir=DELETED)
        self._manager = ocp.CheckpointManager(self.directory, item_names=ITEMS, options=options)
        self._writing = None      # the step whose files are being written in the background
        if not read_only:         # a failed background write is raised by wait(), not logged
            logging.getLogger("absl").addFilter(_drop_worker_failure)

    def latest_step(self):
        self.wait()
        return self._manager.latest_step()

    def all_steps(self) -> list:
        self.wait()
        return list(self._manager.all_steps())

    def save(self, step: int, train_state, policy_params, meta: dict) -> None:
        """Start writing checkpoint ``step`` (whole or not at all) and return once its arrays
        are off the device; ``CheckpointError`` when it, or the save before it, cannot be
        written (a full disk, say), the checkpoints before that kept."""
        self.wait()
        meta = dict(meta, step=int(step), layout=layout(train_state))
        with _quiet_orbax():
            try:
                self._manager.save(int(step), args=ocp.args.Composite(
                    train_state=ocp.args.StandardSave(_nonempty_leaves(train_state)),
                    policy=ocp.args.StandardSave(policy_params),
                    meta=ocp.args.JsonSave(meta)))
            except Exception as e:  # noqa: BLE001 - orbax and tensorstore raise many kinds
                raise _write_error(self.directory / str(step), e) from None
        self._writing = int(step)

    def wait(self) -> None:
        """Block until the checkpoint being written is on disk; ``CheckpointError`` if its
        write failed."""
        if self._writing is None:
            return
        step, self._writing = self._writing, None
        with _quiet_orbax():
            try:
                self._manager.wait_until_finished()
            except Exception as e:  # noqa: BLE001 - raised from orbax's background write
                raise _write_error(self.directory / str(step), e) from None
        shutil.rmtree(self.directory / DELETED, ignore_errors=True)

    def discard_after(self, step: int) -> None:
        """Delete the checkpoints of steps after ``step`` (a seed group resuming from the
        latest step that all its seeds saved)."""
        for s in self.all_steps():
            if s > step:
                self._manager.delete(s)

    def _step_or_latest(self, step):
        step = self.latest_step() if step is None else step
        if step is None:
            raise CheckpointError(f"no checkpoint in {self.directory}")
        if step not in self.all_steps():
            raise CheckpointError(f"no checkpoint for step {step} in {self.directory}")
        return step

    def read_meta(self, step=None) -> dict:
        step = self._step_or_latest(step)
        with _quiet_orbax():
            try:
                return self._manager.restore(step, args=ocp.args.Composite(
                    meta=ocp.args.JsonRestore())).meta
            except Exception as e:  # orbax raises many kinds; the CLI wants one line
                raise CheckpointError(f"cannot read checkpoint {self.directory / str(step)}: "
                                      f"{_first_line(e)}") from None

    def restore(self, abstract_state, step=None, fresh_prefix=None):
        """Restore into the shapes/dtypes/shardings of ``abstract_state`` (ShapeDtypeStructs).

        ``fresh_prefix`` (a leaf path prefix such as ``".env_state"``): leaves under it are
        not read and come back as zeros, and need not match the checkpoint - for a part the
        caller rebuilds anyway (an env batch saved as zeros, whose fields may have changed
        since, e.g. a new reward metric). Returns ``(train_state, meta)``; raises
        ``CheckpointError`` on a layout mismatch of the leaves that are read.
        """
        step = self._step_or_latest(step)
        meta = self.read_meta(step)
        saved, wanted = meta.get("layout", []), layout(abstract_state)
        is_read = lambda entry: fresh_prefix is None or not entry[0].startswith(fresh_prefix)
        check_layout([x for x in saved if is_read(x)], [w for w in wanted if is_read(w)])
        read = [is_read(w) for w in wanted]
        index = {entry[0]: i for i, entry in enumerate(saved)}
        leaves, treedef = jax.tree.flatten(abstract_state)
        target = {_leaf_name(index[w[0]]): x for w, x, r in zip(wanted, leaves, read) if r and _size(x) > 0}
        with _quiet_orbax():
            try:
                if fresh_prefix is not None:    # orbax restores whole trees: read all, keep some
                    target = dict(self._local_target(step, "train_state"), **target)
                restored = self._manager.restore(step, args=ocp.args.Composite(
                    train_state=ocp.args.StandardRestore(target))).train_state
            except Exception as e:
                raise CheckpointError(f"cannot read checkpoint {self.directory / str(step)}: "
                                      f"{_first_line(e)}") from None
        out = [restored[_leaf_name(index[w[0]])] if r and _size(x) > 0 else _empty_like(x)
               for w, x, r in zip(wanted, leaves, read)]
        return jax.tree.unflatten(treedef, out), meta

    def _local_target(self, step: int, item: str):
        """Shapes and dtypes of a saved item, placed on this process's first device: a
        checkpoint written on a GPU then restores on a CPU-only machine (and vice versa)."""
        saved = ocp.StandardCheckpointHandler().metadata(epath.Path(self.directory / str(step) / item))
        tree = getattr(saved, "tree", saved)
        device = jax.sharding.SingleDeviceSharding(jax.local_devices()[0])
        return jax.tree.map(lambda m: jax.ShapeDtypeStruct(m.shape, m.dtype, sharding=device), tree)

    def restore_policy(self, step=None):
        """``(params, meta)`` of ``step`` (default latest): the learner parameters only."""
        step = self._step_or_latest(step)
        meta = self.read_meta(step)
        with _quiet_orbax():
            try:
                target = self._local_target(step, "policy")
                params = self._manager.restore(step, args=ocp.args.Composite(
                    policy=ocp.args.StandardRestore(target))).policy
            except Exception as e:
                raise CheckpointError(f"cannot read checkpoint {self.directory / str(step)}: "
                                      f"{_first_line(e)}") from None
        return params, meta

    def close(self) -> None:
        """Finish the checkpoint being written (``CheckpointError`` if it fails), then close."""
        try:
            self.wait()
        finally:
            self._manager.close()


def _size(x) -> int:
    n = 1
    for d in x.shape:
        n *= d
    return n


def _empty_like(x):
    sharding = getattr(x, "sharding", None)
    return jax.device_put(jnp.zeros(x.shape, x.dtype), sharding) if sharding else jnp.zeros(x.shape, x.dtype)


def _write_error(path: Path, e: Exception) -> CheckpointError:
    return CheckpointError(f"cannot write checkpoint {path}: {_os_error(e) or _first_line(e)}")


def _os_error(e: Exception) -> str:
    """The system's words for the OS error inside a tensorstore error ("File too large",
    "No space left on device"), or ""."""
    found = re.search(r"os_error_code='?(\d+)", str(e))
    return os.strerror(int(found.group(1))) if found else ""


def _first_line(e: Exception, limit: int = 400) -> str:
    """``Type: first line`` of ``e``, without tensorstore's spec dump and at most ``limit``
    characters of text."""
    text = str(e).strip().splitlines()
    line = (text[0] if text else "").split(" [tensorstore_spec")[0]
    return f"{type(e).__name__}: {line if len(line) <= limit else line[:limit - 3] + '...'}"


class Policy(NamedTuple):
    """What eval/play need to rebuild a trained policy."""

    params: Any            # ``learner.Params`` (network params + obs sizes), for ``act``
    learner_config: Any    # LearnerConfig
    env_config: Any        # EnvConfig (or the toy env's config)
    env_name: str          # for ``dhal_jax.envs.make``
    iteration: int         # training iterations done at this checkpoint
    train_config: Any      # the full TrainConfig


def resolve_checkpoint(path) -> tuple:
    """``(checkpoints_dir, step or None)`` for a run dir, a checkpoints dir or a step dir."""
    path = Path(path)
    if not path.exists():
        raise CheckpointError(f"no such run or checkpoint: {path}")
    if (path / "checkpoints").is_dir():
        return path / "checkpoints", None
    if path.name.isdigit() and (path / "meta").exists():
        return path.parent, int(path.name)
    if any(p.name.isdigit() for p in path.iterdir()):
        return path, None
    raise CheckpointError(f"no checkpoint in {path}")


def load_policy(path, step=None) -> Policy:
    """Load a trained policy from a run dir (latest checkpoint) or a checkpoint dir."""
    directory, found_step = resolve_checkpoint(path)
    ckpt = Checkpointer(directory, read_only=True)
    try:
        params, meta = ckpt.restore_policy(step if step is not None else found_step)
    finally:
        ckpt.close()
    cfg = config_from_dict(meta["config"])
    params = Params(network=params, obs_spec=ObsSpec(**meta["obs_spec"]))
    return Policy(params=params, learner_config=cfg.learner, env_config=cfg.env,
                  env_name=cfg.env_name, iteration=int(meta["step"]), train_config=cfg)

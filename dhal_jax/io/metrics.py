"""Training metrics: one JSON line per iteration, TensorBoard scalars, a live progress line.

``MetricsLogger(run_dir)`` appends to ``run_dir/metrics.jsonl`` and writes TensorBoard
events under ``run_dir/tb/`` (one event file per process, tensorboardX's record writer); with
``wandb_project`` set it also logs every record to Weights & Biases (the ``wandb`` extra; the
run's id is its directory name, so a resumed run continues the same W&B run). On resume from
iteration ``s`` it first drops records of iterations >= ``s`` (left by the killed run after
its last checkpoint) from ``metrics.jsonl``, and its event file starts with TensorBoard's
restart marker at step ``s`` (a ``SessionLog.START``: TensorBoard hides the older files'
events from ``s`` on); W&B keeps the first value logged at a step. ``write`` returns when
the records are in both files, so a checkpoint saved after it never runs ahead of the log.
``progress_line`` formats the one-line status the trainer prints after every chunk.
"""

import contextlib
import json
import math
import os
import sys
import time
from pathlib import Path

from dhal_jax.config_utils import ConfigError
from dhal_jax.envs.rewards import GROUPS
from dhal_jax.io.files import json_lines, write_text_atomic


def _whole_records(path: Path) -> list:
    """``(line, iteration)`` of each whole record of a ``metrics.jsonl``."""
    return [(line, rec["iteration"]) for line, rec in json_lines(path)
            if isinstance(rec, dict) and isinstance(rec.get("iteration"), int)]


def _truncate_jsonl(path: Path, start_iteration: int) -> None:
    """Keep the whole records of iterations < ``start_iteration``; replaced atomically, so a
    kill during the rewrite leaves the old file."""
    if path.exists():
        kept = [line for line, it in _whole_records(path) if it < start_iteration]
        write_text_atomic(path, "".join(k + "\n" for k in kept))


def last_logged_iteration(path) -> int | None:
    """The highest iteration of a whole record in a ``metrics.jsonl`` (None: no record)."""
    path = Path(path)
    return max((it for _, it in _whole_records(path)), default=None) if path.is_file() else None


class EventFile:
    """TensorBoard scalars in a new event file of ``logdir``, written synchronously
    (tensorboardX's ``SummaryWriter`` queues events for a thread, so an event logged before
    a kill could be missing although the checkpoint after it was written). It opens with
    the restart marker at ``start_step``."""

    def __init__(self, logdir, start_step: int):
        from tensorboardX.event_file_writer import EventsWriter
        from tensorboardX.proto.event_pb2 import Event, SessionLog
        from tensorboardX.summary import scalar

        self._event, self._scalar, self.logdir = Event, scalar, logdir
        with self._naming_errors():
            os.makedirs(logdir, exist_ok=True)
            self._writer = EventsWriter(os.path.join(logdir, "events"), f".{os.getpid()}")
            self._writer.write_event(Event(wall_time=time.time(), step=start_step,
                                           session_log=SessionLog(status=SessionLog.START)))
            self._writer.flush()

    @contextlib.contextmanager
    def _naming_errors(self):
        try:
            yield
        except OSError as err:
            raise OSError(err.errno, f"cannot write TensorBoard events in {self.logdir}: "
                                     f"{err.strerror or err}") from None

    def add_scalars(self, step: int, scalars: dict) -> None:
        now = time.time()
        with self._naming_errors():
            for key, value in scalars.items():
                self._writer.write_event(self._event(wall_time=now, step=step, summary=self._scalar(key, value)))

    def flush(self) -> None:
        with self._naming_errors():
            self._writer.flush()

    def close(self) -> None:
        self._writer.close()


def _wandb_run(project: str, run_dir: Path, config: dict):
    """A Weights & Biases run for ``run_dir`` (resumed when it exists already)."""
    try:
        import wandb
    except ImportError:
        raise ConfigError("wandb logging needs the wandb package: pip install 'dhal_jax[wandb]'") from None
    return wandb.init(project=project, id=run_dir.resolve().name, name=run_dir.name, dir=str(run_dir),
                      config=config, resume="allow")


def format_duration(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "?"
    seconds = int(round(seconds))
    h, rem = divmod(seconds, 3600)
    m, s = divmod(rem, 60)
    return f"{h}h{m:02d}m" if h else f"{m}m{s:02d}s"


def format_count(n: float) -> str:
    for unit, scale in (("G", 1e9), ("M", 1e6), ("k", 1e3)):
        if abs(n) >= scale:
            return f"{n / scale:.1f}{unit}"
    return f"{n:.0f}"


def progress_line(iteration: int, total: int, env_steps: int, steps_per_s: float,
                  rewards: dict, episode_length, eta_s: float) -> str:
    """``it 120/5000 | 2.9M steps | 31.2k steps/s | r glide .. push .. sim2real .. | ...``."""
    r = " ".join(f"{g} {rewards[g]:.4f}" for g in GROUPS if g in rewards)
    ep = f"{episode_length:.0f}" if episode_length is not None else "-"
    return (f"it {iteration}/{total} | {format_count(env_steps)} steps | "
            f"{format_count(steps_per_s)} steps/s | reward/step {r} | ep len {ep} | "
            f"ETA {format_duration(eta_s)}")


class MetricsLogger:
    """Writes per-iteration records (dicts with an ``iteration`` key) to jsonl + TensorBoard."""

    def __init__(self, run_dir, start_iteration: int = 0, tensorboard: bool = True, stream=None,
                 wandb_project: str = "", config: dict | None = None):
        run_dir = Path(run_dir)
        self.path = run_dir / "metrics.jsonl"
        self._wandb = _wandb_run(wandb_project, run_dir, config or {}) if wandb_project else None
        _truncate_jsonl(self.path, start_iteration)
        self._fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o666)
        self._tb = EventFile(run_dir / "tb", start_iteration) if tensorboard else None
        self.stream = sys.stdout if stream is None else stream
        self._live = hasattr(self.stream, "isatty") and self.stream.isatty()

    def write(self, records: list) -> None:
        self._append("".join(json.dumps(rec) + "\n" for rec in records).encode())
        for rec in records:
            scalars = {k: v for k, v in rec.items() if k != "iteration" and isinstance(v, (int, float))}
            if self._tb is not None:
                self._tb.add_scalars(rec["iteration"], scalars)
            if self._wandb is not None:
                self._wandb.log(scalars, step=rec["iteration"])
        if self._tb is not None:
            self._tb.flush()

    def _append(self, data: bytes) -> None:
        """Append whole lines to metrics.jsonl: a write that fails (a full disk) is undone, so
        no torn record stays behind."""
        end = os.lseek(self._fd, 0, os.SEEK_END)
        try:
            view = memoryview(data)
            while view:
                view = view[os.write(self._fd, view):]
        except OSError as err:
            os.ftruncate(self._fd, end)
            raise OSError(err.errno, f"cannot write {self.path}: {err.strerror or err}") from None

    def progress(self, line: str) -> None:
        """Print ``line``; redrawn in place on a terminal, one line per chunk otherwise."""
        if self._live:
            self.stream.write("\r\033[K" + line)
        else:
            self.stream.write(line + "\n")
        self.stream.flush()

    def message(self, text: str) -> None:
        if self._live:
            self.stream.write("\n")
        self.stream.write(text + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self._live:
            self.stream.write("\n")
        os.close(self._fd)
        if self._tb is not None:
            self._tb.close()
        if self._wandb is not None:
            self._wandb.finish()


class RateMeter:
    """Seconds per iteration for the ETA; the first chunk (which compiles) counts only until
    a second one has been timed."""

    def __init__(self):
        self._first = None
        self._seconds = 0.0
        self._iterations = 0

    def update(self, seconds: float, iterations: int) -> None:
        if self._first is None:
            self._first = seconds / iterations
        else:
            self._seconds += seconds
            self._iterations += iterations

    def seconds_per_iteration(self) -> float:
        if self._iterations:
            return self._seconds / self._iterations
        return self._first if self._first is not None else math.nan

    def eta(self, remaining: int) -> float:
        return remaining * self.seconds_per_iteration()

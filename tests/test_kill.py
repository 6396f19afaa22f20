"""SIGKILL at any moment costs nothing: a real training run (smoke preset, the MJX skateboard
world, tiny) killed during its compile, mid-chunk and during a checkpoint write, resumed with
``--resume`` each time, ends bit-identical to an uninterrupted run of the same length - every
leaf of the train state and every metrics record but its timing fields. After every kill,
each checkpoint that orbax lists restores, metrics.jsonl holds each iteration at most once
(a torn last line at most, dropped by the resume) and the TensorBoard event files read back
(their records checked against their CRCs), holding what metrics.jsonl holds.

The trainer runs in subprocesses with a fixed PYTHONHASHSEED: the traced program (and with it
the persistent compile cache's key, ``conftest.py``) is then the same in every process, so
only the first start compiles.
"""

import json
import os
import queue
import random
import signal
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import jax
import numpy as np
import pytest

from dhal_jax.config import build_config
from dhal_jax.io.checkpoints import DELETED, Checkpointer
from dhal_jax.training.step import get_trainer

ROOT = Path(__file__).resolve().parent.parent
ITERATIONS = 12
OVERRIDES = {"num_envs": "4", "num_steps": "4", "chunk": "2", "checkpoint_every": "1",
             "keep_checkpoints": "2", "iterations": str(ITERATIONS)}
TIMING = ("seconds", "env_steps_per_s")
TMP = ".orbax-checkpoint-tmp"


def trainer_env() -> dict:
    return dict(os.environ, PYTHONPATH=str(ROOT), PYTHONHASHSEED="0", PYTHONUNBUFFERED="1")


class Trainer:
    """``python -m dhal_jax.train`` in a subprocess; threads read its stdout lines (into a
    queue) and its stderr."""

    def __init__(self, *args):
        self.proc = subprocess.Popen([sys.executable, "-m", "dhal_jax.train", *args], stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True, env=trainer_env(), cwd=ROOT)
        self.lines, self.err, self._queue = [], [], queue.Queue()
        self._readers = [threading.Thread(target=self._read, daemon=True),
                         threading.Thread(target=lambda: self.err.extend(self.proc.stderr), daemon=True)]
        for reader in self._readers:
            reader.start()

    def _read(self):
        for line in self.proc.stdout:
            self._queue.put(line)
        self._queue.put(None)

    def wait_for(self, prefix: str, timeout: float = 600) -> bool:
        """Block until a stdout line starts with ``prefix``; False if the process ended first."""
        deadline = time.monotonic() + timeout
        while True:
            line = self._queue.get(timeout=max(deadline - time.monotonic(), 0.01))
            if line is None:
                return False
            self.lines.append(line)
            if line.startswith(prefix):
                return True

    def kill(self) -> None:
        self.proc.send_signal(signal.SIGKILL)
        self.proc.wait(timeout=60)

    def finish(self, timeout: float = 900) -> tuple:
        """``(exit status, stderr)`` once the process ended; its stdout is in ``lines``."""
        self.proc.wait(timeout=timeout)
        while self.wait_for("\0"):
            pass
        for reader in self._readers:
            reader.join(timeout=10)
        return self.proc.returncode, "".join(self.err)


def run_to_end(*args) -> str:
    proc = Trainer(*args)
    code, err = proc.finish()
    assert code == 0, err[-3000:]
    return "".join(proc.lines)


def masked_crc32c(data: bytes) -> int:
    from tensorboardX.record_writer import masked_crc32c as crc
    return crc(data)


def read_event_file(path: Path) -> tuple:
    """``(events, torn)``: the TFRecord records of an event file, each checked against its
    CRCs; ``torn`` when the file ends inside a record (its writer was killed)."""
    from tensorboardX.proto.event_pb2 import Event

    data, pos, events = path.read_bytes(), 0, []
    while pos < len(data):
        if len(data) - pos < 12:
            return events, True
        header = data[pos:pos + 8]
        assert struct.unpack("<I", data[pos + 8:pos + 12])[0] == masked_crc32c(header), f"{path}: bad length CRC"
        (length,) = struct.unpack("<Q", header)
        end = pos + 12 + length
        if len(data) < end + 4:
            return events, True
        body = data[pos + 12:end]
        assert struct.unpack("<I", data[end:end + 4])[0] == masked_crc32c(body), f"{path}: bad record CRC"
        events.append(Event.FromString(body))
        pos = end + 4
    return events, False


def tensorboard_scalars(run_dir: Path, final: bool) -> dict:
    """``{step: {tag: value}}`` as TensorBoard shows it: files in the order they were
    written, a ``SessionLog.START`` at step s hiding the earlier events from s on. Only the
    files of killed writers may end torn (all but the newest; the newest too unless
    ``final``)."""
    files = []
    for path in (run_dir / "tb").iterdir():
        events, torn = read_event_file(path)
        assert events and events[0].file_version, f"{path} does not start with its file version"
        files.append((events[0].wall_time, path, events, torn))
    files.sort(key=lambda f: f[0])
    shown = {}
    for i, (_, path, events, torn) in enumerate(files):
        assert not (torn and final and i == len(files) - 1), f"{path} is torn"
        for ev in events:
            if ev.HasField("session_log") and ev.session_log.status == ev.session_log.START:
                shown = {s: v for s, v in shown.items() if s < ev.step}
            for value in ev.summary.value:
                shown.setdefault(ev.step, {})[value.tag] = value.simple_value
    return shown


def metrics_records(run_dir: Path, final: bool) -> list:
    """The whole records of metrics.jsonl; only a last line may be torn (unless ``final``)."""
    path = run_dir / "metrics.jsonl"
    lines = path.read_text().split("\n") if path.exists() else [""]
    assert lines[-1] == "" or not final, "metrics.jsonl ends in a torn line"
    records = [json.loads(line) for line in lines[:-1]]
    if lines[-1]:                           # a line cut short by the kill: not JSON
        with pytest.raises(json.JSONDecodeError):
            json.loads(lines[-1])
    return records


@pytest.fixture(scope="module")
def abstract_state():
    return get_trainer(build_config("smoke", OVERRIDES)).abstract_state()


def listed_checkpoints(run_dir: Path, abstract_state) -> dict:
    """``{step: train state}`` of every checkpoint orbax lists (each must restore)."""
    directory = run_dir / "checkpoints"
    if not directory.is_dir():
        return {}
    ckpt = Checkpointer(directory, read_only=True)
    try:
        out = {}
        for step in ckpt.all_steps():
            state, meta = ckpt.restore(abstract_state, step=step)
            assert meta["step"] == step == int(state.iteration)
            ckpt.restore_policy(step)
            out[step] = state
        return out
    finally:
        ckpt.close()


def check_nothing_corrupt(run_dir: Path, abstract_state, final: bool = False) -> list:
    """The module docstring's invariants; returns the steps orbax lists."""
    steps = sorted(listed_checkpoints(run_dir, abstract_state))
    records = metrics_records(run_dir, final)
    iterations = [r["iteration"] for r in records]
    assert iterations == list(range(len(iterations))), iterations     # each at most once, in order
    assert len(iterations) >= (steps[-1] if steps else 0)             # logged before it was saved
    if (run_dir / "tb").is_dir():
        shown = tensorboard_scalars(run_dir, final)
        upto = len(records) if final else (steps[-1] if steps else 0)
        assert sorted(s for s in shown if s < upto) == list(range(upto))
        for rec in records[:upto]:
            want = {k: float(np.float32(v)) for k, v in rec.items() if k != "iteration" and isinstance(v, (int, float))}
            assert shown[rec["iteration"]] == want, rec["iteration"]
    return steps


def strip_timing(records: list) -> list:
    return [{k: v for k, v in r.items() if k not in TIMING} for r in records]


def assert_states_equal(a, b) -> None:
    la, lb = jax.tree_util.tree_leaves_with_path(a), jax.tree_util.tree_leaves_with_path(b)
    assert [p for p, _ in la] == [p for p, _ in lb]
    for (path, x), (_, y) in zip(la, lb):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y), err_msg=jax.tree_util.keystr(path))


def tmp_folders(run_dir: Path) -> list:
    directory = run_dir / "checkpoints"
    return [p.name for p in directory.iterdir() if TMP in p.name] if directory.is_dir() else []


def kill_during_checkpoint_write(run_dir: Path, attempts: int = 3) -> bool:
    """Resume and SIGKILL as soon as orbax's temporary folder of a new checkpoint appears;
    True once a kill left it behind (the write was cut), after at most ``attempts``."""
    for _ in range(attempts):
        before = set(tmp_folders(run_dir))
        proc = Trainer("--resume", str(run_dir))
        while proc.proc.poll() is None and not set(tmp_folders(run_dir)) - before:
            time.sleep(0.001)
        if proc.proc.poll() is not None:
            code, err = proc.finish()
            raise AssertionError(f"the run ended (exit {code}) before a checkpoint write was seen: {err[-2000:]}")
        proc.kill()
        if set(tmp_folders(run_dir)) - before:
            return True
    return False


def test_sigkill_at_any_moment_then_resume_is_bit_identical(tmp_path, abstract_state):
    rng = random.Random(0)
    args = [f"{k}={v}" for k, v in OVERRIDES.items()]
    reference, killed = tmp_path / "reference", tmp_path / "killed"
    run_to_end("--preset", "smoke", "--out", str(reference), *args)

    # 1: during the compile, before any checkpoint: --resume starts again from iteration 0
    proc = Trainer("--preset", "smoke", "--out", str(killed), *args)
    assert proc.wait_for("compiling")
    proc.kill()
    assert check_nothing_corrupt(killed, abstract_state) == []
    # 2: mid-chunk (or in a checkpoint write), some time after the second chunk's progress: the
    # first chunk's checkpoint is on disk by then (a save waits for the one before it)
    proc = Trainer("--resume", str(killed))
    assert proc.wait_for("it 4/")
    assert any("no checkpoint in" in line and "starting from iteration 0" in line for line in proc.lines)
    time.sleep(rng.uniform(0.0, 0.5))
    proc.kill()
    assert check_nothing_corrupt(killed, abstract_state)
    # 3: while orbax writes a checkpoint; the next start removes the cut write's folder
    assert kill_during_checkpoint_write(killed), "no kill landed inside a checkpoint write"
    assert check_nothing_corrupt(killed, abstract_state)
    # 4: at a random moment after the compile starts
    proc = Trainer("--resume", str(killed))
    assert proc.wait_for("compiling")
    time.sleep(rng.uniform(0.0, 3.0))
    proc.kill()
    check_nothing_corrupt(killed, abstract_state)
    # 5: to the end
    assert f"done: {killed}" in run_to_end("--resume", str(killed))

    assert tmp_folders(killed) == [] and not (killed / "checkpoints" / DELETED).exists()
    want = listed_checkpoints(reference, abstract_state)
    got = listed_checkpoints(killed, abstract_state)
    assert sorted(got) == sorted(want) == [ITERATIONS - 2, ITERATIONS]    # keep_checkpoints=2
    assert_states_equal(got[ITERATIONS], want[ITERATIONS])
    ref_records = metrics_records(reference, final=True)
    assert [r["iteration"] for r in ref_records] == list(range(ITERATIONS))
    assert strip_timing(metrics_records(killed, final=True)) == strip_timing(ref_records)
    check_nothing_corrupt(killed, abstract_state, final=True)
    check_nothing_corrupt(reference, abstract_state, final=True)
    assert len(list((killed / "tb").iterdir())) >= 5          # one event file per start

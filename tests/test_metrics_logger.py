"""io.metrics.MetricsLogger: records, resume truncation, the optional W&B sink."""

import errno
import json
import os
import sys
import types

import pytest

from dhal_jax.config_utils import ConfigError
from dhal_jax.io.metrics import MetricsLogger


class FakeRun:
    def __init__(self, **kwargs):
        self.init, self.logged, self.finished = kwargs, [], False

    def log(self, data, step):
        self.logged.append((step, data))

    def finish(self):
        self.finished = True


@pytest.fixture
def fake_wandb(monkeypatch):
    runs = []
    module = types.SimpleNamespace(init=lambda **kw: runs.append(FakeRun(**kw)) or runs[-1])
    monkeypatch.setitem(sys.modules, "wandb", module)
    return runs


def records(first, last):
    return [{"iteration": i, "reward/total": 0.1 * i, "note": "text"} for i in range(first, last)]


def test_wandb_gets_every_scalar_and_resumes_the_same_run(tmp_path, fake_wandb):
    run = tmp_path / "run-a"
    run.mkdir()
    log = MetricsLogger(run, tensorboard=False, stream=open("/dev/null", "w"),
                        wandb_project="dhal", config={"seed": 3})
    log.write(records(0, 3))
    log.close()
    (first,) = fake_wandb
    assert first.init["project"] == "dhal" and first.init["id"] == "run-a"
    assert first.init["config"] == {"seed": 3} and first.init["resume"] == "allow"
    assert [s for s, _ in first.logged] == [0, 1, 2] and first.finished
    assert first.logged[2][1] == {"reward/total": pytest.approx(0.2)}     # numbers only

    again = MetricsLogger(run, start_iteration=2, tensorboard=False, stream=open("/dev/null", "w"),
                          wandb_project="dhal")
    again.close()
    assert fake_wandb[1].init["id"] == "run-a"                           # the same W&B run
    lines = [json.loads(x)["iteration"] for x in (run / "metrics.jsonl").read_text().splitlines()]
    assert lines == [0, 1]                                               # iterations >= 2 dropped


def test_resume_drops_a_torn_last_line(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "metrics.jsonl").write_text('{"iteration": 0}\n{"iteration": 1}\n{"itera')
    MetricsLogger(run, start_iteration=2, tensorboard=False, stream=open("/dev/null", "w")).close()
    assert (run / "metrics.jsonl").read_text() == '{"iteration": 0}\n{"iteration": 1}\n'
    assert [p.name for p in run.iterdir()] == ["metrics.jsonl"]         # no temporary left


def test_wandb_missing_is_one_clear_error(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "wandb", None)                      # import raises ImportError
    with pytest.raises(ConfigError, match=r"needs the wandb package"):
        MetricsLogger(tmp_path, tensorboard=False, wandb_project="dhal")
    assert not (tmp_path / "metrics.jsonl").exists()


def test_a_failed_write_leaves_no_torn_record(tmp_path, monkeypatch):
    """The disk fills in the middle of a record: the part written is taken back and the error
    names metrics.jsonl."""
    run = tmp_path / "run"
    run.mkdir()
    log = MetricsLogger(run, tensorboard=False, stream=open(os.devnull, "w"))
    log.write(records(0, 2))
    before = (run / "metrics.jsonl").read_bytes()
    real_write, calls = os.write, []

    def filling_write(fd, data):
        calls.append(len(data))
        if len(calls) > 1:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real_write(fd, bytes(data[:10]))

    monkeypatch.setattr(os, "write", filling_write)
    with pytest.raises(OSError, match=r"cannot write .*metrics.jsonl: No space left on device"):
        log.write(records(2, 4))
    monkeypatch.undo()
    log.close()
    assert (run / "metrics.jsonl").read_bytes() == before and len(calls) == 2

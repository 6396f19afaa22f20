"""``python -m dhal_jax.train`` / ``bench train`` on bad input: exit 2, one ``error:`` line,
nothing written. Plus one successful in-process CLI run (shares the toy compile)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dhal_jax import bench, runtime, train
from dhal_jax.config import build_config, parse_overrides
from dhal_jax.config_utils import to_dict
from dhal_jax.training.loop import GracefulStop

ROOT = Path(__file__).resolve().parent.parent


def run_cli(*args, module="dhal_jax.train"):
    env = dict(os.environ, JAX_PLATFORMS="cpu", PYTHONPATH=str(ROOT))
    return subprocess.run([sys.executable, "-m", module, *args], capture_output=True, text=True,
                          env=env, cwd=ROOT, timeout=120)


@pytest.mark.parametrize("args, message", [
    (["--preset", "nope"], "unknown preset 'nope'"),
    (["--preset", "toy", "bogus=1"], "unknown key 'bogus'"),
    (["--preset", "toy", "num_envs=0"], "num_envs must be > 0"),
    (["--preset", "toy", "learner.num_modes=0"], "num_modes must be >= 1"),
    (["--preset", "toy", "learner.learning_rate=-0.001"], "learning_rate must be > 0"),
    (["--preset", "toy", "num_steps=abc"], "expected an integer"),
    (["--resume", "no/such/run"], "no config.json"),
    (["--preset", "toy", "devices=3"], "--devices must be in [1, 1], got 3"),   # was ignored
    (["--preset", "toy", "--devices", "1", "devices=1"], "give the device count once"),
])
def test_bad_input_exits_2_with_one_line(tmp_path, args, message):
    out = tmp_path / "run"
    extra = ["--out", str(out)] if "--preset" in args else []
    proc = run_cli(*args, *extra)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0], lines
    assert not out.exists()


def test_existing_out_dir_is_not_overwritten(tmp_path):
    out = tmp_path / "taken"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    proc = run_cli("--preset", "toy", "--out", str(out), "iterations=1")
    assert proc.returncode == 2
    assert "already exists" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    assert sorted(p.name for p in out.iterdir()) == ["keep.txt"]
    assert (out / "keep.txt").read_text() == "mine"


def test_bench_train_rejects_bad_input():
    proc = run_cli("train", "--preset", "toy", "num_envs=0", module="dhal_jax.bench")
    assert proc.returncode == 2 and proc.stderr.strip() == "error: num_envs must be > 0, got 0"


def test_cli_run_writes_a_run_dir(tmp_path, capsys):
    out = tmp_path / "ok"
    assert train.main(["--preset", "toy", "--out", str(out), "iterations=2", "chunk=2"]) == 0
    assert json.loads((out / "config.json").read_text())["iterations"] == 2
    assert (out / "checkpoints" / "2").is_dir()
    assert "it 2/2" in capsys.readouterr().out


def test_print_config_shows_the_resolved_config_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "dry"
    argv = ["--preset", "paper", "--out", str(out), "--print-config",
            "num_envs=8192", "num_steps=12", "env.sim_dt=0.01", "env.rewards.lin_vel=2.5"]
    assert train.main(argv) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed == to_dict(build_config("paper", parse_overrides(argv[5:])))
    assert (printed["num_envs"], printed["num_steps"], printed["preset"]) == (8192, 12, "paper")
    assert printed["env"]["sim_dt"] == 0.01 and printed["env"]["rewards"]["lin_vel"] == 2.5
    assert not out.exists()
    assert train.main(["--preset", "paper", "--print-config", "bogus=1"]) == 2   # still checked


def test_bench_train_reports_rates(capsys, monkeypatch):
    """Also trains with the bfloat16 networks (the `bf16` benchmark variant); the JSON names
    the XLA flags it ran with (the `graphs` benchmark variant sets one)."""
    monkeypatch.setenv("XLA_FLAGS", "--xla_cpu_enable_fast_math=false")
    assert bench.main(["train", "--preset", "toy", "--iterations", "2", "learner.compute_dtype=bfloat16"]) == 0
    result = json.loads(capsys.readouterr().out)
    for key in ("train_env_steps_per_s", "iteration_s", "compile_s", "rollout_env_steps_per_s",
                "learner_share"):
        assert result[key] > 0, key
    assert result["num_envs"] == 32 and "device_memory" in result
    assert result["xla_flags"] == runtime.xla_flags("--xla_cpu_enable_fast_math=false", runtime.jaxlib_version())
    assert result["backend"] == "cpu"
    assert result["overrides"] == {"learner.compute_dtype": "bfloat16"}
    assert np.isfinite(result["final_reward_total"])


def test_ctrl_c_finishes_the_chunk_and_checkpoints_it(tmp_path):
    """SIGINT: the running chunk ends, is checkpointed, exit 130 with a resume hint."""
    import signal

    run_dir = tmp_path / "run"
    env = dict(os.environ, JAX_PLATFORMS="cpu", PYTHONPATH=str(ROOT), PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-m", "dhal_jax.train", "--preset", "toy", "--out", str(run_dir),
                             "iterations=100000", "chunk=2", "checkpoint_every=100000", "tensorboard=false"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT)
    for line in proc.stdout:            # wait for the first finished chunk
        if line.startswith("it "):
            break
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err[-2000:]
    assert "stopped at iteration" in err and f"--resume {run_dir}" in err
    saved = sorted(int(p.name) for p in (run_dir / "checkpoints").iterdir() if p.name.isdigit())
    assert saved and saved[-1] >= 2 and saved[-1] % 2 == 0      # a chunk boundary, not the periodic one
    records = (run_dir / "metrics.jsonl").read_text().splitlines()
    assert len(records) == saved[-1]


def test_a_second_ctrl_c_aborts():
    stop = GracefulStop()
    stop.handle()
    assert stop.requested
    with pytest.raises(KeyboardInterrupt):
        stop.handle()


def test_bench_cost_counts_the_learner_arithmetic(capsys):
    assert bench.main(["cost", "--preset", "toy"]) == 0
    result = json.loads(capsys.readouterr().out)
    step = result["per_minibatch_step"]
    assert 0 < step["dynamics_grad"]["gflop"] and 0 < step["ppo_grad"]["gflop"] <= step["step"]["gflop"]
    per_iteration = result["per_iteration"]
    assert per_iteration["update_gflop"] == pytest.approx(result["minibatch_steps"] * step["step"]["gflop"])
    assert per_iteration["act_gflop"] > 0
    assert bench.main(["cost", "--preset", "toy", "bogus=1"]) == 2



def test_bench_learner_times_each_variant_against_the_first(capsys):
    argv = ["learner", "--preset", "toy", "--repeats", "2", "--variant", "learner.encoder_conv=xla", "--variant", ""]
    assert bench.main(argv) == 0
    rows = json.loads(capsys.readouterr().out)["variants"]
    assert [r["variant"] for r in rows] == ["learner.encoder_conv=xla", ""]
    assert rows[0]["vs_baseline"] == 1.0 and all(r["step_s"] > 0 for r in rows)
    assert bench.main(["learner", "--preset", "toy", "--variant", "learner.encoder_conv=cudnn"]) == 2
    assert "encoder_conv" in capsys.readouterr().err

"""Seed groups (``training/seeds.py``, ``train --seeds``): S seeds vmapped in one program
train as S separate runs would, each in an ordinary run directory that the single-run tools
read and resume; the group resumes as a whole; bad input is one line (toy env)."""

import dataclasses
import io
import json
import shutil

import jax
import numpy as np
import pytest

from dhal_jax import bench, train
from dhal_jax.config import build_config
from dhal_jax.config_utils import ConfigError
from dhal_jax.io.checkpoints import load_policy
from dhal_jax.training.loop import run
from dhal_jax.training.seeds import check_group, parse_seeds, run_seeds, seed_dirs, unstack

SEEDS = (0, 3)
TIMING = ("seconds", "env_steps_per_s")


def records(run_dir, name="metrics.jsonl"):
    return [json.loads(line) for line in (run_dir / name).read_text().splitlines()]


def leaves(tree):
    return [np.asarray(x) for x in jax.tree.leaves(tree)]


@pytest.fixture(scope="module")
def group(tmp_path_factory):
    """Seeds 0 and 3 for 4 iterations as one group, and each as its own run."""
    base = tmp_path_factory.mktemp("seeds")
    cfg = build_config("toy", {"iterations": "4", "chunk": "2", "checkpoint_every": "2", "tensorboard": "false"})
    cfgs = tuple(dataclasses.replace(cfg, seed=s) for s in SEEDS)
    out = io.StringIO()
    stacked = run_seeds(cfgs, base / "group", stream=out)
    singles = [run(c, base / f"single{c.seed}", stream=io.StringIO()) for c in cfgs]
    return base, cfgs, stacked, singles, out.getvalue()


def test_each_seed_of_a_group_trains_as_its_own_run(group):
    base, cfgs, stacked, singles, progress = group
    assert [p.name for p in seed_dirs(base / "group")] == ["s0", "s3"]
    for cfg, state, single in zip(cfgs, unstack(stacked, len(cfgs)), singles):
        run_dir = base / "group" / f"s{cfg.seed}"
        assert json.loads((run_dir / "config.json").read_text())["seed"] == cfg.seed
        assert sorted(int(p.name) for p in (run_dir / "checkpoints").iterdir()) == [2, 4]
        got, want = records(run_dir), records(base / f"single{cfg.seed}")
        assert [r["iteration"] for r in got] == [0, 1, 2, 3]
        for a, b in zip(got, want):
            assert set(a) == set(b)
            for k, v in a.items():
                if k not in TIMING:
                    assert v == pytest.approx(b[k], rel=1e-3, abs=1e-5), k
        for a, b in zip(leaves(state.learner.params), leaves(single.learner.params)):
            np.testing.assert_allclose(a, b, atol=1e-5)
    # the seeds differ from each other
    assert records(base / "group" / "s0")[0]["reward/total"] != records(base / "group" / "s3")[0]["reward/total"]
    # one progress line per chunk for the group: env steps of both seeds
    lines = [line for line in progress.splitlines() if line.startswith("it ")]
    assert len(lines) == 2 and lines[-1].startswith(f"it 4/4 | {len(SEEDS) * 4 * cfgs[0].steps_per_iteration / 1e3:.1f}k steps")


def test_a_seed_loads_as_a_policy_and_resumes_alone(group):
    base, cfgs, stacked, *_ = group
    policy = load_policy(base / "group" / "s3")
    assert policy.iteration == 4 and policy.train_config.seed == 3
    for a, b in zip(leaves(policy.params.network), leaves(unstack(stacked, 2)[1].learner.params.network)):
        np.testing.assert_array_equal(a, b)
    shutil.copytree(base / "group" / "s3", base / "alone")
    cfg, run_dir, resume = train.resolve_cli(["--resume", str(base / "alone"), "iterations=6"])
    assert resume and cfg == dataclasses.replace(cfgs[1], iterations=6)
    assert int(run(cfg, run_dir, resume=True, stream=io.StringIO()).iteration) == 6
    assert [r["iteration"] for r in records(base / "alone")] == list(range(6))
    # one launch line per start or resume that trained: the group's start, this resume
    assert [launch["iteration"] for launch in records(base / "alone", "launches.jsonl")] == [0, 4]
    run(cfg, run_dir, resume=True, stream=io.StringIO())          # nothing left to train
    assert len(records(base / "alone", "launches.jsonl")) == 2


def test_the_group_resumes_from_the_last_step_every_seed_saved(group):
    """Seed 3 lost its step-4 checkpoint (a run stopped between two seeds' saves): the group
    goes on from step 2, seed 0's step 4 is redone, and the result is the same."""
    base, cfgs, stacked, *_ = group
    shutil.copytree(base / "group", base / "cut")
    shutil.rmtree(base / "cut" / "s3" / "checkpoints" / "4")
    resumed_cfgs, run_dir, resume = train.resolve_cli(["--resume", str(base / "cut")])
    assert resume and resumed_cfgs == cfgs
    resumed = run_seeds(resumed_cfgs, run_dir, resume=True, stream=io.StringIO())
    for a, b in zip(leaves(resumed), leaves(stacked)):
        np.testing.assert_array_equal(a, b)
    for s in SEEDS:
        assert [r["iteration"] for r in records(base / "cut" / f"s{s}")] == [0, 1, 2, 3]


def test_cli_trains_a_group(tmp_path, capsys):
    out = tmp_path / "cli"
    assert train.main(["--preset", "toy", "--seeds", "0,3", "--out", str(out), "iterations=2", "chunk=2",
                       "tensorboard=false"]) == 0
    text = capsys.readouterr().out
    assert text.startswith(f"run dirs {out}/s{{0,3}} | preset toy") and "it 2/2" in text
    assert all((out / f"s{s}" / "checkpoints" / "2").is_dir() for s in SEEDS)


@pytest.mark.parametrize("args, message", [
    (["--seeds", "0,0"], "--seeds lists a seed twice: '0,0'"),
    (["--seeds", "0,x"], "--seeds must be comma-separated integers >= 0 (e.g. 0,1,2), got '0,x'"),
    (["--seeds", "-1"], "--seeds must be comma-separated integers >= 0"),
    (["--seeds", "0,1", "seed=2"], "give the seeds once: --seeds LIST or seed=N"),
    (["--seeds", "0,1", "--devices", "2"], "--devices must be in [1, 1], got 2"),
])
def test_bad_seeds_exit_2_with_one_line(tmp_path, capsys, args, message):
    out = tmp_path / "never"
    assert train.main(["--preset", "toy", "--out", str(out), *args]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {message}") and err.count("\n") == 1, err
    assert not out.exists()


def test_bad_group_resume_exits_2_with_one_line(group, capsys):
    base = group[0]
    for args, message in ((["--seeds", "0"], "--resume takes neither --preset, --out nor --seeds"),
                          (["learner.num_modes=2"], "cannot change 'learner.num_modes' when resuming")):
        assert train.main(["--resume", str(base / "group"), *args]) == 2
        err = capsys.readouterr().err
        assert err.startswith(f"error: {message}") and err.count("\n") == 1, err


def test_a_group_needs_one_device_and_one_config():
    cfg = build_config("toy", {"num_envs": "8"})
    assert parse_seeds("2,0,5") == (2, 0, 5)
    with pytest.raises(ConfigError, match="a seed group trains on one device, got devices=2"):
        check_group((dataclasses.replace(cfg, devices=2),))
    with pytest.raises(ConfigError, match="seed 1's config differs from seed 0's"):
        check_group((cfg, dataclasses.replace(cfg, seed=1, num_steps=8)))


def test_bench_seeds_reports_both_rates(group, capsys):
    assert bench.main(["seeds", "--preset", "toy", "--seeds", "2", "--iterations", "2"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["benchmark"] == "seeds" and result["seeds"] == 2
    for part in ("one_seed", "seed_group"):
        assert result[part]["env_steps_per_s"] > 0 and result[part]["compile_s"] >= 0
    assert result["speedup"] > 0

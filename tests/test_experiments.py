"""The experiment scripts (``experiments/mode_count.py``, ``experiments/baselines.py``) end to
end at a tiny size, a second call that goes on from the first, and bad input.

Training runs on the toy env (2 seeds, 2 iterations; mode counts K = 1 and 3, so that the
K = 3 seed group shares its compiled program with tests/test_seeds.py and the baselines
test through the persistent compile cache), with ``--scenarios none``: the toy has no
scenarios. The evaluation half runs for real on a finished seed group of the skateboard:
two seeds that hold the shipped policy's checkpoint, 1 episode of 1 s in MJX and in C MuJoCo.
"""

import dataclasses
import importlib.util
import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from dhal_jax.cli import SHIPPED_POLICY
from dhal_jax.config import build_config, config_json, parse_overrides
from dhal_jax.io.checkpoints import load_policy

ROOT = Path(__file__).resolve().parents[1]
TOY = ["--preset", "toy", "--seeds", "0,1", "--iterations", "2", "--scenarios", "none", "chunk=2",
       "tensorboard=false"]


def script(name: str, *args):
    return subprocess.run([sys.executable, str(ROOT / "experiments" / f"{name}.py"), *args],
                          capture_output=True, text=True, timeout=1500)


def load_script(name: str):
    spec = importlib.util.spec_from_file_location(name, ROOT / "experiments" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_mode_count_trains_every_k_and_reports_the_loss(tmp_path):
    runs, out = tmp_path / "runs", tmp_path / "out"
    args = ["--modes", "1,3", "--runs", str(runs), "--out", str(out), *TOY]
    first = script("mode_count", *args)
    assert first.returncode == 0, first.stderr[-2000:]
    results = json.loads((out / "results.json").read_text())
    budget = results["budget"]
    assert (budget["iterations"], budget["seeds"], budget["preset"]) == (2, [0, 1], "toy")
    assert budget["env_steps_per_seed"] == 2 * 32 * 16 and budget["iterations_trained"] == {"K1": 2, "K3": 2}
    assert set(results["modes"]) == {"K1", "K3"}
    for name, k in (("K1", 1), ("K3", 3)):
        entry = results["modes"][name]
        assert json.loads((runs / name / "s1" / "config.json").read_text())["learner"]["num_modes"] == k
        mse = entry["final_dynamics_mse"]
        assert len(mse["per_seed"]) == 2 and mse["min"] <= mse["mean"] <= mse["max"]
        assert entry["curve"]["iteration"] == [0, 1]
        assert all(lo <= m <= hi for lo, m, hi in zip(entry["curve"]["min"], entry["curve"]["mean"],
                                                      entry["curve"]["max"]))
    assert results["claim"]["k1_worst"] in (True, False) and "K3" in results["claim"]["relative_to_previous"]
    assert (out / "dynamics_loss.png").stat().st_size > 0
    assert "| 1 |" in (out / "results.md").read_text()
    assert results["training_cards"] == ["cpu cpu x1"] and results["eval_card"] == "cpu cpu x1"

    again = script("mode_count", *args)             # done already: nothing trains again
    assert again.returncode == 0, again.stderr[-2000:]
    pieces = (runs / "K1" / "pieces.jsonl").read_text().splitlines()
    assert [json.loads(p)["to_iteration"] for p in pieces] == [2]
    assert json.loads((out / "results.json").read_text())["modes"] == results["modes"]


def test_baselines_trains_its_variants(tmp_path):
    out = tmp_path / "out"
    args = ["--variants", "ours", "--runs", str(tmp_path / "runs"), "--out", str(out)]
    proc = script("baselines", *args, *TOY)
    assert proc.returncode == 0, proc.stderr[-2000:]
    results = json.loads((out / "results.json").read_text())
    assert set(results["variants"]) == {"ours"} and results["budget"]["iterations"] == 2
    ours = results["variants"]["ours"]
    for group in ("glide", "push", "sim2real"):
        assert ours["curves"][group]["iteration"] == [0, 1]
        assert ours["final_reward"][group]["mean"] is not None
    text = (out / "results.md").read_text()
    assert "reward/step" in text and "Success in" not in text        # no success table without scenarios
    assert (out / "training_rewards.png").stat().st_size > 0
    # the same runs under another config are refused, not reported as this variant
    other = script("baselines", *args, *TOY, "learner.num_modes=2")
    assert other.returncode == 2 and other.stderr.count("\n") == 1
    assert "was started with another config (config does not match the checkpoint: learner.num_modes" in other.stderr


def test_baselines_trains_dreamwaq_and_ppo_curiosity(tmp_path):
    """The two baselines without an automaton train end to end and are reported by name."""
    runs, out = tmp_path / "runs", tmp_path / "out"
    proc = script("baselines", "--variants", "dreamwaq,ppo_curiosity", "--runs", str(runs), "--out", str(out), *TOY)
    assert proc.returncode == 0, proc.stderr[-2000:]
    results = json.loads((out / "results.json").read_text())
    assert {n: v["paper_name"] for n, v in results["variants"].items()} == {"dreamwaq": "DreamWaQ",
                                                                           "ppo_curiosity": "PPO-curiosity"}
    for variant in results["variants"].values():
        assert all(variant["final_reward"][g]["mean"] is not None for g in ("glide", "push", "sim2real"))
    own = {"dreamwaq": ("learner/estimator/velocity_mse", "learner/estimator/recon_mse"),
           "ppo_curiosity": ("learner/curiosity/reward", "learner/curiosity/predictor_loss")}
    for name, keys in own.items():
        for seed in (0, 1):
            records = [json.loads(r) for r in (runs / name / f"s{seed}" / "metrics.jsonl").read_text().splitlines()]
            assert [r["iteration"] for r in records] == [0, 1]
            assert all(math.isfinite(r[k]) for r in records for k in (*keys, "learner/policy_loss"))
            assert "learner/dynamics/mse" not in records[-1]
    text = (out / "results.md").read_text()
    assert "DreamWaQ (`dreamwaq`)" in text and "PPO-curiosity (`ppo_curiosity`)" in text


@pytest.fixture
def shipped_group(tmp_path):
    """A finished seed group ``ours`` (seeds 0, 1) of the paper preset whose checkpoints are
    the shipped policy's."""
    iteration = load_policy(SHIPPED_POLICY).iteration
    cfg = build_config("paper", {"iterations": str(iteration)})
    for seed in (0, 1):
        run = tmp_path / "runs" / "ours" / f"s{seed}"
        shutil.copytree(SHIPPED_POLICY, run / "checkpoints")
        (run / "config.json").write_text(config_json(dataclasses.replace(cfg, seed=seed)))
    return tmp_path, iteration


def test_baselines_evaluates_every_seed_in_mjx_and_c_mujoco(shipped_group):
    base, iteration = shipped_group
    out = base / "out"
    proc = script("baselines", "--preset", "paper", "--variants", "ours", "--seeds", "0,1", "--iterations",
                  str(iteration), "--episodes", "1", "--c-episodes", "1", "--seconds", "1", "--scenarios",
                  "ceramic", "--runs", str(base / "runs"), "--out", str(out))
    assert proc.returncode == 0, proc.stderr[-2000:]
    results = json.loads((out / "results.json").read_text())
    assert results["eval"]["episodes"] == {"mjx": 1, "mujoco": 1}
    for sim in ("mjx", "mujoco"):
        ceramic = results["variants"]["ours"]["success"][sim]["ceramic"]
        assert len(ceramic["per_seed"]) == 2 and all(0.0 <= v <= 1.0 for v in ceramic["per_seed"])
        for seed in (0, 1):
            saved = json.loads((base / "runs" / "ours" / f"s{seed}" / sim / str(iteration) / "ceramic.json").read_text())
            assert saved["ceramic"]["episodes"] == 1
    text = (out / "results.md").read_text()
    assert "C MuJoCo" in text and "MJX" in text and "(paper: 100)" in text


@pytest.mark.parametrize("name, args, message", [
    ("mode_count", ["--modes", "0,1"], "--modes must be distinct integers >= 1"),
    ("mode_count", ["--preset", "toy"], "K1 trains env 'toy_hybrid', which has no scenarios; pass --scenarios none"),
    ("mode_count", ["iterations=5"], "give iterations as --iterations N, the same for every variant"),
    ("mode_count", ["--seeds", "1,1"], "--seeds lists a seed twice"),
    ("baselines", ["--variants", "ours,nope"], "unknown variant 'nope'"),
    ("baselines", ["--simulators", "bullet"], "unknown simulator 'bullet'"),
    ("baselines", ["--scenarios", "moon"], "unknown scenario 'moon'"),
    ("baselines", ["learner.nope=1"], "ours: unknown key 'learner.nope'"),
])
def test_bad_input_is_one_line(tmp_path, capsys, name, args, message):
    module = load_script(name)
    out = tmp_path / "never"
    assert module.main([*args, "--runs", str(out), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {message}") and err.count("\n") == 1, err
    assert not out.exists()


def test_each_baseline_variant_sets_what_the_paper_changes():
    variants = load_script("baselines").VARIANTS
    learner = {name: build_config("toy", parse_overrides(extra)).learner for name, (_, extra) in variants.items()}
    assert (learner["ours"].critic, learner["ours"].policy, learner["ours"].actor_input) == ("multi", "beta", "dhal")
    assert learner["single_critic"].critic == "single"
    assert learner["single_critic_transfer"].critic == "single_transfer"
    assert learner["gaussian"].policy == "gaussian"
    assert learner["ppo_oracle_beta"].actor_input == "privileged" and learner["ppo_oracle_beta"].policy == "beta"
    dreamwaq, curiosity = learner["dreamwaq"], learner["ppo_curiosity"]
    assert (dreamwaq.actor_input, dreamwaq.policy, dreamwaq.critic, dreamwaq.curiosity_coef) == (
        "dreamwaq", "gaussian", "multi", 0.0)
    assert (curiosity.actor_input, curiosity.policy, curiosity.critic) == ("history", "gaussian", "multi")
    assert curiosity.curiosity_coef > 0
    assert all(learner[n].curiosity_coef == 0.0 for n in variants if n != "ppo_curiosity")


def test_training_cards_lists_each_card_once_in_the_order_it_trained(tmp_path):
    """From the runs' launches.jsonl (seed groups and single runs; a line a kill cut short
    and a run that never launched are skipped)."""
    from dhal_jax.experiments.campaign import training_cards

    def launches(run_dir, *devices, cut=False):
        run_dir.mkdir(parents=True)
        (run_dir / "config.json").write_text("{}")
        lines = [json.dumps({"iteration": 0, "devices": d}) for d in devices]
        (run_dir / "launches.jsonl").write_text("\n".join(lines + (['{"devic'] if cut else [])) + "\n")

    launches(tmp_path / "group" / "s0", "gpu NVIDIA H100 80GB HBM3 x1", "gpu NVIDIA H200 x1")
    launches(tmp_path / "group" / "s1", "gpu NVIDIA H100 80GB HBM3 x1", cut=True)
    launches(tmp_path / "single", "gpu NVIDIA H200 x1", "cpu cpu x1")
    (tmp_path / "never").mkdir()
    assert training_cards([tmp_path / "group", tmp_path / "single", tmp_path / "never"]) == [
        "gpu NVIDIA H100 80GB HBM3 x1", "gpu NVIDIA H200 x1", "cpu cpu x1"]
    assert training_cards([tmp_path / "missing"]) == []


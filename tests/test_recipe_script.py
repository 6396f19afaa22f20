"""experiments/recipe.py: the whole pipeline at tiny size, a second call that goes on from the
first, and bad input."""

import json
import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "experiments" / "recipe.py"
# the training shape of tests/test_kill.py: its compiled chunk comes from the persistent cache
TINY = ["--preset", "smoke", "--episodes", "1", "--seconds", "1.0", "--scenarios", "ceramic", "iterations=2",
        "num_envs=4", "num_steps=4", "chunk=2"]


def recipe(*args):
    return subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True, text=True, timeout=1500)


def test_recipe_trains_evaluates_and_resumes(tmp_path):
    run = tmp_path / "run"
    first = recipe(*TINY, "--out", str(run))
    assert first.returncode == 0, first.stderr[-2000:]
    results = json.loads((run / "results.json").read_text())
    assert results["preset"] == "smoke" and results["iterations"] == 2
    assert results["env_steps"] == 2 * 4 * 4
    assert set(results["scenarios"]) == {"ceramic"}
    ceramic = results["scenarios"]["ceramic"]
    assert ceramic["target"] == 95 and ceramic["paper_real_robot"] == 100
    low, high = ceramic["success_ci95"]
    assert low <= ceramic["success"] <= high
    assert ceramic["met"] == (ceramic["success"] >= 95)
    assert 0.0 <= ceramic["mean_reach"] <= ceramic["mean_distance"] + 1e-6
    assert results["all_met"] is False            # two iterations do not ride
    assert (run / "training_curves.png").is_file() and (run / "eval" / "ceramic.json").is_file()
    assert results["training_cards"] == ["cpu cpu x1"] and results["eval_card"] == "cpu cpu x1"

    again = recipe(*TINY, "--out", str(run))      # done already: no training, the eval is kept
    assert again.returncode == 0, again.stderr[-2000:]
    pieces = [json.loads(line) for line in (run / "recipe_pieces.jsonl").read_text().splitlines()]
    assert [(p["from_iteration"], p["to_iteration"]) for p in pieces] == [(0, 2), (2, 2)]
    assert pieces[0]["trainer"].startswith("python -m dhal_jax.train --preset smoke")
    assert pieces[1]["trainer"] == f"python -m dhal_jax.train --resume {run}"
    assert len((run / "launches.jsonl").read_text().splitlines()) == 1    # the second call trained nothing
    assert json.loads((run / "results.json").read_text())["scenarios"] == results["scenarios"]


def test_recipe_bad_input_is_one_line(tmp_path):
    for args, message in ((["--scenarios", "moon"], "error: unknown scenario 'moon'"),
                          (["--jobs", "0"], "error: --jobs must be >= 1, got 0"),
                          (["--train-seconds", "-1"], "error: --train-seconds must be > 0")):
        proc = recipe(*args, "--out", str(tmp_path / "never"))
        assert proc.returncode == 2
        assert proc.stderr.startswith(message) and proc.stderr.count("\n") == 1
        assert not (tmp_path / "never").exists()

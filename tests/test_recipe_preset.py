"""The recipe presets: the paper's method with its named departures (on rough ground,
train's default), and a few iterations of it at tiny size."""

import dataclasses
import json

from dhal_jax import train
from dhal_jax.config import PRESETS, build_config


def test_the_default_preset_is_the_recipe_on_rough_ground(capsys):
    assert train.main(["--print-config"]) == 0
    cfg = json.loads(capsys.readouterr().out)
    assert cfg["preset"] == "recipe_rough" and cfg["env"]["scene"] == "rough"
    paper = build_config("paper")
    assert cfg["num_envs"] * cfg["num_steps"] == paper.num_envs * paper.num_steps   # 98,304 per iteration
    rewards = cfg["env"]["rewards"]
    assert (rewards["push_feet_ground"], rewards["push_stance"], rewards["push_feet_distance"],
            rewards["push_joint_pos"]) == (1.0, 1.0, 1.8, 1.2)
    assert cfg["learner"]["mode_balance_coef"] == 0.1 and cfg["learner"]["compute_dtype"] == "bfloat16"
    assert 0 < cfg["learner"]["mode_balance_start"] < cfg["iterations"]    # the stance first, then the modes
    assert cfg["env"]["solver_ls_iterations"] == 4


def test_the_recipe_departs_from_the_paper_only_in_named_fields():
    paper, recipe = build_config("paper"), build_config("recipe")
    changed_env = {k for k in PRESETS["recipe"]["env"]}
    for field in ("sim_dt", "decimation", "solver_iterations", "cycle_period_s", "episode_length_s"):
        assert field in changed_env or getattr(recipe.env, field) == getattr(paper.env, field)
    assert recipe.learner.num_modes == paper.learner.num_modes == 3


def test_the_default_recipe_trains_at_tiny_size(tmp_path, capsys):
    run = tmp_path / "recipe_rough"
    assert train.main(["--out", str(run), "num_envs=4", "num_steps=4", "iterations=2", "chunk=2",
                       "tensorboard=false"]) == 0
    assert "the mode-balance term stays off" in capsys.readouterr().out     # it starts at iteration 1250
    records = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    assert [r["iteration"] for r in records] == [0, 1]
    assert all(r["reward/total"] == r["reward/total"] for r in records)          # finite, not NaN
    assert json.loads((run / "config.json").read_text())["preset"] == "recipe_rough"


def test_recipe_rough_is_the_recipe_on_the_rough_scene():
    recipe, rough = build_config("recipe"), build_config("recipe_rough")
    assert rough.env.scene == "rough" and recipe.env.scene == "flat"
    assert rough.env == dataclasses.replace(recipe.env, scene="rough", contact_pairs_off=("trunk-floor",))
    assert dataclasses.replace(rough, preset="recipe", env=recipe.env) == recipe


def test_recipe_rough_world_lacks_only_the_trunk_floor_pair():
    from dhal_jax.envs.sim import load_scene
    rough = build_config("recipe_rough").env
    full, lean = load_scene(dataclasses.replace(rough, contact_pairs_off=())), load_scene(rough)
    names = [lean.pair(i).name for i in range(lean.npair)]
    assert lean.npair == full.npair - 1 and "trunk-floor" not in names and "FR_foot-floor" in names
    assert lean.nhfield == full.nhfield == 1

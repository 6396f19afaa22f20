"""Trainer tests on the toy env (CPU, tiny sizes).

All runs here use the ``toy`` preset with the same core config, so they share one compiled
2-iteration chunk (``training.step.get_trainer`` caches it per config).
"""

import io
import json
import math

import numpy as np
import pytest

from dhal_jax.config import TrainConfig, build_config, config_from_dict
from dhal_jax.config_utils import ConfigError, to_dict
from dhal_jax.training.loop import run
from dhal_jax.training.step import get_trainer

GROUPS = ("glide", "push", "sim2real")
DOCUMENTED_KEYS = (
    "iteration", "env_steps", "env_steps_per_s", "seconds", "reward/total", "physics_fault",
    "episode/count", "phase", "glide_indicator", "push_indicator",
    "glide/on_board", "glide/speed", "push/tracking", "push/contact", "sim2real/alive",
    "learner/policy_loss", "learner/entropy", "learner/approx_kl", "learner/lr",
    "learner/dynamics/mse", "learner/mode_entropy", "learner/mode_usage/0",
    *(f"reward/{g}" for g in GROUPS), *(f"learner/value_loss/{g}" for g in GROUPS),
)


def toy_config(**overrides) -> TrainConfig:
    return build_config("toy", {k: str(v) for k, v in overrides.items()})


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("train") / "toy"
    cfg = toy_config(iterations=4, chunk=2)
    out = io.StringIO()
    ts = run(cfg, run_dir, stream=out)
    records = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]
    return cfg, run_dir, ts, records, out.getvalue()


def test_run_dir_holds_config_checkpoint_metrics_tensorboard(short_run):
    cfg, run_dir, ts, records, _ = short_run
    assert json.loads((run_dir / "config.json").read_text()) == to_dict(cfg)
    assert config_from_dict(to_dict(cfg)) == cfg
    assert (run_dir / "checkpoints" / "4").is_dir()
    assert any((run_dir / "tb").iterdir())
    assert [r["iteration"] for r in records] == [0, 1, 2, 3]
    assert int(ts.iteration) == 4
    (launch,) = [json.loads(line) for line in (run_dir / "launches.jsonl").read_text().splitlines()]
    assert launch["iteration"] == 0 and launch["devices"] == "cpu cpu x1" and launch["jax"]


def test_metrics_have_documented_keys_and_finite_values(short_run):
    cfg, _, _, records, _ = short_run
    for r in records:
        missing = [k for k in DOCUMENTED_KEYS if k not in r]
        assert not missing, missing
        assert all(math.isfinite(v) for v in r.values() if isinstance(v, float))
        assert r["env_steps"] == (r["iteration"] + 1) * cfg.num_envs * cfg.num_steps
        assert r["reward/total"] == pytest.approx(sum(r[f"reward/{g}"] for g in GROUPS))
        # glide and push terms are all >= 0, so clipping leaves their group totals intact
        for g in ("glide", "push"):
            terms = sum(v for k, v in r.items() if k.startswith(f"{g}/"))
            assert r[f"reward/{g}"] == pytest.approx(terms, rel=1e-5, abs=1e-7)
        assert r["physics_fault"] == 0


def test_episode_statistics_count_each_timeout_once(short_run):
    cfg, _, ts, records, _ = short_run
    # 4 x 16 = 64 steps, episodes of 50 steps entered at a random step t0 in [0, 50): every env
    # times out at step 50 - t0 (<= 50), and a second time at step 100 - t0 only if t0 >= 36
    assert cfg.env.episode_steps == 50 and cfg.num_steps == 16
    count = sum(r["episode/count"] for r in records)
    assert cfg.num_envs <= count < 2 * cfg.num_envs
    ended = [r for r in records if r["episode/count"]]
    assert all(r["episode/length"] == pytest.approx(50.0) for r in ended), "timeouts, full length"
    for r in ended:
        assert r["episode/return"] == pytest.approx(sum(r[f"episode/return_{g}"] for g in GROUPS))
    # the running length of every env is its env's step counter
    np.testing.assert_array_equal(np.asarray(ts.episode_length), np.asarray(ts.env_state.pipeline_state.t))


def test_progress_line_reports_iteration_and_eta(short_run):
    *_, text = short_run
    lines = [line for line in text.strip().splitlines() if line.startswith("it ")]
    assert len(lines) == 2
    assert lines[-1].startswith("it 4/4 |") and "steps/s" in lines[-1] and "ETA" in lines[-1]
    assert "glide" in lines[-1] and "ep len 50 " in lines[-1]


def test_a_fresh_batch_is_not_in_lockstep():
    """The trainer's envs start at random steps of their first episode (``env.start``)."""
    cfg = toy_config()
    trainer = get_trainer(cfg)
    for ts in (trainer.init_state(cfg.seed), trainer.with_fresh_envs(trainer.init_state(cfg.seed))):
        t = np.asarray(ts.env_state.pipeline_state.t)
        assert np.all((t >= 0) & (t < cfg.env.episode_steps)) and len(set(t)) > cfg.num_envs // 2


def test_overrides_reach_nested_configs():
    cfg = toy_config(num_envs=8, **{"env.episode_steps": 30, "learner.num_modes": 1,
                                    "learner.actor_hidden": "16,16"})
    assert (cfg.num_envs, cfg.env.episode_steps, cfg.learner.num_modes) == (8, 30, 1)
    assert cfg.learner.actor_hidden == (16, 16)
    with pytest.raises(ConfigError, match="unknown key 'learner.nope'"):
        toy_config(**{"learner.nope": 1})
    with pytest.raises(ConfigError, match="divisible"):
        toy_config(num_envs=9, devices=2)


def test_short_training_improves_the_return(tmp_path):
    """Learning test: the toy's reward per step rises over 40 iterations (10k env steps)."""
    cfg = toy_config(iterations=40, chunk=2, checkpoint_every=40, tensorboard="false")
    run(cfg, tmp_path / "learn", stream=io.StringIO())
    records = [json.loads(line) for line in (tmp_path / "learn" / "metrics.jsonl").read_text().splitlines()]
    reward = np.array([r["reward/total"] for r in records])
    first, last = reward[:6].mean(), reward[-6:].mean()
    assert last > first * 1.3, (first, last)

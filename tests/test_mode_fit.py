"""The offline automaton fit (docs/training.md): variants, scores, recorded histories."""

import json

import jax
import numpy as np
import pytest

from dhal_jax.cli import load_skateboard_policy
from dhal_jax.config_utils import ConfigError
from dhal_jax.eval import scenario_config, summarize
from dhal_jax.experiments import mode_fit as mf
from dhal_jax.rollout import cached_env, run_episodes


def test_parse_variant():
    base = load_skateboard_policy().learner_config
    name, cfg = mf.parse_variant("bal:mode_balance_coef=0.5,num_modes=4", base)
    assert name == "bal" and cfg.mode_balance_coef == 0.5 and cfg.num_modes == 4
    assert mf.parse_variant("paper:", base) == ("paper", base)
    for bad, match in (("nocolon", "NAME:key=value"), ("x:actor_hidden=(8,)", "cannot set 'actor_hidden'"),
                       ("x:mode_balance_coef", "not key=value"), ("x:mode_balance_coef=-1", "must be >= 0")):
        with pytest.raises(ConfigError, match=match):
            mf.parse_variant(bad, base)


def test_start_params():
    policy = load_skateboard_policy()
    lcfg = policy.learner_config
    fresh = mf.start_params("fresh", policy, lcfg, jax.random.key(3))
    cont = mf.start_params("policy", policy, lcfg, jax.random.key(3))
    for a, b in zip(jax.tree.leaves(cont.network), jax.tree.leaves(policy.params.network)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b, np.float32))
    sel = lambda p: np.asarray(jax.tree.leaves(p.network["selector"])[0])
    assert not np.allclose(sel(fresh), sel(cont))
    _, k2 = mf.parse_variant("k2:num_modes=2", lcfg)
    with pytest.raises(ConfigError, match="keeps the policy's 3 modes"):
        mf.start_params("policy", policy, k2, jax.random.key(0))
    with pytest.raises(ConfigError, match="unknown --start 'warm'"):
        mf.start_params("warm", policy, lcfg, jax.random.key(0))


def test_cli_scores_fits_on_held_out_episodes(capsys, tmp_path):
    out_file = tmp_path / "fit.json"
    argv = ["paper:", "bal:mode_balance_coef=0.5,vae_beta=0.1", "--train", "1", "--test", "1", "--steps", "4",
            "--batch", "32", "--seconds", "2", "--start", "policy", "--out", str(out_file)]
    assert mf.main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    assert json.loads(out_file.read_text()) == out
    assert set(out) == {"policy", "paper", "bal"}
    assert out["bal"]["settings"] == {"vae_beta": 0.1, "mode_balance_coef": 0.5, "compute_dtype": "float32"}
    assert out["paper"]["settings"] == {"compute_dtype": "float32"}
    for name, k in (("policy", 3), ("paper", 3), ("bal", 3)):
        r = out[name]
        assert len(r["mode_usage"]) == k and abs(sum(r["mode_usage"]) - 1) < 1e-3
        for shares in r["mode_shares_by_support"].values():
            assert len(shares) == k and (sum(shares) == 0 or abs(sum(shares) - 1) < 1e-3)
        assert 0.0 <= r["mode_alignment_glide"] <= 1.0 and r["prediction_mse"] >= 0.0


def test_recorded_history_and_policy_score_match_the_eval():
    policy = load_skateboard_policy()
    cfg = scenario_config(policy.env_config, "ceramic", 2.0)
    initial, rec = run_episodes(cached_env("skateboard", cfg), policy.params, policy.learner_config,
                                jax.random.PRNGKey(0), 2, cfg.episode_steps, record_history=True)
    h = rec["history"]
    assert h.shape[:2] == rec["done"].shape and h.shape[2:] == (policy.params.obs_spec.history,
                                                               policy.params.obs_spec.frame)
    live = rec["done"][:, :-1] < 0.5                # window t+1 = window t shifted by one frame
    np.testing.assert_allclose(h[:, 1:, :-1][live], h[:, :-1, 1:][live], atol=1e-6)
    # the policy's own modes scored by mode_fit = the eval's mode metrics
    r = mf.score(initial, rec, rec["mode"], 3)
    s = summarize(initial, rec)
    for k in ("mode_alignment_glide", "mode_alignment_push", "dominant_glide_mode", "glide_mode_by_support"):
        assert r[k] == s[k]

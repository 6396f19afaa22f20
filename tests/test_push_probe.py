"""The push probe (docs/training.md): scripted push-phase joint targets on a policy."""

import json

import jax
import jax.numpy as jnp
import numpy as np

from dhal_jax.cli import load_skateboard_policy
from dhal_jax.envs import robot
from dhal_jax.eval import scenario_config
from dhal_jax.experiments import push_probe as pp
from dhal_jax.rollout import REWARD_TERMS, apply_push_override, cached_env, run_episodes

FR = slice(0, 3)


def test_variant_targets_the_named_legs_only():
    assert pp.variant_override("policy") is None
    o = pp.variant_override("FR_fold")
    mask, value = np.array(o.mask), np.array(o.value)
    assert mask[FR].all() and not mask[3:].any()
    targets = robot.DEFAULT_POSE + robot.ACTION_SCALE * value       # what the env's PD loop tracks
    np.testing.assert_allclose(targets[FR], [robot.DEFAULT_POSE[0], 0.6, -2.55], atol=1e-6)
    both = np.array(pp.variant_override("right_stand").mask)
    assert both[FR].all() and both[6:9].all() and not both[3:6].any() and not both[9:].any()
    whole = pp.variant_override("push_pose")              # the keyframe: every joint, action 0
    assert all(whole.mask)
    np.testing.assert_allclose(whole.value, 0.0, atol=1e-6)


def test_override_applies_in_push_steps_only():
    o = pp.variant_override("FR_fold")
    action = jnp.ones((2, 12))
    out = np.asarray(apply_push_override(action, jnp.array([0.9, 0.1]), o))
    np.testing.assert_allclose(out[0], np.where(o.mask, o.value, 1.0), atol=1e-6)
    np.testing.assert_allclose(out[1], 1.0)
    assert apply_push_override(action, jnp.array([1.0, 1.0]), None) is action


def test_probe_cli_and_applied_actions(capsys, tmp_path):
    out_file = tmp_path / "probe.json"
    assert pp.main(["--variants", "FR_fold", "--episodes", "2", "--seconds", "2", "--out", str(out_file)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert json.loads(out_file.read_text()) == out
    r = out["FR_fold"]
    assert r["episodes"] == 2 and 0.0 <= r["success_rate"] <= 1.0
    assert set(r["terms_per_step"]) == set(REWARD_TERMS)
    assert set(r["push_contacts"]) == {"FR_ground", "RR_ground", "both_ground"}
    # the recorded actions of the same rollout (cached compile): FR follows the override in push steps
    policy = load_skateboard_policy()
    cfg = scenario_config(policy.env_config, "ceramic", 2.0, None, (1.0, 0.0))
    o = pp.variant_override("FR_fold")
    _, rec = run_episodes(cached_env("skateboard", cfg), policy.params, policy.learner_config,
                          jax.random.PRNGKey(0), 2, cfg.episode_steps, push_override=o)
    push = rec["push_indicator"] > 0.5
    prev_push = np.concatenate([np.zeros((2, 1), bool), push[:, :-1]], axis=1)   # indicator at state t
    assert prev_push.any() and (~prev_push).any()
    np.testing.assert_allclose(rec["action"][prev_push][:, FR], np.broadcast_to(np.array(o.value)[FR], (prev_push.sum(), 3)),
                               atol=1e-6)
    assert not np.allclose(rec["action"][~prev_push][:, FR], np.array(o.value)[FR])


def test_probe_bad_input(capsys):
    assert pp.main(["--variants", "moonwalk"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: unknown variant 'moonwalk'") and err.count("\n") == 1
    assert pp.main(["--variants", "policy", "learner.latent_dim=4"]) == 2
    assert "only env.KEY=VALUE" in capsys.readouterr().err

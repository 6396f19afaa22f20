"""The pose-reward experiment (docs/training.md diagnosis): reproducible term sums per phase."""

import json

from dhal_jax.experiments import pose_rewards as pr


def test_pose_rewards_cli(capsys):
    assert pr.main(["--seconds", "1", "env.rewards.push_feet_ground=0.3"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) == {"glide", "push"}
    glide, push = out["glide"], out["push"]
    assert glide["failures"] == push["failures"] == 0
    assert push["push_steps"] > 0 and glide["glide_steps"] > 0
    # right feet on the ground pay the optional push-contact term; feet on the deck do not
    assert push["push_phase"]["push/feet_ground"] > 0.3 * push["push_steps"] * 0.02 * 1.5
    assert glide["push_phase"]["push/feet_ground"] == 0.0
    # the glide pose earns the glide group's contact reward, the push pose none of it
    assert glide["glide_phase"]["glide/contact_num"] > 0.0 == push["push_phase"]["glide/contact_num"]


def test_pose_rewards_bad_input(capsys):
    assert pr.main(["learner.latent_dim=4"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: only env.KEY=VALUE") and err.count("\n") == 1
    assert pr.main(["--command", "fast"]) == 2
    assert "--command" in capsys.readouterr().err

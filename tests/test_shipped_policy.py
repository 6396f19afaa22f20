"""The shipped default policy (dhal_jax/assets/policy) loads, and it mounts the board.

A broken model, a broken loader or a checkpoint that does not fit the current env cannot
land: the policy starts in the push pose (right feet on the ground, FL and RL on the deck) in
the push half of the cycle, and must have at least three feet on the deck through the
second half of the following glide phase, without falling or losing the FL attachment, and
without tripping the eval's detachment and abrupt-motion criteria.
"""

import jax
import numpy as np
import pytest

from dhal_jax import criteria
from dhal_jax import eval as ev
from dhal_jax.cli import load_skateboard_policy, nominal
from dhal_jax.config_utils import replace_checked
from dhal_jax.envs import robot
from dhal_jax.rollout import cached_env, run_rollout

SECONDS = 4.0        # push phase until 5T/12 = 1.67 s (T = 4 s), then glide
SETTLED_S = 2.5      # judge the glide phase from here on
EPISODES = 4


@pytest.fixture(scope="module")
def shipped_rollout():
    policy = load_skateboard_policy()
    cfg = ev.scenario_config(nominal(policy.env_config), "ceramic", seconds=SECONDS)
    cfg = replace_checked(cfg, glide_reset_fraction=0.0)      # every env starts off the board
    env = cached_env("skateboard", cfg)
    initial, rec = run_rollout(env, policy.params, policy.learner_config, jax.random.PRNGKey(0),
                               EPISODES, cfg.episode_steps)
    return policy, initial, rec


def test_shipped_policy_is_a_trained_skateboard_policy(shipped_rollout):
    policy, _, _ = shipped_rollout
    assert policy.env_name == "skateboard" and policy.iteration > 0
    assert policy.learner_config.num_modes == 3


def test_shipped_policy_mounts_the_board(shipped_rollout):
    _, _, rec = shipped_rollout
    feet_on = rec["foot_board_contact"].sum(-1)                      # (N, T)
    assert np.all(feet_on[:, 0] < 3), "the push start should have the right feet off the deck"
    late_glide = (rec["glide_indicator"] > 0.5) & (rec["time"] >= SETTLED_S)
    assert late_glide.sum() >= EPISODES * 40
    assert np.mean(feet_on[late_glide] >= 3) >= 0.8
    failed = (rec["done"] > 0.5) & (rec["truncation"] < 0.5)
    assert not np.any(failed), "no fall within the episode"
    assert np.all(rec["foot_board_contact"][..., robot.LEGS.index("FL")] > 0.5), "FL stays on its deck marker"


def test_shipped_policy_rides_without_detachment_or_abrupt_motion(shipped_rollout):
    """The eval's criteria (thresholds set from this policy's rides) stay quiet on its mounts."""
    _, _, rec = shipped_rollout
    tripped = criteria.failures(rec, ev.alive_mask(rec["done"]))
    assert not any(v.any() for v in tripped.values()), {k: v.tolist() for k, v in tripped.items()}

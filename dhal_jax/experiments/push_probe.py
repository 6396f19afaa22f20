"""What a scripted change to a policy's push does to the reward and to the paper's success.

The diagnosis of runs ``paper5``/``paper6`` (docs/training.md, "What we learned training DHAL"): the shipped policy
strokes with RR alone and never reaches the two-leg pushing stance, whatever the stance
reward pays. This experiment plays the policy deterministically and, in every push-phase
step, replaces the actions of chosen legs by fixed joint targets (a *variant*), then reports
per variant the evaluation summary (``dhal_jax.eval.summarize``: success, distance, falls,
board cycles, modes), how often the right feet are on the ground in push steps, and every
weighted reward term per step (``dhal_jax.rollout.REWARD_TERMS``): which states the reward
prefers, and whether a state the policy avoids is reachable without a fall.

    python -m dhal_jax.experiments.push_probe [--variants policy,FR_fold] [--episodes 32]
        [--seconds 12] [--scenario ceramic] [--command 1.0,0.0] [--checkpoint DIR] [--out F]
        [env.KEY=VALUE ...]

``env.rewards.NAME=VALUE`` reweights terms (as in ``pose_rewards``). Bad input prints one
``error: ...`` line and exits with status 2.
"""

import sys

import jax
import numpy as np

from dhal_jax.cli import (DEFAULT_COMMAND, json_main, load_skateboard_policy, parse_command,
                          parse_env_overrides)
from dhal_jax.config_utils import OneLineParser, check
from dhal_jax.envs import robot
from dhal_jax.eval import RIGHT_FEET, alive_mask, check_episodes, scenario_config, summarize
from dhal_jax.experiments.pose_rewards import hold_action
from dhal_jax.rollout import REWARD_TERMS, PushOverride, cached_env, run_episodes
from dhal_jax.runtime import configure_process

_STAND = robot.DEFAULT_POSE[:3]                        # the reference's push pose of a right leg
_FOLD = np.array([robot.DEFAULT_POSE[0], 0.6, -2.55])  # thigh forward, calf folded to its action bound
#: variant -> {leg: joint targets (hip, thigh, calf)} held in every push step
VARIANTS = {
    "policy": {},
    "FR_stand": {"FR": _STAND},
    "right_stand": {"FR": _STAND, "RR": _STAND},
    "FR_fold": {"FR": _FOLD},
    # the whole push keyframe: left legs too (the pose push/joint_pos pulls towards)
    "push_pose": {leg: robot.DEFAULT_POSE[3 * i:3 * i + 3] for i, leg in enumerate(robot.LEGS)},
}


def variant_override(name: str):
    """The ``PushOverride`` of a variant (None for the plain policy)."""
    check(name in VARIANTS, f"unknown variant {name!r}; choose from {', '.join(VARIANTS)}")
    legs = VARIANTS[name]
    if not legs:
        return None
    q = np.array(robot.DEFAULT_POSE, np.float32)
    mask = np.zeros(12, bool)
    for leg, targets in legs.items():
        i = 3 * robot.LEGS.index(leg)
        q[i:i + 3], mask[i:i + 3] = targets, True
    return PushOverride(tuple(bool(m) for m in mask), tuple(float(v) for v in hold_action(q)))


def push_contacts(rec: dict) -> dict:
    """Shares of live push-phase steps with FR, RR, and both, on the ground off the deck."""
    push = alive_mask(rec["done"]) & (rec["push_indicator"] > 0.5)
    down = (rec["foot_ground_contact"][..., RIGHT_FEET] > 0.5) & (rec["foot_board_contact"][..., RIGHT_FEET] < 0.5)
    n = max(int(push.sum()), 1)
    return {"FR_ground": float(down[..., 0][push].sum() / n), "RR_ground": float(down[..., 1][push].sum() / n),
            "both_ground": float(down.all(-1)[push].sum() / n)}


def terms_per_step(rec: dict) -> dict:
    """Mean of every weighted reward term over live steps (both phases)."""
    alive = alive_mask(rec["done"])
    return {k: float(rec["reward_terms"][..., i][alive].mean()) for i, k in enumerate(REWARD_TERMS)}


def probe(policy, env_config, variant: str, episodes: int, seed: int = 0) -> dict:
    """Summary, push contacts and reward terms of ``variant`` (module docstring)."""
    override = variant_override(variant)
    check_episodes(episodes)
    env = cached_env("skateboard", env_config)
    initial, rec = run_episodes(env, policy.params, policy.learner_config, jax.random.PRNGKey(seed), episodes,
                                env_config.episode_steps, push_override=override)
    return {**summarize(initial, rec), "push_contacts": push_contacts(rec), "terms_per_step": terms_per_step(rec)}


def main(argv=None) -> int:
    configure_process()     # XLA flags, before JAX starts a backend
    p = OneLineParser(prog="python -m dhal_jax.experiments.push_probe", description=__doc__.split("\n")[0])
    p.add_argument("--variants", default=",".join(VARIANTS), help="comma-separated, of " + ", ".join(VARIANTS))
    p.add_argument("--episodes", type=int, default=32)
    p.add_argument("--seconds", type=float, default=12.0)
    p.add_argument("--scenario", default="ceramic")
    p.add_argument("--command", default=",".join(str(c) for c in DEFAULT_COMMAND), help="vx,yaw")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--checkpoint", default=None, help="run or checkpoint dir (default: the shipped policy)")
    p.add_argument("--out", default=None, help="write the JSON here too")
    p.add_argument("overrides", nargs="*", metavar="env.KEY=VALUE")
    return json_main(argv, p, probe_all)


def probe_all(args) -> dict:
    """Every variant of ``args`` probed (``probe``), with a progress line each."""
    variants = [v for v in args.variants.split(",") if v]
    for v in variants:
        variant_override(v)                       # unknown names fail before any compile
    command = parse_command(args.command)
    policy = load_skateboard_policy(args.checkpoint)
    base = parse_env_overrides(args.overrides, policy.env_config)
    env_config = scenario_config(base, args.scenario, args.seconds, None, command)
    results = {}
    for v in variants:
        results[v] = probe(policy, env_config, v, args.episodes, args.seed)
        print(f"{v}: success {results[v]['success_rate']:.2f}, falls {results[v]['falls']}, "
              f"both right feet down in {results[v]['push_contacts']['both_ground']:.0%} of push steps",
              file=sys.stderr, flush=True)
    return results


if __name__ == "__main__":
    sys.exit(main())

"""What the reward pays for holding a keyframe pose at rest, per term and phase.

The diagnosis of the first GPU run (docs/training.md, run ``paper1``): the policy stays on
the deck in the push phase too. This experiment holds each of the scene's two keyframe poses
- ``glide`` (all four feet on the deck) and ``push`` (right feet on the ground) - with the
action that targets that pose, from the matching reset, for ``--seconds`` under a fixed
command, in the MJX env without noise, randomisation or pushes, and sums every weighted
reward term (weight x expression x dt x indicator, Table II) over the push-phase and the
glide-phase steps separately.

    python -m dhal_jax.experiments.pose_rewards [--seconds 4] [--command 1.0,0.0] [env.KEY=VALUE ...]

prints JSON ``{pose: {"push_phase": {term: sum}, "glide_phase": {...}, "push_steps": n,
"glide_steps": n, "failures": n}}``; ``env.rewards.NAME=VALUE`` changes a reward weight
(e.g. the optional ``push_feet_ground``). Measured (CPU, defaults, 2026-12-13) over the 67
push-phase steps: push group 1.77 on the deck vs 2.09 in the push pose; sim2real group 2.28
vs 2.04. Bad input prints one ``error: ...`` line and exits with status 2.
"""

import functools
import sys

import jax
import jax.numpy as jnp
import numpy as np

from dhal_jax.cli import parse_command, parse_env_overrides, print_error, write_json
from dhal_jax.config_utils import ConfigError, OneLineParser, check, fields_dict, replace_checked
from dhal_jax.envs import make, robot
from dhal_jax.envs.config import EnvConfig
from dhal_jax.runtime import configure_process

#: pose -> (glide_reset_fraction selecting its keyframe at reset, joint targets held)
POSES = {"glide": (1.0, robot.GLIDE_POSE), "push": (0.0, robot.DEFAULT_POSE)}


def hold_action(pose_q) -> np.ndarray:
    """The policy action whose joint targets are ``pose_q`` (q_default + 0.25 a, a in [-3, 3])."""
    a = (np.asarray(pose_q) - robot.DEFAULT_POSE) / robot.ACTION_SCALE
    return np.clip(a, -robot.ACTION_BOUND, robot.ACTION_BOUND).astype(np.float32)


def _hold_step(env, action, state, _):
    nxt = env.step(state, action)
    return nxt, (nxt.metrics, nxt.info["phase"].push, nxt.done, nxt.info["truncation"])


def _hold(env, steps: int, action, key):
    """``steps`` control steps of ``action`` from a reset: per-step metrics, push indicator, done."""
    _, out = jax.lax.scan(functools.partial(_hold_step, env, action), env.reset(key), None, length=steps)
    return out


def pose_rewards(pose: str, seconds: float = 4.0, command=(1.0, 0.0), seed: int = 0,
                 env_config: EnvConfig = EnvConfig()) -> dict:
    """Per-term reward sums of holding ``pose`` (module docstring) in ``env_config``."""
    check(pose in POSES, f"unknown pose {pose!r}; choose one of {', '.join(POSES)}")
    check(seconds > 0, f"--seconds must be > 0, got {seconds}")
    fraction, q = POSES[pose]
    vx, yaw = command
    cfg = replace_checked(env_config, obs_noise=False, randomize=False, push_robots=False,
                          cmd_vx_range=(vx, vx), cmd_yaw_range=(yaw, yaw), glide_reset_fraction=fraction)
    env = make("skateboard", **fields_dict(cfg))
    steps = int(round(seconds / env.config.control_dt))
    hold = jax.jit(functools.partial(_hold, env, steps))
    metrics, push, done, trunc = jax.device_get(hold(jnp.asarray(hold_action(q)), jax.random.PRNGKey(seed)))
    in_push = np.asarray(push) > 0.5
    terms = sorted(k for k in metrics if k.split("/")[0] in ("glide", "push", "sim2real"))
    return {
        "push_phase": {k: float(np.sum(metrics[k][in_push])) for k in terms},
        "glide_phase": {k: float(np.sum(metrics[k][~in_push])) for k in terms},
        "push_steps": int(in_push.sum()), "glide_steps": int((~in_push).sum()),
        "failures": int(np.sum((np.asarray(done) > 0.5) & (np.asarray(trunc) < 0.5))),
    }


def main(argv=None) -> int:
    configure_process()     # XLA flags, before JAX starts a backend
    p = OneLineParser(prog="python -m dhal_jax.experiments.pose_rewards", description=__doc__.split("\n")[0])
    p.add_argument("--seconds", type=float, default=4.0)
    p.add_argument("--command", default="1.0,0.0", help="vx,yaw")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("overrides", nargs="*", metavar="env.KEY=VALUE")
    try:
        args = p.parse_args(argv)
        command = parse_command(args.command)
        env_config = parse_env_overrides(args.overrides, EnvConfig())
        results = {pose: pose_rewards(pose, args.seconds, command, args.seed, env_config) for pose in POSES}
    except ConfigError as err:
        return print_error(err)
    write_json(results, None)
    return 0


if __name__ == "__main__":
    sys.exit(main())

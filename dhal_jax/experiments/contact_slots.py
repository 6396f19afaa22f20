"""How many of MJX's contact slots touch while a policy rides: what ``env.max_contacts`` may keep.

    python -m dhal_jax.experiments.contact_slots [--episodes 32] [--seconds 20] [--seed 0]
        [--checkpoint DIR] [--limits 16,20,24] [--out F] [env.KEY=VALUE ...]

MJX builds constraint rows for every contact slot of the scene's pairs, touching or not.
``env.max_contacts`` K keeps the K most penetrating slots; a slot that does not touch
contributes a zero row, so the world is unchanged while at most K slots touch. This runs
the policy (default: the shipped one) in its training world (its env config, domain
randomisation and command ranges, every slot kept whatever its ``max_contacts``; ``env.``
overrides change it, e.g. ``env.scene=course``) and reports the distribution of the env's
``touching_contacts`` (the most slots that touched in one physics substep of a control
step) over the live steps: a histogram, the 99.9th percentile and the maximum, and for each
K of ``--limits`` the share of steps that reach K (where MJX could drop a touching contact),
with the constraint rows and XLA's operation count of one ``mjx.step`` at that K
(``physics_cost.step_cost``: counts, not times). The evaluation scenarios report their own
maximum (``max_touching_contacts`` in ``dhal_jax.eval``'s JSON). Bad input prints one
``error: ...`` line and exits with status 2.
"""

import dataclasses
import sys

import jax
import numpy as np

from dhal_jax.cli import json_main, load_skateboard_policy, parse_env_overrides
from dhal_jax.config_utils import OneLineParser, check
from dhal_jax.eval import alive_mask, check_episodes
from dhal_jax.experiments.physics_cost import step_cost
from dhal_jax.rollout import cached_env, run_episodes
from dhal_jax.runtime import configure_process


def parse_limits(text: str) -> list:
    try:
        limits = sorted({int(v) for v in text.split(",") if v.strip()})
    except ValueError:
        limits = []
    check(bool(limits) and limits[0] >= 1, f"--limits must be comma-separated integers >= 1, got {text!r}")
    return limits


def touching_report(touching: np.ndarray, limits) -> dict:
    """Histogram, p99.9, max and the share of steps at each limit of ``touching`` (1-D counts)."""
    counts = np.bincount(touching.astype(int), minlength=1)
    return {"steps": int(touching.size), "histogram": {int(k): int(n) for k, n in enumerate(counts) if n},
            "p99.9": float(np.percentile(touching, 99.9)) if touching.size else None,
            "max": int(touching.max(initial=0)),
            "share_at_limit": {int(k): float(np.mean(touching >= k)) if touching.size else None for k in limits}}


def measure(args) -> dict:
    check_episodes(args.episodes)
    check(args.seconds > 0, f"--seconds must be > 0, got {args.seconds}")
    limits = parse_limits(args.limits)
    policy = load_skateboard_policy(args.checkpoint)
    cfg = parse_env_overrides(args.overrides, policy.env_config)
    cfg = dataclasses.replace(cfg, episode_length_s=args.seconds, max_contacts=0)
    full = step_cost(cfg)
    check(limits[-1] < full["contacts"], f"--limits must stay below the scene's {full['contacts']} contact slots, "
                                         f"got {limits[-1]}")
    env = cached_env("skateboard", cfg)
    _, rec = run_episodes(env, policy.params, policy.learner_config, jax.random.PRNGKey(args.seed),
                          args.episodes, cfg.episode_steps)
    touching = rec["touching_contacts"][alive_mask(rec["done"])]
    costs = {k: step_cost(dataclasses.replace(cfg, max_contacts=k)) for k in limits}
    return {"policy": str(args.checkpoint or "dhal_jax/assets/policy"), "iteration": int(policy.iteration),
            "scene": cfg.scene, "overrides": args.overrides, "episodes": args.episodes, "seconds": args.seconds,
            "seed": args.seed, "backend": jax.default_backend(), "touching": touching_report(touching, limits),
            "cost": {"all": full, **{str(k): c for k, c in costs.items()}}}


def parser():
    p = OneLineParser(prog="python -m dhal_jax.experiments.contact_slots", description=__doc__.split("\n")[0])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--checkpoint", default=None, help="run dir or checkpoint dir (default: the shipped policy)")
    p.add_argument("--episodes", type=int, default=32)
    p.add_argument("--seconds", type=float, default=20.0)
    p.add_argument("--limits", default="16,20,24", help="values of env.max_contacts to report")
    p.add_argument("--out", default=None, help="write the JSON here too")
    p.add_argument("overrides", nargs="*", metavar="env.KEY=VALUE", help="changes to the policy's env config")
    return p


def main(argv=None) -> int:
    configure_process()     # XLA flags, before JAX starts a backend
    return json_main(argv, parser(), measure)


if __name__ == "__main__":
    sys.exit(main())

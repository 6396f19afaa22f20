"""A policy's own rides, measured against the eval's detachment and abrupt-motion criteria
(``dhal_jax.criteria``; paper Sec. V, Table III caption): where the thresholds come from.

    python -m dhal_jax.experiments.criteria_stats [--scenario ceramic,disturbance,slope,step,uneven]
        [--episodes 16] [--seconds 20] [--seed 0] [--checkpoint DIR] [--out F]

Runs each scenario as ``dhal_jax.eval`` does (default: the shipped policy) and reports, per
scenario, the criteria's signals (``criteria.signals``) on the live steps of the *rides*
(episodes without a fall), of the falling episodes before their last ``FALL_WINDOW_S`` and
in that window: per-step percentiles (50, 99, 99.9) and maxima, the rides' per-episode
maxima (sorted) and the longest runs (s) of the held conditions; then the episodes each
criterion fails at the current thresholds (``criteria.Criteria``). Bad input prints one ``error: ...`` line and
exits with status 2.
"""

import dataclasses
import sys

import jax
import numpy as np

from dhal_jax import criteria
from dhal_jax.cli import base_parser, json_main, load_skateboard_policy, parse_command
from dhal_jax.eval import alive_mask, check_episodes, episode_metrics, scenario_config, scenario_list
from dhal_jax.rollout import cached_env, run_episodes
from dhal_jax.runtime import configure_process

DEFAULT_SCENARIOS = "ceramic,disturbance,slope,step,uneven"
#: The stretch before a failure termination reported apart from the rides (s).
FALL_WINDOW_S = 0.5
#: Signals with a threshold on their value (the others are counts held for a time).
VALUED = ("deck_tilt", "trunk_deck_distance", "trunk_angvel", "trunk_accel")


def _spread(values: np.ndarray) -> dict:
    if values.size == 0:
        return {}
    p50, p99, p999 = np.percentile(values, [50, 99, 99.9])
    return {"p50": round(float(p50), 3), "p99": round(float(p99), 3), "p99.9": round(float(p999), 3),
            "max": round(float(values.max()), 3)}


def held_conditions(s: dict) -> dict:
    """The conditions that criteria hold for a time, (N, T) bool each."""
    c = criteria.Criteria()
    return {"wheels_below_min": s["wheels_down"] < c.min_wheels_down, "no_wheel": s["wheels_down"] < 0.5,
            "no_free_foot_on_deck": s["free_feet_on_deck"] < 0.5}


def scenario_stats(initial: dict, rec: dict) -> dict:
    """The module docstring's report of one scenario's rollout."""
    ep = episode_metrics(initial, rec)
    alive = alive_mask(rec["done"])
    dt = float(rec["time"][0, 0])
    fell = ep["failed"]
    last = alive & (alive.sum(axis=1, keepdims=True) - np.arange(alive.shape[1]) <= round(FALL_WINDOW_S / dt))
    groups = {"rides": alive & ~fell[:, None], "falls_before_window": alive & ~last & fell[:, None],
              "fall_window": last & fell[:, None]}
    s = criteria.signals(rec)
    signals = {}
    for name in VALUED:
        x = s[name]
        signals[name] = {g: _spread(x[mask]) for g, mask in groups.items()}
        signals[name]["rides_episode_max"] = sorted(round(float(x[i][alive[i]].max()), 3)
                                                    for i in np.flatnonzero(~fell))
    runs = {name: {g: round(float(criteria.longest_run(mask & m).max(initial=0) * dt), 3)
                   for g, m in groups.items()}
            for name, mask in held_conditions(s).items()}
    return {"episodes": int(len(fell)), "falls": int(fell.sum()), "signals": signals,
            "longest_runs_s": runs,
            "criteria_failures": {k: int(n) for k, n in zip(criteria.CRITERIA, ep["criteria"].sum(axis=0))}}


def measure(args) -> dict:
    check_episodes(args.episodes)
    command = parse_command(args.command)
    scenarios = [name for part in args.scenario.split(",") for name in scenario_list(part)]
    policy = load_skateboard_policy(args.checkpoint, args.nominal)
    out = {"policy": str(args.checkpoint or "dhal_jax/assets/policy"), "iteration": int(policy.iteration),
           "episodes": args.episodes, "seconds": args.seconds, "seed": args.seed,
           "fall_window_s": FALL_WINDOW_S, "thresholds": dataclasses.asdict(criteria.Criteria()), "scenarios": {}}
    for name in scenarios:
        cfg = scenario_config(policy.env_config, name, args.seconds, args.cycle_period, command)
        env = cached_env("skateboard", cfg)
        initial, rec = run_episodes(env, policy.params, policy.learner_config, jax.random.PRNGKey(args.seed),
                                    args.episodes, cfg.episode_steps)
        out["scenarios"][name] = scenario_stats(initial, rec)
        print(f"{name}: {args.episodes} episodes, {out['scenarios'][name]['falls']} falls", file=sys.stderr, flush=True)
    return out


def parser():
    p = base_parser("python -m dhal_jax.experiments.criteria_stats", __doc__.split("\n")[0])
    p.add_argument("--scenario", default=DEFAULT_SCENARIOS, help="comma-separated scenarios (or all)")
    p.add_argument("--episodes", type=int, default=16)
    p.add_argument("--seconds", type=float, default=20.0)
    p.add_argument("--out", default=None, help="write the JSON here too")
    return p


def main(argv=None) -> int:
    configure_process()     # XLA flags, before JAX starts a backend
    return json_main(argv, parser(), measure)


if __name__ == "__main__":
    sys.exit(main())

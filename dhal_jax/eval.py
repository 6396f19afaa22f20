"""Evaluate a trained policy in the paper's test scenarios (paper Sec. V, success-rate table).

    python -m dhal_jax.eval --checkpoint RUN --scenario all --episodes 10 --seed 0 --out eval.json

The policy runs deterministically (argmax mode, Beta mean) for one episode per env, with
sensor noise on and a fixed command (default vx 1.0 m/s, yaw 0). Without ``--checkpoint`` it
evaluates the shipped policy (``dhal_jax/assets/policy/``). Scenarios (``SCENARIOS``) are env
configs on top of the policy's training config, with its domain randomisation (masses, COM,
friction, motor strength, delay) as trained and no random pushes except where the scenario
sets them; ``--nominal`` turns the randomisation off (nominal robot and floor); trailing
``env.KEY=VALUE`` arguments change the policy's env config under the scenario's settings
(e.g. ``env.sim_dt=0.01 env.decimation=2``, a coarser world at the same control rate):

    ceramic      flat ground (``mjcf/scene_flat.xml``, whatever scene the policy trained in),
                 the training config's friction range and rolling force
    carpet       flat, friction 2.0 and a 10 N rolling resistance on the deck (the paper's
                 rolling force, lower bound, turned against the motion: rolling_sign -1):
                 a grippy floor on which the board rolls worse
    disturbance  ceramic with random trunk-velocity kicks (+-0.5 m/s) every 3 s
    slope, step, uneven   the scene files ``mjcf/scene_<name>.xml``

Per episode (``episode_metrics``): success as in the paper (Sec. V, Table III caption) = at
least one full board-down and board-up cycle, more than 5 m travelled (the reach: the
farthest point from the start, so that rolling back and forth at the foot of the ramp does not
count as traversal), no failure
termination, no detachment from the board and no abrupt motion (``dhal_jax.criteria``: board
tipped, wheels off the ground, board lifted, trunk far from the deck, robot off the board;
trunk angular-velocity and acceleration spikes). ``summarize`` aggregates a scenario:
success_rate, success_ci95 (its 95 % Wilson interval, ``dhal_jax.stats``), outcomes (each
episode's success as a "1"/"0" string in episode order: the same ``--seed`` starts the same
episodes, so two evaluations pair up), episodes, mean_distance (path length), mean_reach,
glide_feet_on_board_frac
(share of glide-phase steps with >= 3 feet on the board), push_vel_tracking_error (mean
|v_xy - command| in push phase, m/s), push_foot_off_board_frac (share of push-phase steps with FR or RR off the deck: how
often it pushes), falls, fall_causes (falls per cause, ``FALL_CAUSES``: the termination
conditions of ``envs.termination`` and a physics fault; one fall can have several),
detachments and detachment_causes, abrupt_motions and abrupt_causes (episodes per
``criteria`` criterion), failed_conditions (episodes failing each of ``SUCCESS_CONDITIONS``),
mode_alignment (share of glide-phase steps in the dominant glide mode plus
push-phase steps outside it; also per phase), glide_mode_by_support (share of steps in the
dominant glide mode per support state of the right feet, ``support_states``), mean board
cycles and max_touching_contacts (the most contact slots that touched in one physics
substep, the env's ``touching_contacts``; None in C MuJoCo); the command line adds the
``seed``. Bad input prints one ``error: ...`` line and exits with status 2.
"""

import argparse
import functools
import sys
import time

import jax
import numpy as np

from dhal_jax import criteria, stats
from dhal_jax.cli import (DEFAULT_COMMAND, base_parser, json_main, load_skateboard_policy, parse_command,
                          parse_env_overrides)
from dhal_jax.config_utils import check, replace_checked
from dhal_jax.envs import robot
from dhal_jax.envs.termination import CAUSES
from dhal_jax.io.metrics import RateMeter, format_duration
from dhal_jax.runtime import configure_process

SCENARIOS = ("ceramic", "carpet", "disturbance", "slope", "step", "uneven")
SUCCESS_DISTANCE = 5.0      # m (paper: "more than 5 meters")
MIN_HOLD_STEPS = 5          # a board state counts once held this many control steps (0.1 s)
RIGHT_FEET = [robot.LEGS.index("FR"), robot.LEGS.index("RR")]
#: Names of the last axis of a rollout's ``failure_causes`` (``rollout.FAILURE_METRICS``).
FALL_CAUSES = CAUSES + ("physics_fault",)

_SCENARIO_OVERRIDES = {     # ceramic, carpet, disturbance: flat whatever scene the policy trained in
    "ceramic": dict(scene="flat"),
    "carpet": dict(scene="flat", randomize=True, randomize_friction=True, friction_range=(2.0, 2.0),
                   rolling_friction=True, rolling_sign=-1.0,
                   randomize_rolling_force=True, rolling_force_range=(10.0, 10.0)),
    "disturbance": dict(scene="flat", push_robots=True, push_interval_s=3.0, push_max_vel=0.5),
    "slope": dict(scene="slope"),
    "step": dict(scene="step"),
    "uneven": dict(scene="uneven"),
}


def scenario_config(base, scenario: str, seconds=None, cycle_period=None, command=DEFAULT_COMMAND):
    """The EnvConfig of ``scenario`` on top of the policy's training config ``base``."""
    check(scenario in SCENARIOS, f"unknown scenario {scenario!r}; choose one of "
                                 f"{', '.join(SCENARIOS + ('all',))}")
    seconds = base.episode_length_s if seconds is None else float(seconds)
    check(seconds > 0, f"--seconds must be > 0, got {seconds}")
    vx, yaw = (float(c) for c in command)
    overrides = dict(push_robots=False, obs_noise=True,
                     cmd_vx_range=(vx, vx), cmd_yaw_range=(yaw, yaw),
                     cmd_resample_s=seconds + 1.0, episode_length_s=seconds,
                     cycle_period_s=base.cycle_period_s if cycle_period is None else float(cycle_period))
    overrides.update(_SCENARIO_OVERRIDES[scenario])
    if overrides.get("randomize") and not base.randomize:   # nominal base: only what the scenario sets
        overrides.update(randomize_mass=False, randomize_com=False, randomize_motor_strength=False,
                         randomize_delay=False)
    return replace_checked(base, **overrides)


def alive_mask(done: np.ndarray) -> np.ndarray:
    """Steps before (not including) the first ``done``; (N, T) bool."""
    return np.cumsum(done > 0.5, axis=-1) == 0


def _held_states(labels: np.ndarray, min_hold: int) -> list:
    """Board states (+1 on, -1 off) held >= ``min_hold`` steps, consecutive repeats merged."""
    out = []
    start = 0
    for i in range(1, len(labels) + 1):
        if i == len(labels) or labels[i] != labels[start]:
            if labels[start] != 0 and i - start >= min_hold and (not out or out[-1] != labels[start]):
                out.append(int(labels[start]))
            start = i
    return out


def board_cycles(on_board: np.ndarray, min_hold: int = MIN_HOLD_STEPS) -> int:
    """Full board-down + board-up cycles in one episode's on-board flags (T, 4).

    On = >= 3 feet on the deck (glide); off = both right feet (FR, RR) off it (push).
    A cycle is a change on -> off -> on or off -> on -> off: ``transitions // 2``.
    """
    count = on_board.sum(-1)
    off = (on_board[:, RIGHT_FEET] < 0.5).all(-1)
    labels = np.where(count >= 3, 1, np.where(off, -1, 0))
    return max(len(_held_states(labels, min_hold)) - 1, 0) // 2


#: The paper's success conditions, each failed by some episodes (``failed_conditions``).
SUCCESS_CONDITIONS = ("board_cycle", "distance", "fall", "detachment", "abrupt_motion")


def episode_metrics(initial: dict, rec: dict) -> dict:
    """Per-episode arrays (N,) of a rollout's records (``dhal_jax.rollout``, shapes (N, T, ...))."""
    alive = alive_mask(rec["done"])
    n = alive.shape[0]
    xy = np.concatenate([initial["base_pos"][:, None, :2], rec["base_pos"][..., :2]], axis=1)
    steps = np.linalg.norm(np.diff(xy, axis=1), axis=-1)
    distance = np.sum(np.where(alive, steps, 0.0), axis=1)
    # the farthest the robot got from its start: rolling back and forth at the foot of a ramp
    # adds path length, not traversal
    offsets = np.linalg.norm(xy[:, 1:] - xy[:, :1], axis=-1)
    reach = np.max(np.where(alive, offsets, 0.0), axis=1)
    first_done = np.argmax(rec["done"] > 0.5, axis=1)
    ended = (rec["done"] > 0.5).any(axis=1)
    failed = ended & (rec["truncation"][np.arange(n), first_done] < 0.5)
    cycles = np.array([board_cycles(rec["foot_board_contact"][i][alive[i]]) for i in range(n)])
    tripped = criteria.failures(rec, alive)
    detached = np.any([tripped[c] for c in criteria.DETACHMENT], axis=0)
    abrupt = np.any([tripped[c] for c in criteria.ABRUPT], axis=0)
    conditions = {"board_cycle": cycles < 1, "distance": reach <= SUCCESS_DISTANCE, "fall": failed,
                  "detachment": detached, "abrupt_motion": abrupt}
    success = ~np.any(list(conditions.values()), axis=0)
    causes = (rec["failure_causes"][np.arange(n), first_done] > 0.5) & failed[:, None]
    return {"success": success, "distance": distance, "reach": reach, "failed": failed, "detached": detached,
            "abrupt": abrupt, "cycles": cycles, "alive_steps": alive.sum(axis=1), "fall_causes": causes,
            "criteria": np.stack([tripped[c] for c in criteria.CRITERIA], axis=-1),
            "failed_conditions": np.stack([conditions[c] for c in SUCCESS_CONDITIONS], axis=-1)}


def _counts(names, ep: dict) -> dict:
    """Episodes failing each criterion of ``names`` (a part of ``criteria.CRITERIA``)."""
    return {c: int(ep["criteria"][:, criteria.CRITERIA.index(c)].sum()) for c in names}


def _ratio(num, den) -> float | None:
    return float(num) / float(den) if den else None


def support_states(rec: dict) -> dict:
    """Masks (N, T) of how the pushing feet are supported, whatever the phase: ``deck`` (all
    four feet on it), ``ground`` (FR or RR on the ground) and ``air`` (the rest: a foot off
    the deck, no right foot on the ground). The automaton's modes are dynamics regimes, so
    this says which contact states share the glide mode."""
    deck = rec["foot_board_contact"].sum(-1) >= 4
    ground = (rec["foot_ground_contact"][..., RIGHT_FEET] > 0.5).any(-1)
    return {"deck": deck, "ground": ground & ~deck, "air": ~deck & ~ground}


def summarize(initial: dict, rec: dict) -> dict:
    """Scenario summary (module docstring) of a rollout with one episode per env."""
    ep = episode_metrics(initial, rec)
    alive = alive_mask(rec["done"])
    glide = alive & (rec["glide_indicator"] > 0.5)
    push = alive & (rec["push_indicator"] > 0.5)
    feet_on = rec["foot_board_contact"].sum(-1) >= 3
    pushing_foot_off = (rec["foot_board_contact"][..., RIGHT_FEET] < 0.5).any(-1)
    vel_err = np.linalg.norm(rec["base_linvel_body"][..., :2] - rec["command"][..., :2], axis=-1)
    mode = rec["mode"]
    num_modes = rec["mode_probs"].shape[-1]
    dominant = int(np.argmax(np.bincount(mode[glide], minlength=num_modes))) if glide.any() else None
    in_glide = (mode == dominant) if dominant is not None else np.zeros_like(glide)
    glide_hits, push_hits = (glide & in_glide).sum(), (push & ~in_glide).sum()
    return {
        "success_rate": float(ep["success"].mean()),
        "success_ci95": list(stats.wilson(int(ep["success"].sum()), len(ep["success"]))),
        "outcomes": "".join("1" if s else "0" for s in ep["success"]),
        "episodes": int(len(ep["success"])),
        "mean_distance": float(ep["distance"].mean()),
        "mean_reach": float(ep["reach"].mean()),
        "glide_feet_on_board_frac": _ratio((glide & feet_on).sum(), glide.sum()),
        "push_vel_tracking_error": float(vel_err[push].mean()) if push.any() else None,
        "push_foot_off_board_frac": _ratio((push & pushing_foot_off).sum(), push.sum()),
        "falls": int(ep["failed"].sum()),
        "fall_causes": {c: int(n) for c, n in zip(FALL_CAUSES, ep["fall_causes"].sum(axis=0))},
        "detachments": int(ep["detached"].sum()),
        "detachment_causes": _counts(criteria.DETACHMENT, ep),
        "abrupt_motions": int(ep["abrupt"].sum()),
        "abrupt_causes": _counts(criteria.ABRUPT, ep),
        "failed_conditions": {c: int(n) for c, n in zip(SUCCESS_CONDITIONS, ep["failed_conditions"].sum(axis=0))},
        "mean_board_cycles": float(ep["cycles"].mean()),
        "mode_alignment": _ratio(glide_hits + push_hits, glide.sum() + push.sum()),
        "mode_alignment_glide": _ratio(glide_hits, glide.sum()),
        "mode_alignment_push": _ratio(push_hits, push.sum()),
        "dominant_glide_mode": dominant,
        "glide_mode_by_support": {k: _ratio((alive & m & in_glide).sum(), (alive & m).sum())
                                  for k, m in support_states(rec).items()},
        "mean_episode_s": float(ep["alive_steps"].mean() * rec["time"][0, 0]),  # time[0] = dt
        "max_touching_contacts": (int(rec["touching_contacts"][alive].max(initial=0))
                                  if "touching_contacts" in rec else None),
    }


def check_episodes(episodes: int) -> None:
    """ConfigError unless ``episodes`` (an evaluation's batch of episodes) is >= 1."""
    check(episodes >= 1, f"--episodes must be >= 1, got {episodes}")


class EpisodeProgress:
    """``progress(done, total)`` callback of a long evaluation: a line on stderr at most every
    ``interval`` seconds, ``slope: 320/1500 episodes | 2m10s | ETA 8m05s`` (the ETA leaves
    out the first report's time, which includes compiling)."""

    def __init__(self, scenario: str, interval: float = 30.0, stream=None):
        self.scenario, self.interval, self.stream = scenario, interval, stream
        self._start = self._last = self._printed = time.perf_counter()
        self._done = 0
        self._meter = RateMeter()

    def __call__(self, done: int, total: int) -> None:
        now = time.perf_counter()
        self._meter.update(now - self._last, max(done - self._done, 1))
        self._last, self._done = now, done
        if done < total and now - self._printed >= self.interval:
            self._printed = now
            print(f"{self.scenario}: {done}/{total} episodes | {format_duration(now - self._start)} | "
                  f"ETA {format_duration(self._meter.eta(total - done))}",
                  file=self.stream or sys.stderr, flush=True)


def evaluate(params, learner_config, base_env_config, scenario: str, episodes: int = 10,
             seed: int = 0, seconds=None, cycle_period=None, command=DEFAULT_COMMAND,
             progress=None) -> dict:
    """Summary of ``episodes`` deterministic episodes of ``scenario`` (one per env, in parallel;
    ``progress``: see ``rollout.run_episodes``)."""
    from dhal_jax.rollout import cached_env, run_episodes

    check_episodes(episodes)
    cfg = scenario_config(base_env_config, scenario, seconds, cycle_period, command)
    env = cached_env("skateboard", cfg)
    initial, rec = run_episodes(env, params, learner_config, jax.random.PRNGKey(seed), episodes,
                                cfg.episode_steps, progress=progress)
    return summarize(initial, rec)


def scenario_list(name: str) -> tuple:
    if name == "all":
        return SCENARIOS
    check(name in SCENARIOS, f"unknown scenario {name!r}; choose one of {', '.join(SCENARIOS + ('all',))}")
    return (name,)


def parser(prog: str = "python -m dhal_jax.eval") -> argparse.ArgumentParser:
    p = base_parser(prog, "Evaluate a policy in the paper's scenarios (see the module docstring).")
    p.add_argument("--scenario", default="all", help=f"one of {', '.join(SCENARIOS)} or all")
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--seconds", type=float, default=None, help="episode length (default: training)")
    p.add_argument("--out", default=None, help="write the JSON here too")
    p.add_argument("overrides", nargs="*", metavar="env.KEY=VALUE",
                   help="change the policy's env config, e.g. env.sim_dt=0.01 env.decimation=2")
    return p


def evaluate_scenarios(args, evaluate_fn) -> dict:
    """Every scenario of ``args`` evaluated with ``evaluate_fn`` (MJX or C MuJoCo)."""
    scenarios = scenario_list(args.scenario)
    command = parse_command(args.command)
    policy = load_skateboard_policy(args.checkpoint, args.nominal)
    policy = policy._replace(env_config=parse_env_overrides(args.overrides, policy.env_config))
    results = {}
    for s in scenarios:     # progress on stderr: a CPU evaluation takes minutes per scenario
        start = time.perf_counter()
        results[s] = {**evaluate_fn(policy.params, policy.learner_config, policy.env_config, s, args.episodes,
                                    args.seed, args.seconds, args.cycle_period, command,
                                    progress=EpisodeProgress(s)), "seed": args.seed}
        print(f"{s}: {args.episodes} episodes in {time.perf_counter() - start:.0f} s, "
              f"success {results[s]['success_rate']:.2f}, mean distance {results[s]['mean_distance']:.1f} m, "
              f"mean reach {results[s]['mean_reach']:.1f} m",
              file=sys.stderr, flush=True)
    return results


def run_cli(argv, arg_parser, evaluate_fn) -> int:
    """``json_main`` of ``evaluate_scenarios``: the eval and sim2sim command lines."""
    return json_main(argv, arg_parser, functools.partial(evaluate_scenarios, evaluate_fn=evaluate_fn))


def main(argv=None) -> int:
    configure_process()     # XLA flags, before JAX starts a backend
    return run_cli(argv, parser(), evaluate)


if __name__ == "__main__":
    sys.exit(main())

"""The frame of the experiment scripts under ``experiments/``: seed groups trained or resumed
by the trainer's command line, their checkpoints evaluated by the eval and sim2sim command
lines, per-seed results aggregated (the paper's curves: mean and min/max over seeds, Sec. V).

A script names its variants (``{name: [trainer overrides]}``); ``train_variants`` trains
each as one seed group (``python -m dhal_jax.train --preset P --seeds LIST --out
RUNS/<name> iterations=N ...``, ``training/seeds.py``) or resumes it (``--resume
RUNS/<name> iterations=N``), every variant for the same ``--iterations`` budget. A call
bounded by ``--train-seconds`` stops the trainer with its graceful Ctrl-C; the same command
goes on where it stopped. A group whose training diverges is marked (``diverged.json``) and
reported with its last good checkpoints. ``evaluate_groups`` runs ``python -m dhal_jax.eval``
(MJX) or ``dhal_jax.sim2sim`` (C MuJoCo) per seed and scenario, ``--jobs`` at once, and keeps
each result (``RUNS/<name>/s<seed>/<tool>/<iteration>/<scenario>.json``) across calls.
"""

import dataclasses
import datetime
import json
import os
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import NamedTuple

import jax

from dhal_jax.config import PRESETS, build_config, parse_overrides
from dhal_jax.io.files import json_lines, write_text_atomic
from dhal_jax.config_utils import ConfigError, check
from dhal_jax.eval import SCENARIOS
from dhal_jax.io.checkpoints import CheckpointError
from dhal_jax.io.plots import read_metrics
from dhal_jax.training.loop import LAUNCHES, check_matches, first_nonfinite
from dhal_jax.training.seeds import parse_seeds, seed_dir, seed_dirs

#: Evaluation tools: the module each runs and its per-seed result folder.
TOOLS = {"mjx": "dhal_jax.eval", "mujoco": "dhal_jax.sim2sim"}
#: Share of the last iterations averaged into a run's final value of a metric.
FINAL_FRACTION = 0.05
#: Children of the experiment processes: no GPU memory preallocation (several share a card).
CHILD_ENV = {"XLA_PYTHON_CLIENT_PREALLOCATE": "false"}


class ExperimentError(RuntimeError):
    """A child process failed; the message names it."""


def add_options(parser, experiment: str, seeds: str, scenarios: str) -> None:
    """The options every experiment script takes."""
    parser.add_argument("--preset", default="recipe", help="trainer preset of every variant (default recipe)")
    parser.add_argument("--seeds", default=seeds, help=f"seeds of every variant (default {seeds})")
    parser.add_argument("--iterations", type=int, default=None,
                        help="training iterations of every variant, the budget (default: the preset's)")
    parser.add_argument("--runs", default=f"runs/{experiment}", help="where the seed groups train")
    parser.add_argument("--out", default=f"docs/results/{experiment}", help="where the results go")
    parser.add_argument("--train-seconds", type=float, default=None,
                        help="stop this call's training after this many seconds, with checkpoints")
    parser.add_argument("--episodes", type=int, default=100, help="MJX evaluation episodes per scenario and seed")
    parser.add_argument("--seconds", type=float, default=None, help="evaluation episode length (default: training's)")
    parser.add_argument("--scenarios", default=scenarios,
                        help=f"comma-separated from {','.join(SCENARIOS)}, all, or none (no evaluation)")
    parser.add_argument("--jobs", type=int, default=1, help="evaluation processes at once")
    parser.add_argument("overrides", nargs="*", metavar="KEY=VALUE", help="trainer overrides of every variant")


def check_common(args, none_ok: bool) -> None:
    """Check the evaluation and time options in place; ``args.scenarios`` becomes a tuple
    (``none``, where ``none_ok``: no evaluation)."""
    names = args.scenarios.split(",")
    args.scenarios = () if none_ok and names == ["none"] else SCENARIOS if names == ["all"] else tuple(names)
    for s in args.scenarios:
        check(s in SCENARIOS, f"unknown scenario {s!r}; choose from {', '.join(SCENARIOS)}, all"
                              + (" or none" if none_ok else ""))
    check(args.jobs >= 1, f"--jobs must be >= 1, got {args.jobs}")
    check(args.episodes >= 1, f"--episodes must be >= 1, got {args.episodes}")
    check(args.seconds is None or args.seconds > 0, f"--seconds must be > 0, got {args.seconds}")
    check(args.train_seconds is None or args.train_seconds > 0,
          f"--train-seconds must be > 0, got {args.train_seconds}")


def finish_args(args, variants: dict):
    """``args`` checked and resolved (seeds, scenarios, iterations, paths); ConfigError naming
    the first problem. Every variant's config is built here, so a bad override fails before
    anything trains, and checked against the variant's runs where they exist."""
    args.seeds = parse_seeds(args.seeds)
    check_common(args, none_ok=True)
    check(args.preset in PRESETS, f"unknown preset {args.preset!r}; choose one of {', '.join(PRESETS)}")
    overrides = parse_overrides(args.overrides)
    for key, option in (("iterations", "--iterations N"), ("seed", "--seeds LIST")):
        check(key not in overrides, f"give {key} as {option}, the same for every variant")
    args.iterations = PRESETS[args.preset]["iterations"] if args.iterations is None else args.iterations
    check(args.iterations >= 1, f"--iterations must be >= 1, got {args.iterations}")
    jax.config.update("jax_platforms", "cpu")     # configs only: the accelerator is the children's
    args.configs = {}
    for name, extra in variants.items():
        try:
            cfg = build_config(args.preset, {**overrides, **parse_overrides(extra), "iterations": str(args.iterations)})
        except ValueError as err:       # ConfigError, or an unknown env name
            raise ConfigError(f"{name}: {err}") from None
        check(cfg.env_name == "skateboard" or not args.scenarios,
              f"{name} trains env {cfg.env_name!r}, which has no scenarios; pass --scenarios none")
        args.configs[name] = cfg
        args.steps_per_iteration = cfg.steps_per_iteration
    args.runs, args.out = Path(args.runs), Path(args.out)
    for name in variants:
        check_runs(args.runs / name, args, name)
    return args


def read_json(path: Path):
    return json.loads(path.read_text()) if path.is_file() else None


def checkpoint_steps(run_dir: Path) -> list:
    return sorted(int(p.name) for p in (run_dir / "checkpoints").glob("*") if p.name.isdigit())


def trained_iterations(path: Path) -> int:
    """Iterations of a run's latest checkpoint; of a seed group, the least over its seeds
    (0 without checkpoints)."""
    runs = seed_dirs(path) or [path]
    return min(max(checkpoint_steps(r), default=0) for r in runs)


def train_piece(cmd: list, run_dir: Path, seconds, log_name: str) -> int:
    """Run the trainer command ``cmd`` for at most ``seconds`` (then its graceful SIGINT, which
    checkpoints); one line per piece in ``run_dir/log_name`` (start, seconds, iterations
    from/to, exit, the trainer command). Returns its exit status (130: stopped by the bound)."""
    first = trained_iterations(run_dir) if run_dir.exists() else 0
    t0, started = time.monotonic(), datetime.datetime.now(datetime.timezone.utc)
    proc = subprocess.Popen(cmd)
    try:
        proc.wait(timeout=seconds)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGINT)
        proc.wait()
    if run_dir.is_dir():
        with open(run_dir / log_name, "a") as f:
            f.write(json.dumps({"started": started.isoformat(timespec="seconds"),
                                "seconds": round(time.monotonic() - t0, 1), "from_iteration": first,
                                "to_iteration": trained_iterations(run_dir), "exit": proc.returncode,
                                "trainer": shlex.join(["python", *cmd[1:]])}) + "\n")
    return proc.returncode


def check_runs(group: Path, args, name: str) -> None:
    """ConfigError unless the seed group ``group`` of variant ``name``, where it exists, holds
    ``args.seeds`` trained with the variant's config (all but the resumable fields)."""
    dirs = seed_dirs(group)
    if not dirs:
        return
    found = tuple(int(d.name[1:]) for d in dirs)
    check(found == tuple(sorted(args.seeds)), f"{group} holds seeds {','.join(map(str, found))}, "
          f"not {','.join(map(str, args.seeds))}; pick another --runs")
    try:
        check_matches(dataclasses.replace(args.configs[name], seed=found[0]), read_json(dirs[0] / "config.json"))
    except CheckpointError as err:
        raise ConfigError(f"{group} was started with another config ({err}); pick another --runs") from None


def trainer_command(group: Path, args, extra: list) -> list:
    """Start the seed group ``group`` (variant overrides ``extra``) or resume it, to ``args.iterations``."""
    cmd = [sys.executable, "-m", "dhal_jax.train"]
    if seed_dirs(group):
        return cmd + ["--resume", str(group), f"iterations={args.iterations}"]
    return cmd + ["--preset", args.preset, "--seeds", ",".join(map(str, args.seeds)), "--out", str(group),
                  f"iterations={args.iterations}", *extra, *args.overrides]


def diverged(group: Path) -> bool:
    """True when a seed's last metrics record holds a non-finite value (the trainer stopped
    there, ``training.loop.TrainingDiverged``)."""
    return any(recs and first_nonfinite(recs[-1:]) is not None for recs in seed_metrics(group))


def train_variants(args, variants: dict) -> bool:
    """Train or resume every variant's seed group to ``args.iterations`` (``--train-seconds``
    bounds the whole call); True when every group is done or diverged."""
    deadline = None if args.train_seconds is None else time.monotonic() + args.train_seconds
    for name, extra in variants.items():
        group = args.runs / name
        if (group / "diverged.json").is_file() or trained_iterations(group) >= args.iterations:
            continue
        left = None if deadline is None else deadline - time.monotonic()
        if left is not None and left <= 0:
            break
        status = train_piece(trainer_command(group, args, extra), group, left, "pieces.jsonl")
        if status == 1 and diverged(group):     # TrainingDiverged: the last good checkpoints stay
            (group / "diverged.json").write_text(json.dumps({"iteration": trained_iterations(group)}) + "\n")
            print(f"{name}: training diverged at iteration {trained_iterations(group)}; reported as diverged")
        elif status not in (0, 130):
            raise ExperimentError(f"training {name} failed (exit {status})")
    todo = [n for n in variants if not (args.runs / n / "diverged.json").is_file()
            and trained_iterations(args.runs / n) < args.iterations]
    for name in todo:
        print(f"{name}: iteration {trained_iterations(args.runs / name)}/{args.iterations}")
    if todo:
        print("run the same command again to go on")
    return not todo


class EvalTask(NamedTuple):
    tool: str           # a key of TOOLS
    checkpoint: Path
    scenario: str
    episodes: int
    seconds: object     # float or None (the training episode length)
    out: Path


def run_evaluations(tasks: list, jobs: int) -> None:
    """Run every task whose ``out`` does not exist yet, ``jobs`` processes at once."""
    todo = [t for t in tasks if not t.out.is_file()]
    env = {**os.environ, **CHILD_ENV}
    running = []
    while todo or running:
        while todo and len(running) < jobs:
            t = todo.pop(0)
            t.out.parent.mkdir(parents=True, exist_ok=True)
            cmd = [sys.executable, "-m", TOOLS[t.tool], "--checkpoint", str(t.checkpoint), "--scenario", t.scenario,
                   "--episodes", str(t.episodes), "--seed", "0", "--out", str(t.out)]
            if t.seconds:
                cmd += ["--seconds", str(t.seconds)]
            running.append((t, subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL)))
        t, proc = running.pop(0)
        if proc.wait() != 0:
            raise ExperimentError(f"{t.tool} evaluation of {t.checkpoint} in {t.scenario} failed "
                                  f"(exit {proc.returncode})")


def evaluate_groups(args, variants, episodes: dict) -> dict:
    """``{variant: {tool: {scenario: [summary or None per seed]}}}`` of every seed's latest
    checkpoint in ``args.scenarios``, for each tool in ``episodes`` (``{tool: episodes}``);
    None for a seed without a checkpoint."""
    tasks, outs = [], {}
    for name in variants:
        for seed in args.seeds:
            run = seed_dir(args.runs / name, seed)
            it = max(checkpoint_steps(run), default=0)
            for tool, n in episodes.items():
                for s in args.scenarios:
                    out = run / tool / str(it) / f"{s}.json" if it else None
                    outs.setdefault((name, tool, s), []).append(out)
                    if out is not None:
                        tasks.append(EvalTask(tool, run, s, n, args.seconds, out))
    run_evaluations(tasks, args.jobs)
    results = {name: {tool: {} for tool in episodes} for name in variants}
    for (name, tool, s), paths in outs.items():
        results[name][tool][s] = [read_json(p)[s] if p is not None else None for p in paths]
    return results


def spread(values) -> dict:
    """Mean, min and max over seeds (None entries, e.g. no checkpoint, left out) and the values."""
    have = [v for v in values if v is not None]
    stats = {"mean": sum(have) / len(have), "min": min(have), "max": max(have)} if have else \
        {"mean": None, "min": None, "max": None}
    return {**stats, "per_seed": list(values)}


def seed_metrics(group: Path) -> list:
    """Each seed's metrics.jsonl records (by seed)."""
    return [read_metrics(d / "metrics.jsonl") if (d / "metrics.jsonl").is_file() else [] for d in seed_dirs(group)]


def seed_curve(group: Path, key: str, points: int = 250) -> dict:
    """Mean, min and max of ``key`` over the seeds per iteration (the iterations every seed
    logged), at most ``points`` of them (evenly strided)."""
    per_seed = [{r["iteration"]: r[key] for r in recs if key in r} for recs in seed_metrics(group)]
    common = sorted(set.intersection(*(set(p) for p in per_seed))) if per_seed else []
    common = common[::max(1, len(common) // points)] if common else []
    rows = [[p[i] for p in per_seed] for i in common]
    return {"iteration": common, "mean": [sum(r) / len(r) for r in rows],
            "min": [min(r) for r in rows], "max": [max(r) for r in rows]}


def final_value(group: Path, key: str) -> dict:
    """``spread`` over seeds of each seed's mean ``key`` over its last ``FINAL_FRACTION`` of iterations."""
    values = []
    for recs in seed_metrics(group):
        xs = [r[key] for r in recs if key in r]
        tail = xs[-max(1, round(FINAL_FRACTION * len(xs))):] if xs else []
        values.append(sum(tail) / len(tail) if tail else None)
    return spread(values)


def budget(args, variants: dict) -> dict:
    """The training budget, the same for every variant, and what each one reached."""
    return {"preset": args.preset, "iterations": args.iterations, "seeds": list(args.seeds),
            "env_steps_per_seed": args.steps_per_iteration * args.iterations, "overrides": list(args.overrides),
            "variants": {n: list(extra) for n, extra in variants.items()},
            "iterations_trained": {n: trained_iterations(args.runs / n) for n in variants},
            "diverged": [n for n in variants if (args.runs / n / "diverged.json").is_file()]}


def card() -> str:
    """The devices the children compute on (a subprocess: this process keeps no GPU memory)."""
    code = "from dhal_jax.runtime import device_description; print(device_description())"
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env={**os.environ, **CHILD_ENV}).stdout.strip()


def training_cards(paths) -> list:
    """The distinct devices that trained the runs under ``paths`` (run directories or seed
    groups), from their ``launches.jsonl``, in the order they first trained."""
    cards = []
    for path in paths:
        for run in seed_dirs(path) or [Path(path)]:
            launches = Path(run) / LAUNCHES
            for _, line in json_lines(launches) if launches.is_file() else []:
                if isinstance(line, dict) and line.get("devices") and line["devices"] not in cards:
                    cards.append(line["devices"])
    return cards


def provenance(script: str, runs) -> dict:
    """Where the results came from: the cards that trained ``runs`` (``training_cards``), the
    card that evaluated them (this call's), the date and the command."""
    return {"training_cards": training_cards(runs), "eval_card": card(),
            "date": datetime.date.today().isoformat(), "command": f"python {script} " + " ".join(sys.argv[1:])}


def mean_range(stats: dict) -> str:
    """``"mean [min, max]"`` of a ``spread``; ``-`` without values."""
    if stats["mean"] is None:
        return "-"
    return f"{stats['mean']:.4g} [{stats['min']:.4g}, {stats['max']:.4g}]"


def percent(stats: dict) -> str:
    """``"mean [min, max]"`` of a ``spread`` of rates, in %; ``-`` without values."""
    if stats["mean"] is None:
        return "-"
    return f"{100 * stats['mean']:.0f} [{100 * stats['min']:.0f}, {100 * stats['max']:.0f}]"


def markdown_table(header: list, rows: list) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + " --- |" * len(header)]
    return "\n".join(lines + ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]) + "\n"


def write_results(out: Path, results: dict, table: str) -> None:
    """``out/results.json`` and ``out/results.md`` (the table); prints the table and where
    the results are."""
    out.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out / "results.json", json.dumps(results, indent=2) + "\n")
    write_text_atomic(out / "results.md", table)
    print(table, end="")
    print(f"results: {out / 'results.json'}")


def main_frame(parse, body) -> int:
    """Parse with ``parse(argv)`` and run ``body(args)``; bad input: one line, status 2; a
    failed child: one line, status 1."""
    try:
        args = parse()
    except ConfigError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    try:
        return body(args)
    except (ConfigError, ExperimentError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 1

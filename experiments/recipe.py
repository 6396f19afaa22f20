"""The recipe, end to end: train (or resume), evaluate in the six scenarios, write results.

    python experiments/recipe.py --seed 0                      # runs/recipe_rough_s0, the default preset
    python experiments/recipe.py --seed 1 --train-seconds 480  # stop training after 8 min ...
    python experiments/recipe.py --seed 1 --train-seconds 480  # ... and run it again to go on
    python experiments/recipe.py --preset smoke --episodes 1 --seconds 2 --scenarios ceramic \\
        iterations=2                                           # the whole pipeline on a laptop

Each call picks up where the last one stopped, so a run survives being cut into short,
preemptible pieces: the trainer resumes from its latest checkpoint (``--resume``), each
finished scenario's evaluation (``eval/<scenario>.json``) is kept, and a piece cut by
``--train-seconds`` stops with a checkpoint (the trainer's graceful SIGINT). When training is
done it evaluates each scenario (``python -m dhal_jax.eval --episodes 100 --seed 0``, the
paper's success definition, Sec. V), draws the reward-group curves
(``training_curves.png``) and writes ``results.json``: per-scenario success (with its 95 %
interval) beside the paper's real-robot row (Table III), the recipe's targets and whether
each is met, trainer wall clock summed over every piece (compiles included), env steps, the
cards that trained the run (its ``launches.jsonl``) and the card that evaluated it, the date
and the command.
``key=value`` overrides go to the trainer when the run starts (they are then part of its
``config.json``; a resume takes the saved config).
"""

import json
import subprocess
import sys
from pathlib import Path

from dhal_jax.config import DEFAULT_PRESET
from dhal_jax.config_utils import ConfigError, OneLineParser
from dhal_jax.experiments import campaign
from dhal_jax.experiments.campaign import SCENARIOS, read_json, trained_iterations
from dhal_jax.io.files import check_writable, json_lines, write_text_atomic

#: Paper Table III, DHAL on the real robot (success %).
PAPER_REAL = {"ceramic": 100, "carpet": 100, "disturbance": 100, "slope": 80, "step": 100, "uneven": 60}
#: What the recipe must reach (success %): above the paper's real-robot row.
TARGETS = {"ceramic": 95, "carpet": 95, "disturbance": 95, "slope": 85, "step": 90, "uneven": 65}
#: Mode alignment target: one mode holds >= 80 % of glide steps and <= 20 % of push steps.
GLIDE_MODE_MIN, PUSH_IN_GLIDE_MODE_MAX = 0.80, 0.20


def parse_args(argv):
    p = OneLineParser(prog="python experiments/recipe.py", description=__doc__.split("\n\n")[0])
    p.add_argument("--preset", default=DEFAULT_PRESET, help=f"trainer preset of a new run (default {DEFAULT_PRESET})")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=None, help="run directory (default runs/<preset>_s<seed>)")
    p.add_argument("--train-seconds", type=float, default=None,
                   help="stop this piece's training after this many seconds, with a checkpoint")
    p.add_argument("--episodes", type=int, default=100, help="evaluation episodes per scenario")
    p.add_argument("--seconds", type=float, default=None, help="evaluation episode length (default: training's)")
    p.add_argument("--scenarios", default="all", help=f"comma-separated, from {', '.join(SCENARIOS)}, or all")
    p.add_argument("--jobs", type=int, default=1, help="evaluation processes at once (a GPU runs several)")
    p.add_argument("overrides", nargs="*", metavar="KEY=VALUE", help="trainer overrides of a new run")
    args = p.parse_args(argv)
    campaign.check_common(args, none_ok=False)
    args.out = Path(args.out or f"runs/{args.preset}_s{args.seed}")
    check_writable(args.out, folder=True)
    return args


def train_piece(args) -> int:
    """Start or resume the trainer; returns its exit status (0 done, 130 stopped by the bound)."""
    cmd = [sys.executable, "-m", "dhal_jax.train"]
    if (args.out / "config.json").is_file():
        cmd += ["--resume", str(args.out)]
    else:
        cmd += ["--preset", args.preset, "--out", str(args.out), f"seed={args.seed}", *args.overrides]
    return campaign.train_piece(cmd, args.out, args.train_seconds, "recipe_pieces.jsonl")


def evaluate(args) -> dict:
    """Each scenario's eval JSON (kept across pieces), ``--jobs`` processes at once."""
    out_dir = args.out / "eval"
    tasks = [campaign.EvalTask("mjx", args.out, s, args.episodes, args.seconds, out_dir / f"{s}.json")
             for s in args.scenarios]
    campaign.run_evaluations(tasks, args.jobs)
    return {s: read_json(out_dir / f"{s}.json")[s] for s in args.scenarios}


def summary(args, evals: dict) -> dict:
    cfg = read_json(args.out / "config.json")
    pieces = [piece for _, piece in json_lines(args.out / "recipe_pieces.jsonl")]    # a kill may cut the last
    iterations = trained_iterations(args.out)
    table = {}
    for s, r in evals.items():
        success = 100.0 * r["success_rate"]
        ci = r.get("success_ci95")      # None in evaluations written before it was reported
        table[s] = {"success": success, "success_ci95": ci and [100.0 * x for x in ci],
                    "target": TARGETS[s], "met": success >= TARGETS[s],
                    "paper_real_robot": PAPER_REAL[s], "mean_distance": r["mean_distance"],
                    "mean_reach": r.get("mean_reach"),      # None in evaluations written before it
                    "falls": r["falls"], "fall_causes": r["fall_causes"]}
    ceramic = evals.get("ceramic")
    modes = None
    if ceramic and ceramic.get("mode_alignment_glide") is not None:
        glide, push_in = ceramic["mode_alignment_glide"], 1.0 - ceramic["mode_alignment_push"]
        modes = {"glide_steps_in_glide_mode": glide, "push_steps_in_glide_mode": push_in,
                 "met": glide >= GLIDE_MODE_MIN and push_in <= PUSH_IN_GLIDE_MODE_MAX}
    return {"preset": cfg["preset"], "seed": cfg["seed"], "run": str(args.out),
            "iterations": iterations, "env_steps": iterations * cfg["num_envs"] * cfg["num_steps"],
            "trainer_wall_clock_s": round(sum(p["seconds"] for p in pieces), 1), "pieces": len(pieces),
            **campaign.provenance("experiments/recipe.py", [args.out]),
            "eval": {"episodes": args.episodes, "seed": 0, "seconds": args.seconds},
            "scenarios": table, "modes": modes,
            "all_met": all(t["met"] for t in table.values()) and bool(modes and modes["met"])}


def main(argv=None) -> int:
    try:
        args = parse_args(argv)
    except ConfigError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    status = train_piece(args)
    cfg = read_json(args.out / "config.json")
    if cfg is None:
        return status or 1
    done = trained_iterations(args.out)
    if status == 130 or done < cfg["iterations"]:
        print(f"training at iteration {done}/{cfg['iterations']}: run the same command again to go on")
        return 0 if status in (0, 130) else status
    if status != 0:
        return status
    try:
        evals = evaluate(args)
    except campaign.ExperimentError as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    subprocess.run([sys.executable, "-m", "dhal_jax.io.plots", str(args.out)], check=True,
                   stdout=subprocess.DEVNULL)
    results = summary(args, evals)
    write_text_atomic(args.out / "results.json", json.dumps(results, indent=2) + "\n")
    for s, t in results["scenarios"].items():
        print(f"{s:12s} {t['success']:5.1f} %  (target {t['target']} %, paper {t['paper_real_robot']} %)"
              f"{'' if t['met'] else '  below target'}")
    print(f"results: {args.out / 'results.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

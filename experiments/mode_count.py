"""The paper's Fig. 7 (Sec. V-A): the dynamics-prediction loss against the number of modes K.

    python experiments/mode_count.py                               # K = 1..4, seeds 0,1,2, the recipe preset
    python experiments/mode_count.py --train-seconds 3600          # train for an hour, checkpoint, stop ...
    python experiments/mode_count.py --train-seconds 3600          # ... and the same command goes on
    python experiments/mode_count.py --scenarios all --jobs 4      # final success in all six scenarios
    python experiments/mode_count.py --preset toy --modes 1,2 --seeds 0,1 --iterations 2 \\
        --scenarios none --runs /tmp/mc/runs --out /tmp/mc/out     # the pipeline on a laptop (no eval)

One seed group per K (``learner.num_modes=K``: ``RUNS/K<k>/s<seed>``, seeds trained together
in one process, ``python -m dhal_jax.train --seeds``), every K for the same ``--iterations``;
then each seed's final policy is evaluated (``python -m dhal_jax.eval --episodes N --seed 0``,
ceramic by default). Writes to ``--out``:

- ``results.json``: the budget (preset, iterations, env steps per seed, seeds); per K the final
  dynamics-prediction MSE (``learner/dynamics/mse``, the loss of Fig. 7: each seed's mean over
  its last 5 % of iterations; mean, min and max over seeds), its curve over training (mean,
  min, max per iteration), the success rate per scenario (mean, min, max over seeds); what the
  runs say about the paper's claim (``claim``); training and evaluation cards, date and command;
- ``results.md``: the same as a table; ``dynamics_loss.png``: the curves (cf. Fig. 7).

The paper's claim: K = 1 predicts worst, the gain levels off from K = 2 and K = 4 converges to
K = 3. ``claim`` reports, without asserting it: whether K = 1 has the highest final MSE, each
K's final MSE relative to the previous K's, and the least K from which every larger K lies
within ``PLATEAU`` of it.
"""

import sys

from dhal_jax.config_utils import OneLineParser, check
from dhal_jax.experiments import campaign
from dhal_jax.io.plots import plot_seed_bands

METRIC = "learner/dynamics/mse"
#: Relative change of the final MSE below which a larger K counts as no further gain.
PLATEAU = 0.10


def parse_args(argv=None):
    p = OneLineParser(prog="python experiments/mode_count.py", description=__doc__.split("\n\n")[0])
    campaign.add_options(p, "mode_count", seeds="0,1,2", scenarios="ceramic")
    p.add_argument("--modes", default="1,2,3,4", help="the mode counts K (default 1,2,3,4)")
    args = p.parse_args(argv)
    try:
        args.modes = tuple(int(k) for k in args.modes.split(","))
    except ValueError:
        args.modes = ()
    check(bool(args.modes) and all(k >= 1 for k in args.modes) and len(set(args.modes)) == len(args.modes),
          f"--modes must be distinct integers >= 1 (e.g. 1,2,3,4), got {','.join(map(str, args.modes)) or '?'}")
    args.modes = tuple(sorted(args.modes))
    return campaign.finish_args(args, variants(args.modes))


def variants(modes) -> dict:
    return {f"K{k}": [f"learner.num_modes={k}"] for k in modes}


def claim(final: dict) -> dict:
    """What the final MSEs (``{K: mean}``) say about the paper's claim (module docstring)."""
    ks = [k for k in sorted(final) if final[k] is not None]
    if len(ks) < 2:
        return {"k1_worst": None, "relative_to_previous": {}, "plateau_from": None}
    relative = {f"K{b}": final[b] / final[a] - 1.0 for a, b in zip(ks, ks[1:])}
    plateau = next(k for k in ks if all(abs(final[j] / final[k] - 1.0) < PLATEAU for j in ks if j > k))
    return {"k1_worst": final[ks[0]] == max(final[k] for k in ks) if ks[0] == 1 else None,
            "relative_to_previous": relative, "plateau_from": f"K{plateau}",
            "plateau_definition": f"the least K from which every larger K's final MSE is within "
                                  f"{PLATEAU:.0%} of it (the largest K when none is)"}


def body(args) -> int:
    names = variants(args.modes)
    if not campaign.train_variants(args, names):
        return 0
    evals = campaign.evaluate_groups(args, names, {"mjx": args.episodes})
    per_k, final = {}, {}
    for k, name in zip(args.modes, names):
        group = args.runs / name
        mse = campaign.final_value(group, METRIC)
        success = {s: campaign.spread([r["success_rate"] if r else None for r in runs])
                   for s, runs in evals[name]["mjx"].items()}
        per_k[name] = {"num_modes": k, "final_dynamics_mse": mse, "success": success,
                       "curve": campaign.seed_curve(group, METRIC)}
        final[k] = mse["mean"]
    results = {"experiment": "mode_count", "paper": "Fig. 7, Sec. V-A", "metric": METRIC,
               "final_value": f"each seed's mean over its last {campaign.FINAL_FRACTION:.0%} of iterations",
               "budget": campaign.budget(args, names),
               "eval": {"tool": "dhal_jax.eval", "episodes": args.episodes, "seed": 0, "seconds": args.seconds,
                        "scenarios": list(args.scenarios)},
               "modes": per_k, "claim": claim(final), **campaign.provenance("experiments/mode_count.py", [args.runs / n for n in names])}
    header = ["K", "final dynamics MSE, mean [min, max]"] + [f"{s} success %" for s in args.scenarios]
    rows = [[v["num_modes"], campaign.mean_range(v["final_dynamics_mse"])]
            + [campaign.percent(v["success"][s]) for s in args.scenarios] for v in per_k.values()]
    table = (f"Dynamics-prediction loss against K (cf. paper Fig. 7): preset {args.preset}, "
             f"{args.iterations} iterations for every K, seeds {','.join(map(str, args.seeds))}.\n\n"
             + campaign.markdown_table(header, rows))
    campaign.write_results(args.out, results, table)
    plot_seed_bands(args.out / "dynamics_loss.png", {METRIC: {n: v["curve"] for n, v in per_k.items()}},
                    "iteration", f"Dynamics-prediction loss by number of modes K (cf. paper Fig. 7)\n"
                    f"{args.preset}, {args.iterations} iterations, {len(args.seeds)} seeds: mean, min to max",
                    log_y=True)
    return 0


def main(argv=None) -> int:
    return campaign.main_frame(lambda: parse_args(argv), body)


if __name__ == "__main__":
    sys.exit(main())

"""The paper's baselines (Sec. V-C): training rewards (Fig. 8) and success rates (Table III).

    python experiments/baselines.py                                  # every variant, seeds 0-3, six scenarios
    python experiments/baselines.py --variants ours,gaussian --scenarios ceramic,carpet --jobs 4
    python experiments/baselines.py --train-seconds 3600             # train for an hour, checkpoint, stop ...
    python experiments/baselines.py --train-seconds 3600             # ... and the same command goes on
    python experiments/baselines.py --preset toy --variants ours --seeds 0,1 --iterations 2 \\
        --scenarios none --runs /tmp/bl/runs --out /tmp/bl/out       # the pipeline on a laptop (no eval)

Each variant (``VARIANTS``: trainer overrides on the preset) trains as one seed group
(``RUNS/<variant>/s<seed>``, ``python -m dhal_jax.train --seeds``), all for the same
``--iterations``. Then every seed's final policy is evaluated in each scenario in MJX
(``python -m dhal_jax.eval --episodes N --seed 0``) and in C MuJoCo (``python -m
dhal_jax.sim2sim --episodes M --seed 0``; ``--simulators`` picks). DreamWaQ and
PPO-curiosity have no automaton (``dhal_jax.learner`` module docstring): the estimator of
DreamWaQ feeds its actor, the PPO-curiosity actor reads the observation history and earns an
RND curiosity reward in the sim2real group (the reward curves and tables here are the env's
rewards, without it). Both use the Gaussian policy of their own papers and the multi-critic
setting of this code. Writes to ``--out``:

- ``results.json``: the budget (preset, iterations, env steps per seed, seeds, what each
  variant reached; a diverged variant is reported with its last good checkpoints); per
  variant the paper's name, the mean reward per step of the three reward groups (glide, push,
  sim2real: curve over training and final value, each seed's mean over its last 5 % of
  iterations; mean, min and max over seeds), the success rate per scenario and simulator
  (mean, min, max over seeds) beside the paper's real-robot Table III; training and
  evaluation cards, date, command;
- ``results.md``: the final rewards and the success tables; ``training_rewards.png``: the reward curves (cf. Fig. 8).
"""

import sys

from dhal_jax.config_utils import OneLineParser, check
from dhal_jax.envs.rewards import GROUPS
from dhal_jax.experiments import campaign
from dhal_jax.io.plots import plot_seed_bands

#: name -> (the paper's name, trainer overrides on the preset).
VARIANTS = {
    "ours": ("Ours (DHAL)", []),
    "single_critic_transfer": ("Our-wo-MC (transferred)", ["learner.critic=single_transfer"]),
    "single_critic": ("Our-wo-MC", ["learner.critic=single"]),
    "gaussian": ("Ours-wo-Beta", ["learner.policy=gaussian"]),
    "ppo_oracle_beta": ("PPO-oracle-beta", ["learner.actor_input=privileged"]),
    "dreamwaq": ("DreamWaQ", ["learner.actor_input=dreamwaq", "learner.policy=gaussian"]),
    # coef 0.01: the normalised novelty (about 1 per step) at the scale of the sim2real
    # group's positive terms (at most 1.8 x dt = 0.036 per step)
    "ppo_curiosity": ("PPO-curiosity", ["learner.actor_input=history", "learner.policy=gaussian",
                                        "learner.curiosity_coef=0.01"]),
}
#: Paper Table III, real robot, success % (None: complete failure, the table's cross).
PAPER_TABLE_III = {
    "ours": dict(ceramic=100, carpet=100, disturbance=100, slope=80, step=100, uneven=60),
    "single_critic_transfer": dict(ceramic=100, carpet=100, disturbance=60, slope=60, step=40, uneven=60),
    "single_critic": dict(ceramic=60, carpet=60, disturbance=40, slope=0, step=40, uneven=40),
    "gaussian": dict.fromkeys(("ceramic", "carpet", "disturbance", "slope", "step", "uneven")),
    "dreamwaq": dict.fromkeys(("ceramic", "carpet", "disturbance", "slope", "step", "uneven")),
}
SIMULATORS = {"mjx": "MJX (dhal_jax.eval)", "mujoco": "C MuJoCo (dhal_jax.sim2sim)"}


def parse_args(argv=None):
    p = OneLineParser(prog="python experiments/baselines.py", description=__doc__.split("\n\n")[0])
    campaign.add_options(p, "baselines", seeds="0,1,2,3", scenarios="all")
    p.add_argument("--variants", default="all", help=f"comma-separated from {', '.join(VARIANTS)}, or all")
    p.add_argument("--simulators", default="mjx,mujoco", help="comma-separated from mjx, mujoco")
    p.add_argument("--c-episodes", type=int, default=10, help="C MuJoCo evaluation episodes per scenario and seed")
    args = p.parse_args(argv)
    args.variants = tuple(VARIANTS) if args.variants == "all" else tuple(args.variants.split(","))
    for v in args.variants:
        check(v in VARIANTS, f"unknown variant {v!r}; choose from {', '.join(VARIANTS)} or all")
    args.simulators = tuple(args.simulators.split(","))
    for s in args.simulators:
        check(s in SIMULATORS, f"unknown simulator {s!r}; choose from {', '.join(SIMULATORS)}")
    check(args.c_episodes >= 1, f"--c-episodes must be >= 1, got {args.c_episodes}")
    return campaign.finish_args(args, {v: VARIANTS[v][1] for v in args.variants})


def success_table(args, per_variant: dict, simulator: str) -> str:
    header = ["variant"] + [f"{s} %" for s in args.scenarios]
    rows = []
    for name, v in per_variant.items():
        paper = PAPER_TABLE_III.get(name)
        cells = [campaign.percent(v["success"][simulator][s]) + _paper(paper, s) for s in args.scenarios]
        rows.append([f"{VARIANTS[name][0]} (`{name}`)"] + cells)
    return (f"Success in {SIMULATORS[simulator]}, mean [min, max] over seeds {','.join(map(str, args.seeds))}"
            f" (paper, real robot, Table III):\n\n" + campaign.markdown_table(header, rows))


def reward_table(per_variant: dict) -> str:
    header = ["variant"] + [f"{g} reward/step" for g in GROUPS]
    rows = [[f"{VARIANTS[n][0]} (`{n}`)"] + [campaign.mean_range(v["final_reward"][g]) for g in GROUPS]
            for n, v in per_variant.items()]
    return ("Mean reward per step at the end of training, mean [min, max] over seeds:\n\n"
            + campaign.markdown_table(header, rows))


def _paper(paper, scenario: str) -> str:
    if paper is None:
        return ""
    return " (paper: failed)" if paper[scenario] is None else f" (paper: {paper[scenario]})"


def body(args) -> int:
    variants = {v: VARIANTS[v][1] for v in args.variants}
    if not campaign.train_variants(args, variants):
        return 0
    episodes = {"mjx": args.episodes, "mujoco": args.c_episodes}
    evals = campaign.evaluate_groups(args, variants, {s: episodes[s] for s in args.simulators})
    per_variant = {}
    for name in variants:
        group = args.runs / name
        keys = {g: f"reward/{g}" for g in GROUPS}
        per_variant[name] = {
            "paper_name": VARIANTS[name][0], "overrides": VARIANTS[name][1],
            "final_reward": {g: campaign.final_value(group, k) for g, k in keys.items()},
            "success": {sim: {s: campaign.spread([r["success_rate"] if r else None for r in runs])
                              for s, runs in evals[name][sim].items()} for sim in args.simulators},
            "paper_table_iii": PAPER_TABLE_III.get(name),
            "curves": {g: campaign.seed_curve(group, k) for g, k in keys.items()}}
    results = {"experiment": "baselines", "paper": "Fig. 8 and Table III, Sec. V-C",
               "budget": campaign.budget(args, variants),
               "eval": {"scenarios": list(args.scenarios), "seed": 0, "seconds": args.seconds,
                        "episodes": {s: episodes[s] for s in args.simulators}},
               "variants": per_variant,
               **campaign.provenance("experiments/baselines.py", [args.runs / n for n in variants])}
    intro = (f"Baselines (cf. paper Sec. V-C): preset {args.preset}, {args.iterations} iterations for every "
             f"variant, seeds {','.join(map(str, args.seeds))}.\n\n")
    tables = [reward_table(per_variant)]
    if args.scenarios:
        tables += [success_table(args, per_variant, sim) for sim in args.simulators]
    table = intro + "\n".join(tables)
    campaign.write_results(args.out, results, table)
    panels = {f"reward/{g}": {n: v["curves"][g] for n, v in per_variant.items()} for g in GROUPS}
    plot_seed_bands(args.out / "training_rewards.png", panels, "iteration",
                    f"Reward per step during training (cf. paper Fig. 8)\n{args.preset}, {args.iterations} "
                    f"iterations, {len(args.seeds)} seeds: mean, min to max")
    return 0


def main(argv=None) -> int:
    return campaign.main_frame(lambda: parse_args(argv), body)


if __name__ == "__main__":
    sys.exit(main())

"""Play a policy for one episode and write the rollout tools' outputs.

    python -m dhal_jax.play --checkpoint RUN --seconds 10 --scenario ceramic \\
        --cycle-period 4.0 --command 1.0,0.0 --seed 0 --out play/

writes into ``--out``: ``rollout.mcap`` (Foxglove log, ``docs/tools.md``), ``rollout.mp4``
(tracking camera with the mode LED bar), ``fig9_modes.png`` (joints over modes, paper Fig. 9),
``fig6_prediction.png`` (predicted vs actual joints, Fig. 6), ``fig10_tsne.png`` (t-SNE of
the actor's hidden layer, Fig. 10), ``latent_tsne.png`` (t-SNE of the selected mode's latent
z, coloured by mode and by glide/push phase; not for a policy without a latent), and prints a
JSON summary: the eval metrics of the episode, ``prediction`` (``plots.prediction_error``:
the next joint offsets' RMSE beside persistence, Fig. 6), ``tsne`` (``plots.separation`` of each map:
``hidden_by_mode``, ``latent_by_mode``, ``latent_by_phase``; the paper's Sec. V-B, Fig. 10)
and the file paths. Without ``--checkpoint`` it plays the shipped policy in
``dhal_jax/assets/policy/``. Scenarios, command and cycle period are those of
``dhal_jax.eval``. Bad input prints one ``error: ...`` line and exits with status 2.
"""

if __name__ == "__main__":     # python -m dhal_jax.play: the GL backend is settled before mujoco loads
    from dhal_jax import runtime
    runtime.configure_process()

import json  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import jax  # noqa: E402

from dhal_jax.cli import (DEFAULT_COMMAND, base_parser, cli_errors, load_skateboard_policy, parse_command,
                          print_error)
from dhal_jax.eval import SCENARIOS, scenario_config, summarize
from dhal_jax.io import plots
from dhal_jax.io.files import check_writable
from dhal_jax.io.mcap_log import write_rollout_mcap
from dhal_jax.io.video import RenderError, select_gl_backend, write_rollout_video
from dhal_jax.rollout import cached_env, episode, run_rollout
from dhal_jax.runtime import configure_process

OUTPUTS = ("rollout.mcap", "rollout.mp4", "fig9_modes.png", "fig6_prediction.png", "fig10_tsne.png",
           "latent_tsne.png")


def play(params, learner_config, base_env_config, out_dir, seconds: float = 10.0,
         scenario: str = "ceramic", cycle_period=None, command=DEFAULT_COMMAND, seed: int = 0,
         video: bool = True, width: int = 640, height: int = 480) -> dict:
    """One deterministic episode of ``scenario``; writes ``OUTPUTS`` into ``out_dir``."""
    cfg = scenario_config(base_env_config, scenario, seconds, cycle_period, command)
    if video:
        select_gl_backend()          # fail before the rollout if no OpenGL backend works
    env = cached_env("skateboard", cfg)
    initial, rec = run_rollout(env, params, learner_config, jax.random.PRNGKey(seed), 1,
                               cfg.episode_steps)
    ep = episode(rec)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    k = learner_config.num_modes
    files = {
        "mcap": write_rollout_mcap(out / "rollout.mcap", ep, env.mj_model),
        "fig9": plots.plot_modes(out / "fig9_modes.png", ep["time"], ep["q"], ep["mode"], k),
    }
    files["fig6"], prediction = plots.plot_prediction(out / "fig6_prediction.png", ep["time"],
                                                      ep["predicted_dynamics"], ep["actual_dynamics"], ep["mode"])
    tsne = {}
    files["fig10"], tsne["hidden_by_mode"] = plots.plot_tsne(out / "fig10_tsne.png", ep["hidden"], ep["mode"],
                                                             k, seed=seed)
    if ep["latent"].shape[-1]:          # the history actor (PPO-curiosity) has no latent
        files["latent_tsne"], latent = plots.plot_latent_tsne(out / "latent_tsne.png", ep["latent"], ep["mode"],
                                                              ep["push_indicator"], k, seed=seed)
        tsne["latent_by_mode"], tsne["latent_by_phase"] = latent["by_mode"], latent["by_phase"]
    if video:
        files["video"] = write_rollout_video(out / "rollout.mp4", env.mj_model, ep["qpos"],
                                             ep["mode"], ep["mode_probs"], cfg.control_dt,
                                             width=width, height=height)
    summary = summarize(initial, rec)
    summary["prediction"] = prediction
    summary["tsne"] = tsne
    summary["files"] = {name: str(path) for name, path in files.items()}
    return summary


def main(argv=None) -> int:
    configure_process()     # XLA flags, before JAX starts a backend
    p = base_parser("python -m dhal_jax.play",
                    "Play one episode; write rollout.mcap/mp4 and the paper's figures.")
    p.add_argument("--scenario", default="ceramic", help=f"one of {', '.join(SCENARIOS)}")
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--out", default="play", help="output folder (default play/)")
    p.add_argument("--no-video", action="store_true", help="skip rollout.mp4")
    try:
        args = p.parse_args(argv)
        command = parse_command(args.command)
        check_writable(args.out, folder=True)      # before the rollout it would write
        policy = load_skateboard_policy(args.checkpoint, args.nominal)
        summary = play(policy.params, policy.learner_config, policy.env_config, args.out,
                       args.seconds, args.scenario, args.cycle_period, command, args.seed,
                       video=not args.no_video)
    except cli_errors() + (RenderError,) as err:
        return print_error(err)
    print(json.dumps(summary, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())

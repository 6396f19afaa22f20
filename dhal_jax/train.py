"""``python -m dhal_jax.train``: parse the command line, resolve the config, run (``training.loop``).

Usage::

    python -m dhal_jax.train                                     # the recipe_rough preset (the default)
    python -m dhal_jax.train --preset paper                      # the paper's exact settings
    python -m dhal_jax.train --preset smoke iterations=4 env.randomize=false num_envs=8
    python -m dhal_jax.train --preset toy learner.num_modes=1 --out runs/toy-test
    python -m dhal_jax.train --resume runs/paper-20261213-201500 iterations=6000
    python -m dhal_jax.train --preset paper --devices 8          # data-parallel (parallel.py)
    python -m dhal_jax.train --preset paper num_envs=8192 --print-config   # resolved config only
    python -m dhal_jax.train --preset recipe --seeds 0,1,2 --out runs/recipe   # runs/recipe/s0, s1, s2
    python -m dhal_jax.train --resume runs/recipe iterations=3000              # the whole seed group

``key=value`` overrides address ``TrainConfig`` fields; dotted keys reach the nested env and
learner configs (``env.scene=slope``, ``learner.num_modes=3``). ``--out DIR`` (default
``runs/<preset>-<UTC timestamp>``) must not exist; ``--resume DIR`` continues a run from its
latest checkpoint with its saved config, where only iterations/chunk/checkpointing/logging
fields (``RESUMABLE``) and ``--devices`` may change; a run killed before its first checkpoint
resumes from iteration 0. Bad input, and a run dir that cannot be written (a full disk
among them), print one ``error: ...`` line and exit with status 2; a non-finite loss or
reward stops the run (status 1) naming the iteration, keeping the last good checkpoint.
Ctrl-C (SIGINT) stops gracefully: the running chunk finishes and is checkpointed (status
130); a second Ctrl-C aborts at once, keeping the last periodic checkpoint. SIGKILL at any
moment leaves a run dir that ``--resume`` continues exactly (``checkpoint_env_state``).

A run directory holds ``config.json`` (resolved config), ``checkpoints/<iteration>/``
(orbax, see ``io/checkpoints.py``), ``metrics.jsonl`` (one record per iteration; its keys
are listed in ``training/loop.py``) and ``tb/`` (TensorBoard). ``--seeds LIST`` trains those
seeds at once in one process, one compiled program for all (``training/seeds.py``), one run
directory per seed (``OUT/s<seed>``, each readable and resumable on its own); ``--resume OUT``
continues the whole group. A seed group runs on one device.
"""

import argparse
import dataclasses
import sys
import time
from pathlib import Path

from dhal_jax import parallel
from dhal_jax.config import DEFAULT_PRESET, PRESETS, RESUMABLE, apply_overrides, build_config, config_json, parse_overrides
from dhal_jax.config_utils import ConfigError, OneLineParser, check, parse_value
from dhal_jax.io.checkpoints import CheckpointError
from dhal_jax.io.files import check_writable
from dhal_jax.training.loop import GracefulStop, TrainingDiverged, run, saved_config
from dhal_jax.training.seeds import check_group, parse_seeds, run_seeds, seed_dirs
from dhal_jax.runtime import configure_process


def _parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="python -m dhal_jax.train", description="Train DHAL (see module docstring).")
    p.add_argument("--preset", default=None, help=f"one of {', '.join(PRESETS)} (default {DEFAULT_PRESET})")
    p.add_argument("--out", default=None, help="new run directory (default runs/<preset>-<time>)")
    p.add_argument("--resume", default=None, metavar="DIR", help="continue the run in DIR")
    p.add_argument("--devices", type=int, default=None, help="data-parallel devices (default all local)")
    p.add_argument("--seeds", default=None, metavar="LIST",
                   help="train these seeds at once (e.g. 0,1,2), one run dir per seed: OUT/s<seed>")
    p.add_argument("--print-config", action="store_true",
                   help="print the resolved config (config.json's JSON) and exit; writes nothing")
    p.add_argument("overrides", nargs="*", metavar="key=value")
    return p


def resolve_cli(argv) -> tuple:
    """``(cfg, run_dir, resume)`` from the command line; raises ConfigError/CheckpointError."""
    return resolve_args(_parser().parse_args(argv))


def resolve_args(args: argparse.Namespace) -> tuple:
    """``resolve_cli`` for arguments already parsed. For a seed group (``--seeds``, or
    ``--resume`` of a group's directory) ``cfg`` is the tuple of its seeds' configs and
    ``run_dir`` the group's directory."""
    overrides = parse_overrides(args.overrides)
    requested = args.devices
    if "devices" in overrides:      # `devices=N` is `--devices N`: checked against the machine
        check(requested is None, "give the device count once: --devices N or devices=N")
        requested = parse_value(overrides.pop("devices"), 1)
    group = seed_dirs(args.resume) if args.resume else []
    if requested is None and (group or args.seeds is not None):
        requested = 1               # a seed group runs on one device
    devices = parallel.resolve_devices(requested)
    if args.resume:
        check(args.preset is None and args.out is None and args.seeds is None,
              "--resume takes neither --preset, --out nor --seeds")
        run_dir = Path(args.resume)
        for key in overrides:
            check(key in RESUMABLE, f"cannot change {key!r} when resuming (allowed: {', '.join(RESUMABLE)})")
        overrides["devices"] = str(devices)
        check_writable(run_dir, folder=True)
        if group:
            return check_group(tuple(apply_overrides(saved_config(d), overrides) for d in group)), run_dir, True
        return apply_overrides(saved_config(run_dir), overrides), run_dir, True
    seeds = None if args.seeds is None else parse_seeds(args.seeds)
    check(seeds is None or "seed" not in overrides, "give the seeds once: --seeds LIST or seed=N")
    preset = args.preset or DEFAULT_PRESET
    cfg = build_config(preset, overrides, devices=devices)
    run_dir = Path(args.out or f"runs/{preset}-{time.strftime('%Y%m%d-%H%M%S', time.gmtime())}")
    check(not run_dir.exists(), f"{run_dir} already exists; pick another --out or use --resume")
    check_writable(run_dir, folder=True)
    if seeds is not None:
        return check_group(tuple(dataclasses.replace(cfg, seed=s) for s in seeds)), run_dir, False
    return cfg, run_dir, False


def _fail(message, code: int) -> int:
    print(f"error: {message}", file=sys.stderr)
    return code


def main(argv=None) -> int:
    configure_process()     # XLA flags, before JAX starts a backend
    try:
        parallel.maybe_initialize_distributed()
        args = _parser().parse_args(sys.argv[1:] if argv is None else argv)
        cfg, run_dir, resume = resolve_args(args)
    except (ConfigError, CheckpointError) as e:
        return _fail(e, 2)
    group = isinstance(cfg, tuple)
    first = cfg[0] if group else cfg
    if args.print_config:           # a seed group: its first seed's config
        print(config_json(first), end="")
        return 0
    where = f"run dirs {run_dir}/s{{{','.join(str(c.seed) for c in cfg)}}}" if group else f"run dir {run_dir}"
    print(f"{where} | preset {first.preset} | env {first.env_name} | "
          f"{first.num_envs} envs x {first.num_steps} steps | {first.iterations} iterations | "
          f"{first.devices} device(s)", flush=True)
    lcfg = first.learner
    if lcfg.mode_balance_coef and lcfg.mode_balance_start >= first.iterations:
        print(f"note: learner.mode_balance_start={lcfg.mode_balance_start} is past this run's "
              f"{first.iterations} iterations: the mode-balance term stays off", flush=True)
    resume_hint = f"continue with: python -m dhal_jax.train --resume {run_dir}"
    try:
        with GracefulStop() as stop:
            train = run_seeds if group else run
            ts = train(cfg, run_dir, resume=resume, stop=stop)
    except (ConfigError, CheckpointError, OSError) as e:    # a checkpoint that cannot be resumed,
        return _fail(e, 2)                                   # a run dir that cannot be written
    except TrainingDiverged as e:
        return _fail(e, 1)
    except KeyboardInterrupt:
        print(f"\ninterrupted; {resume_hint}", file=sys.stderr)
        return 130
    if stop.requested and int(ts.iteration.max()) < first.iterations:
        print(f"stopped at iteration {int(ts.iteration.max())} (checkpointed); {resume_hint}", file=sys.stderr)
        return 130
    print(f"done: {run_dir}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

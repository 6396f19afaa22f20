"""``python -m dhal_jax.train``: parse the command line, resolve the config, run (``training.loop``).

Usage::

    python -m dhal_jax.train --preset paper                      # 4096 envs x 24 steps, MJX
    python -m dhal_jax.train --preset smoke iterations=4 env.randomize=false num_envs=8
    python -m dhal_jax.train --preset toy learner.num_modes=1 --out runs/toy-test
    python -m dhal_jax.train --resume runs/paper-20261213-201500 iterations=6000
    python -m dhal_jax.train --preset paper --devices 8          # data-parallel (parallel.py)
    python -m dhal_jax.train --preset paper num_envs=8192 --print-config   # resolved config only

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
are listed in ``training/loop.py``) and ``tb/`` (TensorBoard).
"""

import argparse
import json
import sys
import time
from pathlib import Path

from dhal_jax import parallel
from dhal_jax.config import (PRESETS, RESUMABLE, apply_overrides, build_config, config_from_dict, config_json,
                             parse_overrides)
from dhal_jax.config_utils import ConfigError, OneLineParser, check, parse_value
from dhal_jax.io.checkpoints import CheckpointError
from dhal_jax.io.files import check_writable
from dhal_jax.training.loop import GracefulStop, TrainingDiverged, run
from dhal_jax.runtime import configure_process


def _parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="python -m dhal_jax.train", description="Train DHAL (see module docstring).")
    p.add_argument("--preset", default=None, help=f"one of {', '.join(PRESETS)} (default paper)")
    p.add_argument("--out", default=None, help="new run directory (default runs/<preset>-<time>)")
    p.add_argument("--resume", default=None, metavar="DIR", help="continue the run in DIR")
    p.add_argument("--devices", type=int, default=None, help="data-parallel devices (default all local)")
    p.add_argument("--print-config", action="store_true",
                   help="print the resolved config (config.json's JSON) and exit; writes nothing")
    p.add_argument("overrides", nargs="*", metavar="key=value")
    return p


def resolve_cli(argv) -> tuple:
    """``(cfg, run_dir, resume)`` from the command line; raises ConfigError/CheckpointError."""
    return resolve_args(_parser().parse_args(argv))


def resolve_args(args: argparse.Namespace) -> tuple:
    """``resolve_cli`` for arguments already parsed."""
    overrides = parse_overrides(args.overrides)
    requested = args.devices
    if "devices" in overrides:      # `devices=N` is `--devices N`: checked against the machine
        check(requested is None, "give the device count once: --devices N or devices=N")
        requested = parse_value(overrides.pop("devices"), 1)
    devices = parallel.resolve_devices(requested)
    if args.resume:
        check(args.preset is None and args.out is None, "--resume takes neither --preset nor --out")
        run_dir = Path(args.resume)
        for key in overrides:
            check(key in RESUMABLE, f"cannot change {key!r} when resuming (allowed: {', '.join(RESUMABLE)})")
        cfg = apply_overrides(saved_config(run_dir), dict(overrides, devices=str(devices)))
        check_writable(run_dir, folder=True)
        return cfg, run_dir, True
    preset = args.preset or "paper"
    cfg = build_config(preset, overrides, devices=devices)
    run_dir = Path(args.out or f"runs/{preset}-{time.strftime('%Y%m%d-%H%M%S', time.gmtime())}")
    check(not run_dir.exists(), f"{run_dir} already exists; pick another --out or use --resume")
    check_writable(run_dir, folder=True)
    return cfg, run_dir, False


def saved_config(run_dir: Path):
    """The ``TrainConfig`` of a run's ``config.json``; CheckpointError naming what is wrong."""
    path = run_dir / "config.json"
    if not path.is_file():
        raise CheckpointError(f"no config.json in {run_dir}")
    try:
        return config_from_dict(json.loads(path.read_text()))
    except json.JSONDecodeError as e:
        raise CheckpointError(f"corrupt {path}: {e}") from None
    except ConfigError as e:
        raise CheckpointError(f"{path}: {e}") from None
    except (KeyError, TypeError, AttributeError, ValueError) as e:    # valid JSON, not a config
        raise CheckpointError(f"{path} is not a run config ({type(e).__name__}: {e})") from None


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
    if args.print_config:
        print(config_json(cfg), end="")
        return 0
    print(f"run dir {run_dir} | preset {cfg.preset} | env {cfg.env_name} | "
          f"{cfg.num_envs} envs x {cfg.num_steps} steps | {cfg.iterations} iterations | "
          f"{cfg.devices} device(s)", flush=True)
    resume_hint = f"continue with: python -m dhal_jax.train --resume {run_dir}"
    try:
        with GracefulStop() as stop:
            ts = run(cfg, run_dir, resume=resume, stop=stop)
    except (ConfigError, CheckpointError, OSError) as e:    # a checkpoint that cannot be resumed,
        return _fail(e, 2)                                   # a run dir that cannot be written
    except TrainingDiverged as e:
        return _fail(e, 1)
    except KeyboardInterrupt:
        print(f"\ninterrupted; {resume_hint}", file=sys.stderr)
        return 130
    if stop.requested and int(ts.iteration) < cfg.iterations:
        print(f"stopped at iteration {int(ts.iteration)} (checkpointed); {resume_hint}", file=sys.stderr)
        return 130
    print(f"done: {run_dir}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

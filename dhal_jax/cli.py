"""The frame shared by the tools' command lines (eval, play, sim2sim, export, the experiments).

``base_parser`` holds the options every policy tool takes (--seed, --cycle-period, --command,
--nominal, --checkpoint), ``load_skateboard_policy`` loads ``--checkpoint`` (default: the
shipped policy, ``dhal_jax/assets/policy/``), ``json_main`` runs a tool that prints JSON.
Bad input prints one ``error: ...`` line and exits with status 2 (``cli_errors``,
``print_error``). Importing this module imports no JAX: what needs it is imported on use.
"""

import argparse
import json
import sys

from dhal_jax import resources
from dhal_jax.config_utils import ConfigError, OneLineParser, check, replace_checked

DEFAULT_COMMAND = (1.0, 0.0)

SHIPPED_POLICY = resources.shipped_policy_dir()


def parse_command(text: str) -> tuple:
    """``"vx,yaw"`` -> (vx, yaw) floats; ConfigError naming the problem."""
    parts = text.split(",")
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        values = ()
    check(len(values) == 2, f"--command must be 'vx,yaw' (two numbers), got {text!r}")
    return values


def parse_env_overrides(items, base):
    """``["env.rewards.lin_vel=2", "env.sim_dt=0.01"]`` -> the EnvConfig ``base`` with those
    values (ConfigError naming a bad key, value or prefix)."""
    from dhal_jax.config import apply_overrides, parse_overrides

    overrides = parse_overrides(items)
    for key in overrides:
        check(key.startswith("env."), f"only env.KEY=VALUE overrides apply here, got {key!r}")
    return apply_overrides(base, {k[len("env."):]: v for k, v in overrides.items()})


def nominal(env_config):
    """``env_config`` without domain randomisation (``--nominal``)."""
    return replace_checked(env_config, randomize=False)


def base_parser(prog: str, description: str) -> argparse.ArgumentParser:
    """Options shared by eval, play and sim2sim: --seed, --cycle-period, --command."""
    p = OneLineParser(prog=prog, description=description)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--cycle-period", type=float, default=None,
                   help="T of the phase signal in s (default: the training value)")
    p.add_argument("--command", default=",".join(str(c) for c in DEFAULT_COMMAND), help="vx,yaw")
    p.add_argument("--nominal", action="store_true",
                   help="no domain randomisation (default: the training config's)")
    p.add_argument("--checkpoint", default=None,
                   help="run dir or checkpoint dir (default: the shipped policy)")
    return p


def load_skateboard_policy(path=None, nominal_env: bool = False):
    """``load_policy(path)`` (default: the shipped policy); ConfigError unless it is a
    skateboard policy. ``nominal_env`` drops the env config's domain randomisation."""
    from dhal_jax.io.checkpoints import load_policy

    if path is None:
        check(SHIPPED_POLICY.exists(), "no shipped policy in dhal_jax/assets/policy; pass --checkpoint")
        path = SHIPPED_POLICY
    policy = load_policy(path)
    check(policy.env_name == "skateboard",
          f"{path} holds a policy for env {policy.env_name!r}; the tools need a skateboard policy")
    return policy._replace(env_config=nominal(policy.env_config)) if nominal_env else policy


def cli_errors():
    """Exception types that the CLIs turn into one ``error:`` line (exit status 2)."""
    from dhal_jax.io.checkpoints import CheckpointError

    return (ConfigError, CheckpointError, ValueError, KeyError, OSError)


def print_error(err: Exception) -> int:
    """Print ``error: <first line>`` to stderr; returns the exit status 2."""
    text = str(err).strip()
    print(f"error: {text.splitlines()[0] if text else type(err).__name__}", file=sys.stderr)
    return 2


def write_json(results: dict, out) -> None:
    """Print ``results`` as JSON and write them to ``out`` (if given; whole or not at all)."""
    from dhal_jax.io.files import write_text_atomic

    text = json.dumps(results, indent=2)
    print(text)
    if out:
        write_text_atomic(out, text + "\n")


def json_main(argv, arg_parser, compute) -> int:
    """Parse ``argv`` with ``arg_parser``, run ``compute(args)`` and print the JSON it returns
    (and write it to ``args.out``, checked before the work); bad input prints one line and
    returns 2. The frame of every JSON tool (eval, sim2sim, the experiments)."""
    from dhal_jax.io.files import check_writable

    try:
        args = arg_parser.parse_args(argv)
        if getattr(args, "out", None):
            check_writable(args.out)
        write_json(compute(args), getattr(args, "out", None))
    except cli_errors() as err:
        return print_error(err)
    return 0


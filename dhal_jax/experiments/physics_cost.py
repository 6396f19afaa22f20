"""What each contact pair costs the physics step: XLA's operation count, no timing.

    python -m dhal_jax.experiments.physics_cost [--scene rough] [--pairs all] [--out F] \\
        [env.KEY=VALUE ...]

MJX steps every contact pair of a scene whether it touches or not: each adds fixed contact
slots, constraint rows (``nefc``) and a collision test, and a height-field pair tests every
prism under the geom's bounding sphere. For the scene as configured (``env.`` overrides,
e.g. ``env.solver_ls_iterations=4``) this reports the contact slots, the constraint rows and
XLA's cost analysis of one ``mjx.step`` (MFLOP and MB accessed per env, batch of ``BATCH``)
and of its collision stage alone (kinematics and collision); then, for each pair of
``--pairs`` (comma-separated ``<pair>`` names, or ``all``), the same with that pair left out
(``env.contact_pairs_off``) and the share of the step it accounts for, largest first.

Cost analysis counts a loop body once: the solver's Newton iterations and line search count
one pass each. So the figures compare settings on the CPU, where timing is noisy, but they
are not times; a GPU run of ``dhal_jax.bench env`` measures those. Bad input prints one
``error: ...`` line and exits with status 2.
"""

import dataclasses
import sys

import jax
import jax.numpy as jnp

from dhal_jax.cli import json_main, parse_env_overrides
from dhal_jax.config_utils import OneLineParser, check
from dhal_jax.envs.config import EnvConfig
from dhal_jax.envs.mjx_quiet import mjx
from dhal_jax.envs.sim import load_scene
from dhal_jax.xla_cost import cost_analysis

#: Envs per batched call; the counts are divided by it.
BATCH = 64


def _per_env(fn, data) -> dict:
    cost = cost_analysis(jax.vmap(fn), jax.tree.map(lambda x: jnp.stack([x] * BATCH), data))
    return {"mflop": cost["gflop"] * 1e3 / BATCH, "mbytes": cost["gbytes"] * 1e3 / BATCH}


def step_cost(cfg: EnvConfig) -> dict:
    """Contact slots, constraint rows and the per-env cost of one step and of its collision."""
    mj = load_scene(cfg)
    model, data = mjx.put_model(mj), mjx.make_data(mj)
    return {"contacts": int(data._impl.contact.dist.shape[0]), "constraint_rows": int(data._impl.efc_type.shape[0]),
            "step": _per_env(lambda d: mjx.step(model, d), data),
            "collision": _per_env(lambda d: mjx.collision(model, mjx.kinematics(model, d)), data)}


def pair_names(cfg: EnvConfig) -> list:
    mj = load_scene(cfg)
    return [mj.pair(i).name for i in range(mj.npair)]


def pair_costs(cfg: EnvConfig, pairs) -> dict:
    """The scene's cost and, per pair of ``pairs``, the cost without it (module docstring)."""
    full = step_cost(cfg)
    rows = {}
    for name in pairs:
        without = step_cost(dataclasses.replace(cfg, contact_pairs_off=cfg.contact_pairs_off + (name,)))
        rows[name] = {"constraint_rows": full["constraint_rows"] - without["constraint_rows"],
                      "step_share_flop": 1.0 - without["step"]["mflop"] / full["step"]["mflop"],
                      "step_share_bytes": 1.0 - without["step"]["mbytes"] / full["step"]["mbytes"],
                      "collision_share_flop": 1.0 - without["collision"]["mflop"] / full["collision"]["mflop"]
                      if full["collision"]["mflop"] else 0.0}
    order = sorted(rows, key=lambda n: -rows[n]["step_share_flop"])
    return {"full": full, "pairs": {n: rows[n] for n in order}}


def parser() -> OneLineParser:
    p = OneLineParser(prog="python -m dhal_jax.experiments.physics_cost", description=__doc__.split("\n")[0])
    p.add_argument("--scene", default="flat", help="mjcf/scene_<scene>.xml (default flat)")
    p.add_argument("--pairs", default="all", help="contact pairs to leave out one at a time, or all")
    p.add_argument("--out", default=None, help="also write the JSON here")
    p.add_argument("overrides", nargs="*", metavar="env.KEY=VALUE", help="EnvConfig overrides")
    return p


def compute(args) -> dict:
    cfg = parse_env_overrides(args.overrides, EnvConfig(scene=args.scene))
    names = pair_names(cfg)
    pairs = names if args.pairs == "all" else [n for n in args.pairs.split(",") if n]
    unknown = [n for n in pairs if n not in names]
    check(bool(pairs) and not unknown, f"scene {cfg.scene!r} has no contact pair {', '.join(unknown) or '(none given)'}; "
                                       f"its pairs: {', '.join(names)}")
    return {"scene": cfg.scene, "overrides": args.overrides, "backend": jax.default_backend(),
            "batch": BATCH, **pair_costs(cfg, pairs)}


def main(argv=None) -> int:
    return json_main(argv, parser(), compute)


if __name__ == "__main__":
    sys.exit(main())

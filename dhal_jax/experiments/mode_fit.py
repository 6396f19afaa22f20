"""Which partition of the skateboard's dynamics the automaton finds, fitted offline.

Issue 4's open goal is modes aligned with the phases (>= 80 % of glide steps in one mode that
covers < 20 % of push steps). In training, the automaton and its K beta-VAEs learn from the
dynamics loss alone (eqs. 8-9; PPO never reaches the selector), so what they find on a fixed
policy's data can be studied without training the policy. This plays a policy (default: the
shipped one) deterministically in its training world, recording every transition's history
window and dynamics target (next clean frame + free-foot contacts), then fits a fresh
automaton + VAEs (``--start policy``: continues the policy's own, as a warm start would) to
the first ``--train`` episodes with each *variant* (learner settings) and
scores it on ``--test`` held-out episodes with the eval's own mode metrics
(``dhal_jax.eval.summarize``: glide steps in the dominant glide mode, push steps outside it,
the glide mode's share per support state) plus the mode shares per support state (``deck``:
all four feet on it, ``ground``: a right foot down, ``air``: the rest) and the prediction
MSE of the next clean frame. The policy's own automaton is scored on the same episodes
(``policy``).

    python -m dhal_jax.experiments.mode_fit [NAME:key=value,... ...] [--train 64] [--test 32]
        [--steps 3000] [--batch 2048] [--seconds 20] [--seed 0] [--start fresh|policy]
        [--checkpoint DIR] [--out F]

A variant ``NAME:`` with no settings is the policy's learner config as trained (in float32 on
every backend, unless it sets ``compute_dtype``); settings are
``LearnerConfig`` fields of the automaton and VAEs (``mode_balance_coef=0.1``,
``num_modes=4``, ``gumbel_tau=1.0``, ...). The optimiser is training's dynamics optimiser
(Adam at ``dynamics_lr``, global-norm clip). Bad input prints one ``error: ...`` line and exits
with status 2.

Measured on the ``paper8`` policy (docs/training.md, "What we learned training DHAL"; CPU): its own automaton holds
93 % of glide steps in one mode and 91 % of push steps too (mode 0 unused); continued on its
data with the paper's settings it stays there (95 % / 90 %), with ``mode_balance_coef=0.1`` it
moves the ground-support steps out of the glide mode within 1,500 steps (89 % of glide steps
in it, 8 % of push steps); a fresh fit with the paper's settings also separates them (3,000
steps of 2,048 on 64 episodes: 87 % / 15 %).
"""

import sys

import jax
import jax.numpy as jnp
import numpy as np

from dhal_jax import learner
from dhal_jax.cli import json_main, load_skateboard_policy
from dhal_jax.config_utils import OneLineParser, check, parse_value, replace_checked
from dhal_jax.eval import alive_mask, scenario_config, summarize, support_states
from dhal_jax.experiments.slds import fit_dynamics
from dhal_jax.rollout import cached_env, run_episodes
from dhal_jax.runtime import configure_process

#: Learner fields a variant may set: the automaton's and the VAEs' (the actor/critics are unused).
VARIANT_FIELDS = ("num_modes", "selector_hidden", "gumbel_tau", "latent_dim", "decoder_hidden", "vae_beta",
                  "contact_coef", "mode_entropy_coef", "dynamics_lr", "mode_balance_coef", "compute_dtype")


def parse_variant(text: str, base: learner.LearnerConfig) -> tuple:
    """``NAME:key=value,...`` -> (name, LearnerConfig); ConfigError naming a bad part."""
    name, sep, body = text.partition(":")
    check(bool(sep) and bool(name), f"variant {text!r} is not NAME:key=value,...")
    cfg = base
    for item in filter(None, body.split(",")):
        key, eq, value = item.partition("=")
        check(bool(eq), f"variant {name}: {item!r} is not key=value")
        check(key in VARIANT_FIELDS, f"variant {name}: cannot set {key!r} (allowed: {', '.join(VARIANT_FIELDS)})")
        cfg = replace_checked(cfg, **{key: parse_value(value, getattr(base, key))})
    return name, cfg


def mode_shares_by_support(rec: dict, mode: np.ndarray, num_modes: int) -> dict:
    """Per support state: share of its live steps in each mode (lists of K floats)."""
    alive = alive_mask(rec["done"])
    out = {}
    for state, mask in support_states(rec).items():
        m = mode[alive & mask]
        out[state] = (np.bincount(m, minlength=num_modes) / max(len(m), 1)).round(4).tolist()
    return out


def score(initial: dict, rec: dict, mode: np.ndarray, num_modes: int) -> dict:
    """The eval's mode metrics of ``mode`` (N, T) on these episodes, and shares per support."""
    summary = summarize(initial, {**rec, "mode": mode, "mode_probs": np.zeros(mode.shape + (num_modes,))})
    keys = ("mode_alignment_glide", "mode_alignment_push", "dominant_glide_mode", "glide_mode_by_support")
    return {**{k: summary[k] for k in keys}, "mode_shares_by_support": mode_shares_by_support(rec, mode, num_modes),
            "mode_usage": (np.bincount(mode.ravel(), minlength=num_modes) / mode.size).round(4).tolist()}


def split(tree: dict, n: int) -> tuple:
    return jax.tree.map(lambda x: x[:n], tree), jax.tree.map(lambda x: x[n:], tree)


#: Where a fit starts (``--start``): fresh networks, or the policy's trained automaton and
#: VAEs (what a warm start such as ``init_from`` continues from).
STARTS = ("fresh", "policy")


def start_params(start: str, policy, lcfg, key) -> learner.Params:
    """The networks a fit of ``lcfg`` starts from (``STARTS``)."""
    check(start in STARTS, f"unknown --start {start!r}; choose one of {', '.join(STARTS)}")
    fresh = learner.init_learner(key, policy.params.obs_spec, lcfg).params
    if start == "fresh":
        return fresh
    check(lcfg.num_modes == policy.learner_config.num_modes,
          f"--start policy keeps the policy's {policy.learner_config.num_modes} modes; a variant sets num_modes")
    return fresh.replace(network=jax.tree.map(lambda x: jnp.asarray(x, jnp.float32), policy.params.network))


def fit_variant(params, lcfg, hist, target, steps: int, batch: int, seed: int):
    """``params`` fitted to the data with one variant's settings (jitted per config)."""
    fn = jax.jit(fit_dynamics, static_argnums=(4, 5, 6, 7))
    return fn(params, jax.random.key(seed), hist, target, lcfg, steps, batch, learner.dynamics_tx(lcfg))


def evaluate_fit(params, lcfg, initial, rec) -> dict:
    """Greedy modes and prediction MSE of fitted ``params`` on the test episodes."""
    hist = jnp.asarray(rec["history"].reshape((-1,) + rec["history"].shape[2:]))
    pred, _, mode = jax.jit(learner.predict_dynamics, static_argnums=2)(params, hist, lcfg)
    frame = np.asarray(pred).shape[-1]
    target = rec["actual_dynamics"].reshape(-1, rec["actual_dynamics"].shape[-1])[:, :frame]
    mode = np.asarray(mode).reshape(rec["done"].shape)
    return {**score(initial, rec, mode, lcfg.num_modes),
            "prediction_mse": float(np.mean((np.asarray(pred) - target) ** 2))}


def run(policy, variants: list, train: int, test: int, steps: int, batch: int, seconds: float, seed: int) -> dict:
    """Collect the episodes, fit every variant (name, LearnerConfig, start params), score all
    on the held-out episodes."""
    env_config = scenario_config(policy.env_config, "ceramic", seconds)
    env = cached_env("skateboard", env_config)
    initial, rec = run_episodes(env, policy.params, policy.learner_config, jax.random.PRNGKey(seed), train + test,
                                env_config.episode_steps, record_history=True)
    (_, init_test), (rec_train, rec_test) = split(initial, train), split(rec, train)
    hist = rec_train["history"].reshape((-1,) + rec_train["history"].shape[2:])
    target = rec_train["actual_dynamics"].reshape(-1, rec_train["actual_dynamics"].shape[-1])
    own = policy.learner_config
    results = {"policy": evaluate_fit(policy.params, own, init_test, rec_test)}
    for i, (name, lcfg, init) in enumerate(variants):
        params = fit_variant(init, lcfg, hist, target, steps, batch, seed + 1 + i)
        results[name] = {"settings": {k: getattr(lcfg, k) for k in VARIANT_FIELDS if getattr(lcfg, k) != getattr(own, k)},
                         **evaluate_fit(params, lcfg, init_test, rec_test)}
        r = results[name]
        print(f"{name}: glide steps in glide mode {r['mode_alignment_glide']:.1%}, push steps outside it "
              f"{r['mode_alignment_push']:.1%}, mse {r['prediction_mse']:.4f}", file=sys.stderr, flush=True)
    return results


def main(argv=None) -> int:
    configure_process()     # XLA flags, before JAX starts a backend
    p = OneLineParser(prog="python -m dhal_jax.experiments.mode_fit", description=__doc__.split("\n")[0])
    p.add_argument("variants", nargs="*", default=["paper:"], metavar="NAME:key=value,...")
    p.add_argument("--train", type=int, default=64, help="episodes to fit on")
    p.add_argument("--test", type=int, default=32, help="held-out episodes to score on")
    p.add_argument("--steps", type=int, default=3000, help="optimiser steps per fit")
    p.add_argument("--batch", type=int, default=2048, help="transitions per optimiser step")
    p.add_argument("--seconds", type=float, default=20.0, help="episode length")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--start", default="fresh", help="networks a fit starts from: " + ", ".join(STARTS))
    p.add_argument("--checkpoint", default=None, help="run or checkpoint dir (default: the shipped policy)")
    p.add_argument("--out", default=None, help="write the JSON here too")
    return json_main(argv, p, fit_all)


def fit_all(args) -> dict:
    """``run`` with the checked options of ``args``."""
    for name in ("train", "test", "steps", "batch"):
        check(getattr(args, name) >= 1, f"--{name} must be >= 1, got {getattr(args, name)}")
    check(args.seconds > 0, f"--seconds must be > 0, got {args.seconds}")
    policy = load_skateboard_policy(args.checkpoint)
    base = replace_checked(policy.learner_config, compute_dtype="float32")
    variants = [parse_variant(v, base) for v in args.variants]
    # start params before any rollout: a bad --start fails at once
    variants = [(name, lcfg, start_params(args.start, policy, lcfg, jax.random.key(1000 + args.seed + i)))
                for i, (name, lcfg) in enumerate(variants)]
    return run(policy, variants, args.train, args.test, args.steps, args.batch, args.seconds, args.seed)


if __name__ == "__main__":
    sys.exit(main())

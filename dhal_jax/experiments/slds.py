"""Hybrid-system check (paper appendix, "Hybrid Dynamics automata Validation"): a switching
linear dynamical system with known modes.

A 2-D state x with three modes x' = A_m x + b_m + noise (A_m = contraction x rotation:
+0.8 rad / -0.8 rad / none, contractions 0.9 / 0.9 / 0.5, distinct offsets b_m keep the state
excited), switched by an observed, slowly drifting variable s (like the skateboard's phase):
mode = floor(s), the automaton's guard. The learner's automaton (paper-size selector MLP,
straight-through categorical one-hot) and K per-mode beta-VAEs are fitted with the training
``dynamics_loss`` (MSE + beta KL + minimised H(p), plus the small ``mode_balance_coef``),
unsupervised, for each K in ``--modes`` (default 1, 2, 3, 4). The VAEs are made linear and
small here (``vae_linear``, no convolutions, latent 4): each mode's predictor is then affine in the
history window, so one VAE cannot represent three (A_m, b_m) while three can; the flexible
paper-size VAEs could each model every mode from the history, leaving nothing to drive the
partition towards the true modes. Each K is fitted from ``restarts`` initialisations and the
fit with the lowest training MSE is kept (unsupervised model selection: a single
straight-through fit sometimes locks into a partition that merges two modes).

``python -m dhal_jax.experiments.slds [--modes 1,2,3,4] [--out DIR] [key=value ...]`` prints
JSON (the config, the noise floor noise^2, and per K on held-out sequences: ``mode_accuracy``,
the argmax mode against the true mode of each transition under ``best_label_map``;
``prediction_mse``, next state from the VAE mean latent; ``mode_usage``; ``label_map``).
``--out DIR`` writes it to ``DIR/slds_seed<seed>.json`` and draws
``DIR/mode_identification_seed<seed>.png`` (three held-out sequences: the state, the true
modes and each K's identified modes on the true labels).

Measured with the defaults (CPU; docs/results/slds/), accuracy / MSE:

    seed   K = 1          K = 2          K = 3          K = 4
    0      0.342 0.0327   0.650 0.0200   0.953 0.0163   0.827 0.0175
    1      0.339 0.0367   0.656 0.0219   0.972 0.0177   0.831 0.0206
    2      0.335 0.0342   0.655 0.0213   0.976 0.0181   0.843 0.0191

The noise floor is 0.0100 (noise^2), a least-squares affine fit of the window 0.035. The
paper's claim (K = 3 recovers the true modes and predicts better than K = 1) is reproduced;
K = 2 lies between; K = 4 (all four modes kept in use by ``mode_balance_coef``) predicts
about as well as K = 3, slightly worse on every seed, its extra mode splitting and mixing
true modes.
"""

import dataclasses
import itertools
import json
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import optax

from dhal_jax import learner
from dhal_jax.config_utils import (ConfigError, OneLineParser, check, fields_dict, parse_value, replace_checked,
                                   to_dict)
from dhal_jax.envs.types import ObsSpec
from dhal_jax.io.plots import plot_mode_identification
from dhal_jax.runtime import configure_process
from dhal_jax.training.update import dynamics_loss

#: Per true mode: rotation angle (rad), contraction of A_m = contraction x R(angle), offset b_m.
MODES = ((0.8, 0.9, (1.0, 0.0)), (-0.8, 0.9, (-1.0, 0.0)), (0.0, 0.5, (0.0, 1.0)))
NUM_MODES = len(MODES)
STATE_DIM = 2


@dataclasses.dataclass(frozen=True)
class SLDSConfig:
    num_train: int = 256         # training sequences
    num_test: int = 64           # held-out sequences
    length: int = 60             # transitions per sequence
    history: int = 12            # window fed to automaton and encoders
    switch_speed: float = 0.07   # mean growth of the switching variable s per step
    noise: float = 0.1           # process noise std
    steps: int = 3000            # optimiser steps
    restarts: int = 4            # independent fits per K; the lowest training MSE is kept
    batch_size: int = 128
    learning_rate: float = 5e-3
    vae_beta: float = 1e-3
    mode_entropy_coef: float = 0.01
    mode_balance_coef: float = 0.1   # without it the automaton falls onto one mode
    seed: int = 0

    def __post_init__(self):
        for name in ("num_train", "num_test", "length", "history", "steps", "restarts", "batch_size"):
            check(getattr(self, name) >= 1, f"{name} must be >= 1, got {getattr(self, name)}")
        check(self.length > self.history, f"length must exceed history, got {self.length} <= {self.history}")
        check(self.switch_speed > 0, f"switch_speed must be > 0, got {self.switch_speed}")
        check(self.noise >= 0, f"noise must be >= 0, got {self.noise}")
        check(self.learning_rate > 0, f"learning_rate must be > 0, got {self.learning_rate}")
        check(self.mode_balance_coef >= 0, f"mode_balance_coef must be >= 0, got {self.mode_balance_coef}")


def mode_matrices() -> np.ndarray:
    """A_m (K, 2, 2) = contraction x rotation."""
    return np.array([r * np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]) for a, r, _ in MODES],
                    np.float32)


def mode_offsets() -> np.ndarray:
    """b_m (K, 2)."""
    return np.array([b for _, _, b in MODES], np.float32)


def simulate(rng: np.random.Generator, num: int, cfg: SLDSConfig):
    """Frames (num, length + 1, 3) = (x, s) and true modes (num, length) of transition t -> t + 1.

    The observed switching variable s in [0, K) drifts upwards (wrapping) and the mode is
    floor(s) (the automaton's guard); x' = A_m x + noise.
    """
    mats, offsets, d = mode_matrices(), mode_offsets(), STATE_DIM
    frames = np.zeros((num, cfg.length + 1, d + 1), np.float32)
    m = np.zeros((num, cfg.length), np.int64)
    frames[:, 0, :d] = rng.uniform(-2.0, 2.0, (num, d))
    frames[:, 0, d] = rng.uniform(0.0, NUM_MODES, num)
    for t in range(cfg.length):
        x, s = frames[:, t, :d], frames[:, t, d]
        m[:, t] = np.minimum(s.astype(np.int64), NUM_MODES - 1)
        frames[:, t + 1, :d] = np.einsum("nij,nj->ni", mats[m[:, t]], x) + offsets[m[:, t]] + cfg.noise * rng.standard_normal((num, d))
        frames[:, t + 1, d] = np.mod(s + cfg.switch_speed * rng.uniform(0.5, 1.5, num), NUM_MODES)
    return frames, m


def windows(frames: np.ndarray, m: np.ndarray, history: int):
    """History windows (S, history, D + 1) ending at frame t, next states x_{t+1} (S, D), modes m_t (S,)."""
    idx = np.arange(history - 1, m.shape[1])
    hist = np.stack([frames[:, t - history + 1:t + 1] for t in idx], axis=1)
    d = frames.shape[-1] - 1
    return hist.reshape((-1, history, d + 1)), frames[:, idx + 1, :d].reshape(-1, d), m[:, idx].reshape(-1)


def learner_config(num_modes: int, cfg: SLDSConfig) -> learner.LearnerConfig:
    """The learner's automaton (paper size) and per-mode VAEs made linear and small (actor/critics unused)."""
    return learner.LearnerConfig(num_modes=num_modes, vae_beta=cfg.vae_beta,
                                 mode_entropy_coef=cfg.mode_entropy_coef,
                                 mode_balance_coef=cfg.mode_balance_coef,
                                 vae_linear=True, encoder_channels=(), encoder_kernels=(), encoder_strides=(),
                                 encoder_frame_features=8, encoder_hidden=16, latent_dim=4, decoder_hidden=(),
                                 actor_hidden=(8,), critic_hidden=(8,))


def obs_spec(cfg: SLDSConfig) -> ObsSpec:
    """History of (x, s) frames; the dynamics target is the next state x (no contacts)."""
    return ObsSpec(history=cfg.history, frame=STATE_DIM + 1, critic=1, dynamics=STATE_DIM, contacts=0, action=1)


def fit_dynamics(params: learner.Params, key, hist, target, lcfg: learner.LearnerConfig, steps: int,
                 batch_size: int, tx: optax.GradientTransformation) -> learner.Params:
    """``params`` with the automaton + K VAEs fitted by ``tx`` on ``dynamics_loss``
    alone, over ``steps`` random minibatches of (history window, dynamics target) pairs (one
    lax.scan). Shared with ``mode_fit`` (the skateboard's dynamics)."""
    hist, target = jnp.asarray(hist), jnp.asarray(target)

    def step(carry, step_key):
        params, opt_state = carry
        idx_key, loss_key = jax.random.split(step_key)
        idx = jax.random.randint(idx_key, (batch_size,), 0, hist.shape[0])
        grads, _ = jax.grad(dynamics_loss, has_aux=True)(params, hist[idx], target[idx], loss_key, lcfg)
        updates, opt_state = tx.update(grads.network, opt_state)
        return (params.replace(network=optax.apply_updates(params.network, updates)), opt_state), None

    (params, _), _ = jax.lax.scan(step, (params, tx.init(params.network)), jax.random.split(key, steps))
    return params


def fit(key, hist, target, lcfg: learner.LearnerConfig, cfg: SLDSConfig) -> learner.Params:
    """Fresh networks, Adam (cosine-decayed learning rate) on the dynamics loss (``fit_dynamics``)."""
    init_key, train_key = jax.random.split(key)
    params = learner.init_learner(init_key, obs_spec(cfg), lcfg).params
    tx = optax.adam(optax.cosine_decay_schedule(cfg.learning_rate, cfg.steps))
    return fit_dynamics(params, train_key, hist, target, lcfg, cfg.steps, cfg.batch_size, tx)


def fit_best(key, hist, target, lcfg: learner.LearnerConfig, cfg: SLDSConfig) -> learner.Params:
    """``cfg.restarts`` fits from independent initialisations (vmapped); keeps the one with the
    lowest training prediction MSE (unsupervised model selection: the true modes are never used)."""
    params = jax.vmap(fit, in_axes=(0, None, None, None, None))(
        jax.random.split(key, cfg.restarts), hist, target, lcfg, cfg)
    pred = jax.vmap(lambda p: learner.predict_dynamics(p, jnp.asarray(hist), lcfg)[0])(params)
    best = jnp.argmin(jnp.mean((pred - jnp.asarray(target)) ** 2, axis=(1, 2)))
    return jax.tree_util.tree_map(lambda x: x[best], params)


def best_label_map(pred: np.ndarray, true: np.ndarray, num_modes: int, num_true: int) -> np.ndarray:
    """The map from predicted to true labels (``map[pred]`` relabels) with the highest accuracy:
    one-to-one (the best permutation) when ``num_modes <= num_true``; else each predicted
    label goes to the true label it overlaps most (several predicted modes then share one)."""
    pred, true = np.asarray(pred), np.asarray(true)
    if num_modes > num_true:
        counts = np.zeros((num_modes, num_true), np.int64)
        np.add.at(counts, (pred, true), 1)
        return counts.argmax(axis=1)
    maps = [np.asarray(labels) for labels in itertools.permutations(range(num_true), num_modes)]
    return max(maps, key=lambda m: np.mean(m[pred] == true))


def best_matching_accuracy(pred: np.ndarray, true: np.ndarray, num_modes: int, num_true: int) -> float:
    """Accuracy of the predicted modes under ``best_label_map``."""
    return float(np.mean(best_label_map(pred, true, num_modes, num_true)[np.asarray(pred)] == true))


def run(cfg: SLDSConfig, mode_counts=(1, 3)) -> tuple:
    """Fit and evaluate each K in ``mode_counts``. Returns ``({"K<k>": metrics}, modes)``:
    ``modes`` holds the held-out windows' true modes (``"true"``) and each K's identified
    modes mapped onto the true labels (``best_label_map``; ``"K<k>"``), and the current
    states (``"state"``), for ``plot_identification``."""
    rng = np.random.default_rng(cfg.seed)
    train_hist, train_next, _ = windows(*simulate(rng, cfg.num_train, cfg), cfg.history)
    test_hist, test_next, test_modes = windows(*simulate(rng, cfg.num_test, cfg), cfg.history)
    out, modes = {}, {"true": test_modes, "state": test_hist[:, -1, :STATE_DIM]}
    for k in mode_counts:
        lcfg = learner_config(k, cfg)
        params = jax.jit(fit_best, static_argnums=(3, 4))(jax.random.key(cfg.seed), train_hist, train_next, lcfg, cfg)
        pred, _, mode = jax.jit(learner.predict_dynamics, static_argnums=2)(params, jnp.asarray(test_hist), lcfg)
        mode = np.asarray(mode)
        mapping = best_label_map(mode, test_modes, k, NUM_MODES)
        out[f"K{k}"] = {
            "mode_accuracy": float(np.mean(mapping[mode] == test_modes)),
            "prediction_mse": float(np.mean((np.asarray(pred) - test_next) ** 2)),
            "mode_usage": np.bincount(mode, minlength=k).tolist(),
            "label_map": mapping.tolist(),
        }
        modes[f"K{k}"] = mapping[mode]
    return out, modes


def plot_identification(path, cfg: SLDSConfig, modes: dict, sequences: int = 3):
    """The first ``sequences`` held-out sequences one after the other: the state, the true
    modes and each K's identified modes (on the true labels)."""
    steps = sequences * (cfg.length - cfg.history + 1)      # windows per sequence
    identified = {k: v[:steps] for k, v in modes.items() if k.startswith("K")}
    return plot_mode_identification(path, np.arange(steps), modes["state"][:steps], modes["true"][:steps],
                                    identified, f"Switching linear system: true and identified modes "
                                    f"({sequences} held-out sequences, seed {cfg.seed}; paper appendix)")


def report(cfg: SLDSConfig, results: dict) -> dict:
    """The results JSON: what was fitted, the noise floor and each K's scores."""
    return {"experiment": "slds", "paper": "appendix, Hybrid Dynamics automata Validation in other task",
            "true_modes": NUM_MODES, "noise_floor_mse": cfg.noise ** 2, "config": to_dict(cfg),
            "results": results}


def main(argv=None) -> int:
    configure_process()     # XLA flags, before JAX starts a backend
    defaults = fields_dict(SLDSConfig())
    parser = OneLineParser(prog="python -m dhal_jax.experiments.slds",
                           description=" ".join(__doc__.split("\n\n")[0].split()),
                           epilog="keys (defaults): " + ", ".join(f"{k}={v}" for k, v in defaults.items()))
    parser.add_argument("--modes", default="1,2,3,4", help="the mode counts K to fit (default 1,2,3,4)")
    parser.add_argument("--out", default=None,
                        help="write slds_seed<seed>.json and mode_identification_seed<seed>.png here")
    parser.add_argument("overrides", nargs="*", help="SLDSConfig key=value overrides")
    try:
        args = parser.parse_args(argv)
        cfg = SLDSConfig()
        for item in args.overrides:
            name, sep, text = item.partition("=")
            check(bool(sep), f"override {item!r} is not key=value")
            check(name in defaults, f"unknown SLDSConfig key {name!r}; keys: {', '.join(defaults)}")
            cfg = replace_checked(cfg, **{name: parse_value(text, getattr(cfg, name))})
        mode_counts = parse_value(args.modes, (1,))
        check(all(isinstance(k, int) and k >= 1 for k in mode_counts) and len(set(mode_counts)) == len(mode_counts),
              f"--modes must be distinct integers >= 1, got {args.modes!r}")
    except ConfigError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    results, modes = run(cfg, mode_counts)
    text = json.dumps(report(cfg, results), indent=2)
    print(text)
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / f"slds_seed{cfg.seed}.json").write_text(text + "\n")
        plot_identification(out / f"mode_identification_seed{cfg.seed}.png", cfg, modes)
    return 0


if __name__ == "__main__":
    sys.exit(main())

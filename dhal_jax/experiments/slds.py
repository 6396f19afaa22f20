"""Hybrid-system check (paper appendix, "Hybrid Dynamics automata Validation"): a switching
linear dynamical system with known modes.

Three affine modes on a 2-D state, x' = A_m (x - c_m) + c_m + noise, each A_m a distinct
stable rotation/contraction about its own centre c_m; the mode follows a sticky Markov chain.
The learner's automaton + per-mode beta-VAEs (the same modules and ``dynamics_loss`` as in
training, sizes from the data: history window, frame = state, target = next state, no
contacts) are fitted on next-state prediction, unsupervised, with K = 1 and K = 3 modes.

``python -m dhal_jax.experiments.slds`` prints JSON {"K1": {...}, "K3": {...}} with
``mode_accuracy`` (argmax mode vs the true mode of each transition, best label matching) and
``prediction_mse`` (next state, VAE mean latent) on held-out sequences.
"""

import argparse
import dataclasses
import itertools
import json
import sys

import jax
import jax.numpy as jnp
import numpy as np
import optax

from dhal_jax import learner
from dhal_jax.config_utils import ConfigError, check, parse_value, replace_checked
from dhal_jax.envs.types import ObsSpec

#: (rotation angle rad, contraction, centre) per true mode.
MODES = ((0.35, 0.95, (1.0, 0.0)), (-0.5, 0.9, (-1.0, 0.6)), (0.0, 0.7, (0.0, -1.0)))


@dataclasses.dataclass(frozen=True)
class SLDSConfig:
    num_train: int = 64          # training sequences
    num_test: int = 16           # held-out sequences
    length: int = 120            # transitions per sequence
    history: int = 20            # window fed to automaton and encoders
    stay_prob: float = 0.97      # Markov chain: P(m_{t+1} = m_t)
    noise: float = 0.01          # process noise std
    steps: int = 1500            # optimiser steps
    batch_size: int = 256
    learning_rate: float = 2e-3
    vae_beta: float = 1e-3
    mode_entropy_coef: float = 0.01
    seed: int = 0

    def __post_init__(self):
        for name in ("num_train", "num_test", "length", "history", "steps", "batch_size"):
            check(getattr(self, name) >= 1, f"{name} must be >= 1, got {getattr(self, name)}")
        check(self.length > self.history, f"length must exceed history, got {self.length} <= {self.history}")
        check(0.0 <= self.stay_prob <= 1.0, f"stay_prob must be in [0, 1], got {self.stay_prob}")
        check(self.noise >= 0, f"noise must be >= 0, got {self.noise}")
        check(self.learning_rate > 0, f"learning_rate must be > 0, got {self.learning_rate}")


def mode_matrices() -> tuple:
    """A_m (3, 2, 2) and c_m (3, 2) of the true modes."""
    mats, centres = [], []
    for angle, scale, centre in MODES:
        c, s = np.cos(angle), np.sin(angle)
        mats.append(scale * np.array([[c, -s], [s, c]]))
        centres.append(centre)
    return np.array(mats, np.float32), np.array(centres, np.float32)


def simulate(rng: np.random.Generator, num: int, cfg: SLDSConfig):
    """States (num, length + 1, 2) and true modes (num, length) of transition t -> t + 1."""
    mats, centres = mode_matrices()
    k = len(MODES)
    x = np.zeros((num, cfg.length + 1, 2), np.float32)
    m = np.zeros((num, cfg.length), np.int64)
    x[:, 0] = rng.uniform(-1.5, 1.5, (num, 2))
    m[:, 0] = rng.integers(0, k, num)
    for t in range(cfg.length):
        if t > 0:
            switch = rng.random(num) > cfg.stay_prob
            m[:, t] = np.where(switch, (m[:, t - 1] + rng.integers(1, k, num)) % k, m[:, t - 1])
        a, c = mats[m[:, t]], centres[m[:, t]]
        x[:, t + 1] = np.einsum("nij,nj->ni", a, x[:, t] - c) + c + cfg.noise * rng.standard_normal((num, 2))
    return x, m


def windows(x: np.ndarray, m: np.ndarray, history: int):
    """History windows (S, history, 2) ending at x_t, next states x_{t+1} (S, 2), modes m_t (S,)."""
    idx = np.arange(history - 1, m.shape[1])
    hist = np.stack([x[:, t - history + 1:t + 1] for t in idx], axis=1)
    return hist.reshape(-1, history, 2), x[:, idx + 1].reshape(-1, 2), m[:, idx].reshape(-1)


def learner_config(num_modes: int, cfg: SLDSConfig) -> learner.LearnerConfig:
    """The skateboard learner's modules at their paper sizes (actor/critics tiny: unused)."""
    return learner.LearnerConfig(num_modes=num_modes, vae_beta=cfg.vae_beta,
                                 mode_entropy_coef=cfg.mode_entropy_coef,
                                 actor_hidden=(8,), critic_hidden=(8,))


def fit(key, hist, target, lcfg: learner.LearnerConfig, cfg: SLDSConfig) -> learner.Params:
    """Adam on ``learner.dynamics_loss`` over random minibatches (one lax.scan)."""
    spec = ObsSpec(history=cfg.history, frame=2, critic=1, dynamics=2, contacts=0, action=1)
    init_key, train_key = jax.random.split(key)
    params = learner.init_learner(init_key, spec, lcfg).params
    tx = optax.adam(cfg.learning_rate)
    hist, target = jnp.asarray(hist), jnp.asarray(target)

    def step(carry, step_key):
        params, opt_state = carry
        idx_key, loss_key = jax.random.split(step_key)
        idx = jax.random.randint(idx_key, (cfg.batch_size,), 0, hist.shape[0])
        grads, _ = jax.grad(learner.dynamics_loss, has_aux=True)(params, hist[idx], target[idx], loss_key, lcfg)
        updates, opt_state = tx.update(grads.network, opt_state)
        return (params.replace(network=optax.apply_updates(params.network, updates)), opt_state), None

    (params, _), _ = jax.lax.scan(step, (params, tx.init(params.network)),
                                  jax.random.split(train_key, cfg.steps))
    return params


def best_matching_accuracy(pred: np.ndarray, true: np.ndarray, num_modes: int, num_true: int) -> float:
    """Accuracy under the best one-to-one map from predicted to true labels (K <= true modes)."""
    if num_modes > num_true:
        raise ValueError(f"num_modes {num_modes} exceeds the {num_true} true modes")
    return max(float(np.mean(np.asarray(labels)[pred] == true))
               for labels in itertools.permutations(range(num_true), num_modes))


def run(cfg: SLDSConfig, mode_counts=(1, 3)) -> dict:
    """Fit and evaluate each K in ``mode_counts``; returns {"K<k>": metrics}."""
    rng = np.random.default_rng(cfg.seed)
    train_hist, train_next, _ = windows(*simulate(rng, cfg.num_train, cfg), cfg.history)
    test_hist, test_next, test_modes = windows(*simulate(rng, cfg.num_test, cfg), cfg.history)
    out = {}
    for k in mode_counts:
        lcfg = learner_config(k, cfg)
        params = jax.jit(fit, static_argnums=(3, 4))(jax.random.key(cfg.seed), train_hist, train_next, lcfg, cfg)
        pred, _, mode = jax.jit(learner.predict_dynamics, static_argnums=2)(params, jnp.asarray(test_hist), lcfg)
        out[f"K{k}"] = {
            "mode_accuracy": best_matching_accuracy(np.asarray(mode), test_modes, k, len(MODES)),
            "prediction_mse": float(np.mean((np.asarray(pred) - test_next) ** 2)),
            "mode_usage": np.bincount(np.asarray(mode), minlength=k).tolist(),
        }
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("overrides", nargs="*", help="SLDSConfig key=value overrides")
    args = parser.parse_args(argv)
    try:
        cfg = SLDSConfig()
        for item in args.overrides:
            name, sep, text = item.partition("=")
            check(bool(sep), f"override {item!r} is not key=value")
            check(hasattr(cfg, name), f"unknown SLDSConfig key {name!r}")
            cfg = replace_checked(cfg, **{name: parse_value(text, getattr(cfg, name))})
    except ConfigError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(json.dumps(run(cfg), indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())

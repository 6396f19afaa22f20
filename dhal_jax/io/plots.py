"""Figures of a rollout and of training (matplotlib, Agg backend, PNG files).

- ``plot_modes``: joint trajectories over a mode-coloured background (paper Fig. 9).
- ``plot_prediction``: the selected mode's predicted vs the actual joint trajectory (Fig. 6).
- ``tsne`` / ``plot_tsne``: exact t-SNE of the actor's hidden layer coloured by mode (Fig. 10).
- ``plot_training_curves``: reward-group curves from a trainer's ``metrics.jsonl``.
Mode colours follow the paper's LED bar (mode 1 green, mode 2 blue, mode 3 red).
"""

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from dhal_jax.envs import robot  # noqa: E402
from dhal_jax.io.files import atomic_path  # noqa: E402
from dhal_jax.envs.rewards import GROUPS as REWARD_GROUPS  # noqa: E402
from dhal_jax.io.record import DYNAMICS_NAMES  # noqa: E402
from dhal_jax.io.style import mode_color  # noqa: E402

#: Index of ``dq_<joint>`` (q - q_default) inside the dynamics vector.
DQ_SLICE = slice(DYNAMICS_NAMES.index(f"dq_{robot.JOINT_NAMES[0]}"),
                 DYNAMICS_NAMES.index(f"dq_{robot.JOINT_NAMES[-1]}") + 1)


def _save(fig, path) -> Path:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    return Path(path)


def mode_segments(mode: np.ndarray) -> list:
    """``[(start, end, mode)]`` runs of constant mode (end exclusive)."""
    mode = np.asarray(mode)
    if mode.size == 0:
        return []
    cuts = np.flatnonzero(np.diff(mode)) + 1
    starts = np.concatenate([[0], cuts])
    ends = np.concatenate([cuts, [mode.size]])
    return [(int(s), int(e), int(mode[s])) for s, e in zip(starts, ends)]


def _shade_modes(ax, time: np.ndarray, mode: np.ndarray) -> None:
    dt = float(time[1] - time[0]) if len(time) > 1 else 1.0
    for start, end, m in mode_segments(mode):
        ax.axvspan(time[start], time[end - 1] + dt, color=mode_color(m), alpha=0.18, lw=0)


def _mode_legend(fig, modes) -> None:
    handles = [plt.Rectangle((0, 0), 1, 1, color=mode_color(m), alpha=0.4) for m in modes]
    fig.legend(handles, [f"mode {m + 1}" for m in modes], loc="upper center", ncol=len(modes),
               bbox_to_anchor=(0.5, 0.955), frameon=False)


def plot_modes(path, time, q, mode, num_modes: int) -> Path:
    """Joint angles of the four legs over the automaton's mode (paper Fig. 9)."""
    time, q = np.asarray(time), np.asarray(q)
    fig, axes = plt.subplots(4, 1, figsize=(10, 9), sharex=True)
    for leg, ax in enumerate(axes):
        _shade_modes(ax, time, mode)
        for j, part in enumerate(("hip", "thigh", "calf")):
            ax.plot(time, q[:, 3 * leg + j], lw=1.2, label=part)
        ax.set_ylabel(f"{robot.LEGS[leg]} (rad)")
    axes[0].legend(loc="upper left", ncol=3, fontsize=8)
    axes[-1].set_xlabel("time (s)")
    _mode_legend(fig, range(num_modes))
    fig.suptitle("Joint trajectories and automaton modes (cf. paper Fig. 9)")
    return _save(fig, path)


def plot_prediction(path, time, predicted, actual, mode=None) -> Path:
    """Selected mode's predicted vs actual next joint offsets q - q_default (paper Fig. 6)."""
    time = np.asarray(time)
    pred = np.asarray(predicted)[:, DQ_SLICE]
    act = np.asarray(actual)[:, DQ_SLICE]
    fig, axes = plt.subplots(4, 3, figsize=(12, 9), sharex=True)
    for j, ax in enumerate(axes.flat):
        if mode is not None:
            _shade_modes(ax, time, mode)
        ax.plot(time, act[:, j], color="k", lw=1.2, label="actual")
        ax.plot(time, pred[:, j], color="tab:orange", lw=1.2, ls="--", label="predicted")
        ax.set_title(robot.JOINT_NAMES[j].replace("_joint", ""), fontsize=9)
    axes[0, 0].legend(fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("time (s)")
    rmse = float(np.sqrt(np.mean((pred - act) ** 2)))
    fig.suptitle(f"Predicted vs actual next joint offset (cf. paper Fig. 6), RMSE {rmse:.4f} rad")
    return _save(fig, path)


def _conditional_p(dist2: np.ndarray, perplexity: float, tol: float = 1e-5, steps: int = 60):
    """Row-wise Gaussian affinities whose entropy matches ``log(perplexity)`` (bisection on beta)."""
    n = dist2.shape[0]
    target = np.log(perplexity)
    beta = np.ones(n)
    lo = np.full(n, -np.inf)
    hi = np.full(n, np.inf)
    mask = ~np.eye(n, dtype=bool)
    for _ in range(steps):
        logits = -dist2 * beta[:, None]
        logits[~mask] = -np.inf
        logits -= logits.max(axis=1, keepdims=True)
        p = np.exp(logits)
        p /= p.sum(axis=1, keepdims=True)
        entropy = -np.sum(np.where(p > 0, p * np.log(np.maximum(p, 1e-300)), 0.0), axis=1)
        diff = entropy - target
        if np.all(np.abs(diff) < tol):
            break
        up = diff > 0                       # entropy too high -> sharpen (raise beta)
        lo = np.where(up, beta, lo)
        hi = np.where(up, hi, beta)
        beta = np.where(up, np.where(np.isinf(hi), beta * 2, (beta + hi) / 2),
                        np.where(np.isinf(lo), beta / 2, (beta + lo) / 2))
    return p


def tsne(x, dim: int = 2, perplexity: float = 30.0, iterations: int = 750, seed: int = 0,
         learning_rate: float = 200.0) -> np.ndarray:
    """Exact t-SNE (van der Maaten & Hinton 2008) of ``x`` (N, D); returns (N, dim).

    O(N^2) memory and time per iteration: meant for N <= ~1000 points.
    Early exaggeration 12 for the first 250 iterations, momentum 0.5 -> 0.8, adaptive gains.
    """
    x = np.asarray(x, np.float64)
    n = x.shape[0]
    if n < 4:
        raise ValueError(f"t-SNE needs at least 4 points, got {n}")
    if n > 2000:
        raise ValueError(f"exact t-SNE is O(N^2); subsample to <= 2000 points, got {n}")
    perplexity = min(perplexity, (n - 1) / 3.0)
    x = (x - x.mean(0)) / (x.std(0) + 1e-8)
    sq = np.sum(x * x, axis=1)
    dist2 = np.maximum(sq[:, None] + sq[None, :] - 2 * x @ x.T, 0.0)
    p = _conditional_p(dist2, perplexity)
    p = np.maximum((p + p.T) / (2 * n), 1e-12)
    rng = np.random.default_rng(seed)
    y = rng.normal(scale=1e-4, size=(n, dim))
    velocity = np.zeros_like(y)
    gains = np.ones_like(y)
    for it in range(iterations):
        exaggeration = 12.0 if it < 250 else 1.0
        ysq = np.sum(y * y, axis=1)
        num = 1.0 / (1.0 + ysq[:, None] + ysq[None, :] - 2 * y @ y.T)
        np.fill_diagonal(num, 0.0)
        q = np.maximum(num / num.sum(), 1e-12)
        w = (exaggeration * p - q) * num
        grad = 4.0 * (w.sum(axis=1)[:, None] * y - w @ y)
        same_sign = np.sign(grad) == np.sign(velocity)
        gains = np.maximum(np.where(same_sign, gains * 0.8, gains + 0.2), 0.01)
        momentum = 0.5 if it < 250 else 0.8
        velocity = momentum * velocity - learning_rate * gains * grad
        y = y + velocity
        y -= y.mean(axis=0)
    return y


def plot_tsne(path, hidden, mode, num_modes: int, max_points: int = 1000, seed: int = 0) -> Path:
    """t-SNE of the actor's hidden-layer activations coloured by mode (paper Fig. 10)."""
    hidden, mode = np.asarray(hidden), np.asarray(mode)
    if len(hidden) > max_points:
        keep = np.sort(np.random.default_rng(seed).choice(len(hidden), max_points, replace=False))
        hidden, mode = hidden[keep], mode[keep]
    emb = tsne(hidden, seed=seed)
    fig, ax = plt.subplots(figsize=(6.5, 6))
    for m in range(num_modes):
        sel = mode == m
        if sel.any():
            ax.scatter(emb[sel, 0], emb[sel, 1], s=8, color=mode_color(m), label=f"mode {m + 1}")
    ax.legend(fontsize=8)
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title(f"t-SNE of the actor's hidden layer, {len(hidden)} steps (cf. paper Fig. 10)")
    return _save(fig, path)


def read_metrics(path) -> list:
    """The records of a ``metrics.jsonl`` file (one JSON object a line; blank lines skipped)."""
    records = []
    for n, line in enumerate(Path(path).read_text().splitlines(), 1):
        if line.strip():
            try:
                records.append(json.loads(line))
            except json.JSONDecodeError:
                raise ValueError(f"{path}: line {n} is not JSON") from None
    return records


def reward_group_keys(records: list) -> dict:
    """``{group: key}``: for each reward group the metric key that holds its per-step reward.

    Picks, per group, the first key (sorted) whose last path component is the group name and
    that contains ``reward`` (``reward/glide``, ``rewards/glide``, ``train/reward/glide``, ...).
    """
    keys = sorted({k for r in records for k, v in r.items() if isinstance(v, (int, float))})
    out = {}
    for group in REWARD_GROUPS:
        for k in keys:
            parts = k.replace(".", "/").split("/")
            if parts[-1] == group and any("reward" in p for p in parts[:-1]):
                out[group] = k
                break
    return out


def plot_training_curves(path, metrics_path, x_key: str | None = None) -> Path:
    """Reward-group curves (glide, push, sim2real) of a training run from its metrics.jsonl."""
    records = read_metrics(metrics_path)
    groups = reward_group_keys(records)
    if not groups:
        raise ValueError(f"{metrics_path}: no reward-group metrics (keys like 'reward/glide')")
    if x_key is None:
        x_key = next((k for k in ("env_steps", "iteration", "step") if k in records[0]), None)
    fig, axes = plt.subplots(1, len(groups), figsize=(4.2 * len(groups), 3.6), squeeze=False)
    for ax, (group, key) in zip(axes[0], groups.items()):
        rows = [r for r in records if key in r]
        xs = [r[x_key] for r in rows] if x_key else list(range(len(rows)))
        ax.plot(xs, [r[key] for r in rows], lw=1.4)
        ax.set_title(key)
        ax.set_xlabel(x_key or "record")
        ax.grid(alpha=0.3)
    fig.suptitle("Reward groups during training")
    fig.tight_layout()
    return _save(fig, path)


def main(argv=None) -> int:
    """``python -m dhal_jax.io.plots RUN_DIR [--out PNG]``: a run's reward-group curves."""
    import sys

    from dhal_jax.config_utils import OneLineParser

    parser = OneLineParser(prog="python -m dhal_jax.io.plots", description=main.__doc__)
    parser.add_argument("run", help="run directory (holding metrics.jsonl)")
    parser.add_argument("--out", default=None, help="PNG path (default RUN/training_curves.png)")
    try:
        args = parser.parse_args(argv)      # a bad argument: ConfigError, one line
        run = Path(args.run)
        metrics = run / "metrics.jsonl"
        if not metrics.is_file():
            raise OSError(f"no metrics.jsonl in {run}")
        path = plot_training_curves(Path(args.out or run / "training_curves.png"), metrics)
    except (OSError, ValueError) as err:
        print(f"error: {str(err).splitlines()[0]}", file=sys.stderr)
        return 2
    print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

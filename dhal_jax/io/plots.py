"""Figures of a rollout and of training (matplotlib, Agg backend, PNG files).

- ``plot_modes``: joint trajectories over a mode-coloured background (paper Fig. 9).
- ``plot_prediction``: the selected mode's predicted vs the actual joint trajectory (Fig. 6),
  ``prediction_error`` beside persistence.
- ``plot_tsne``: t-SNE (scikit-learn) of the actor's hidden layer coloured by mode (Fig. 10).
- ``plot_latent_tsne``: t-SNE of the selected mode's latent, coloured by mode and by phase.
- ``separation``: how clearly labels separate in such a 2-D map, beside chance (Fig. 10).
- ``plot_training_curves``: reward-group curves from a trainer's ``metrics.jsonl``.
- ``plot_seed_bands``: curves over training, mean and min/max over seeds (Figs. 7 and 8).
- ``plot_mode_identification``: identified against true modes over time (appendix, SLDS).
Mode colours follow the paper's LED bar (mode 1 green, mode 2 blue, mode 3 red).
"""

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from dhal_jax.envs import robot  # noqa: E402
from dhal_jax.io.files import atomic_path, check_writable  # noqa: E402
from dhal_jax.envs.rewards import GROUPS as REWARD_GROUPS  # noqa: E402
from dhal_jax.io.record import DYNAMICS_NAMES  # noqa: E402
from dhal_jax.io.style import mode_color  # noqa: E402

#: (push indicator > 0.5, name, colour) of the two task phases in ``plot_latent_tsne``.
PHASE_GROUPS = ((0, "glide", "tab:orange"), (1, "push", "tab:purple"))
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


def prediction_error(predicted, actual) -> dict:
    """How well the selected mode predicts the next joint offsets q - q_default over a rollout
    (paper Sec. V-A, Fig. 6), beside persistence (the next offsets = the current ones, the
    previous step's actual next frame): RMSE in rad over all 12 joints (``rmse``,
    ``persistence_rmse``), over the front-right leg the paper plots (``rmse_FR``,
    ``persistence_rmse_FR``) and over the jumps, the tenth of the steps whose offsets change
    most (``rmse_jumps``, ``persistence_rmse_jumps``), from the second step on."""
    pred = np.asarray(predicted, np.float64)[1:, DQ_SLICE]
    act = np.asarray(actual, np.float64)[:, DQ_SLICE]
    if len(act) < 2:
        raise ValueError(f"the prediction error needs at least 2 steps, got {len(act)}")
    now, nxt = act[:-1], act[1:]
    rmse = lambda a, b: float(np.sqrt(np.mean((a - b) ** 2)))
    fr = slice(0, 3)           # robot.JOINT_NAMES starts with the FR leg's hip, thigh, calf
    change = np.linalg.norm(nxt - now, axis=1)
    jumps = change >= np.quantile(change, 0.9)
    return {"rmse": rmse(pred, nxt), "persistence_rmse": rmse(now, nxt),
            "rmse_FR": rmse(pred[:, fr], nxt[:, fr]), "persistence_rmse_FR": rmse(now[:, fr], nxt[:, fr]),
            "rmse_jumps": rmse(pred[jumps], nxt[jumps]), "persistence_rmse_jumps": rmse(now[jumps], nxt[jumps]),
            "steps": len(nxt), "jump_steps": int(jumps.sum())}


def plot_prediction(path, time, predicted, actual, mode=None) -> tuple:
    """Selected mode's predicted vs actual next joint offsets q - q_default (paper Fig. 6),
    with ``prediction_error`` in the title. Returns ``(path, prediction_error)``."""
    error = prediction_error(predicted, actual)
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
    fig.suptitle(f"Predicted vs actual next joint offset (cf. paper Fig. 6): RMSE {error['rmse']:.4f} rad, "
                 f"persistence {error['persistence_rmse']:.4f} rad")
    return _save(fig, path), error


def tsne_embedding(x, perplexity: float = 30.0, seed: int = 0) -> np.ndarray:
    """2-D t-SNE (scikit-learn's Barnes-Hut ``TSNE``, PCA init) of ``x`` (N, D), each feature
    standardised first; the perplexity is capped at (N - 1) / 3 for short rollouts. It runs on
    one OpenMP thread: the same embedding for a seed on any machine, and for the <= ~1000
    points of a rollout no slower (several threads on busy cores are many times slower)."""
    from sklearn.manifold import TSNE
    from threadpoolctl import threadpool_limits

    x = np.asarray(x, np.float64)
    if x.ndim != 2 or len(x) < 4:
        raise ValueError(f"t-SNE needs an (N, D) array with at least 4 points, got shape {x.shape}")
    x = (x - x.mean(0)) / (x.std(0) + 1e-8)
    tsne = TSNE(2, perplexity=min(perplexity, (len(x) - 1) / 3.0), init="pca", random_state=seed)
    with threadpool_limits(1, user_api="openmp"):
        return tsne.fit_transform(x)


def separation(embedding, labels, k: int = 10) -> dict:
    """How clearly ``labels`` separate in a 2-D ``embedding`` (paper Sec. V-B, Fig. 10: "the
    latent space exhibits a clearly defined distribution across different modes"):

    - ``knn_agreement``: the mean fraction of each point's ``k`` nearest neighbours
      (scikit-learn ``NearestNeighbors``, the point itself left out) that share its label;
    - ``chance``: what a random embedding gives, sum_c n_c (n_c - 1) / (N (N - 1)) (the sum of
      squared label frequencies, drawn without replacement);
    - ``silhouette``: scikit-learn's ``silhouette_score`` (-1..1), None for a single label;
    - ``points``, ``k`` (capped at N - 1) and ``labels`` (how many distinct)."""
    from sklearn.metrics import silhouette_score
    from sklearn.neighbors import NearestNeighbors

    emb, labels = np.asarray(embedding, np.float64), np.asarray(labels).ravel()
    if emb.ndim != 2 or len(emb) != len(labels) or len(emb) < 2:
        raise ValueError(f"separation needs an (N, D) embedding with N >= 2 and N labels, "
                         f"got {emb.shape} and {labels.shape}")
    n = len(emb)
    k = int(min(k, n - 1))
    _, neighbours = NearestNeighbors(n_neighbors=k).fit(emb).kneighbors()    # each point itself left out
    agreement = float(np.mean(labels[neighbours] == labels[:, None]))
    counts = np.unique(labels, return_counts=True)[1]
    chance = float(np.sum(counts * (counts - 1)) / (n * (n - 1)))
    silhouette = float(silhouette_score(emb, labels)) if 2 <= len(counts) <= n - 1 else None
    return {"knn_agreement": agreement, "chance": chance, "silhouette": silhouette, "points": n,
            "k": k, "labels": int(len(counts))}


def _separation_text(sep: dict) -> str:
    sil = "n/a" if sep["silhouette"] is None else f"{sep['silhouette']:.2f}"
    return f"{sep['k']}-NN agreement {sep['knn_agreement']:.2f} (chance {sep['chance']:.2f}), silhouette {sil}"


def _subsample(max_points: int, seed: int, *arrays) -> list:
    """The same random ``max_points`` rows (in time order) of every array, or all rows."""
    n = len(arrays[0])
    if n <= max_points:
        return [np.asarray(a) for a in arrays]
    keep = np.sort(np.random.default_rng(seed).choice(n, max_points, replace=False))
    return [np.asarray(a)[keep] for a in arrays]


def _scatter_groups(ax, emb, labels, groups) -> None:
    """One scatter per ``(value, name, colour)`` of ``groups`` where ``labels == value``."""
    for value, name, color in groups:
        sel = labels == value
        if sel.any():
            ax.scatter(emb[sel, 0], emb[sel, 1], s=8, color=color, label=name)
    ax.legend(fontsize=8)
    ax.set_xticks([])
    ax.set_yticks([])


def _mode_groups(num_modes: int) -> list:
    return [(m, f"mode {m + 1}", mode_color(m)) for m in range(num_modes)]


def plot_tsne(path, hidden, mode, num_modes: int, max_points: int = 1000, seed: int = 0):
    """t-SNE of the actor's hidden-layer activations coloured by mode (paper Fig. 10), with the
    modes' ``separation`` in the title. Returns ``(path, separation)``."""
    hidden, mode = _subsample(max_points, seed, hidden, mode)
    emb = tsne_embedding(hidden, seed=seed)
    sep = separation(emb, mode)
    fig, ax = plt.subplots(figsize=(6.5, 6))
    _scatter_groups(ax, emb, mode, _mode_groups(num_modes))
    ax.set_title(f"t-SNE of the actor's hidden layer, {len(hidden)} steps (cf. paper Fig. 10)\n"
                 f"modes: {_separation_text(sep)}", fontsize=9)
    return _save(fig, path), sep


def plot_latent_tsne(path, latent, mode, push_indicator, num_modes: int, max_points: int = 1000,
                     seed: int = 0):
    """t-SNE of the selected mode's VAE latent z (the actor's input, eq. 6) over a rollout:
    left coloured by the automaton's mode, right by the task phase (push where the push
    indicator is > 0.5, else glide; the pairing of ``dhal_jax.eval.summarize``), each panel's
    ``separation`` in its title (paper Sec. V-B, Fig. 10). Returns
    ``(path, {"by_mode": separation, "by_phase": separation})``."""
    latent, mode, push = _subsample(max_points, seed, latent, mode, push_indicator)
    phase = (push > 0.5).astype(int)
    emb = tsne_embedding(latent, seed=seed)
    sep = {"by_mode": separation(emb, mode), "by_phase": separation(emb, phase)}
    fig, (by_mode, by_phase) = plt.subplots(1, 2, figsize=(12, 5.8))
    _scatter_groups(by_mode, emb, mode, _mode_groups(num_modes))
    by_mode.set_title(f"coloured by mode\n{_separation_text(sep['by_mode'])}", fontsize=9)
    _scatter_groups(by_phase, emb, phase, PHASE_GROUPS)
    by_phase.set_title(f"coloured by phase\n{_separation_text(sep['by_phase'])}", fontsize=9)
    fig.suptitle(f"t-SNE of the selected mode's latent z, {len(latent)} steps (cf. paper Fig. 10)")
    return _save(fig, path), sep


def read_metrics(path) -> list:
    """The records of a ``metrics.jsonl`` file (one JSON object a line; blank lines skipped);
    ValueError naming the first line that is not one."""
    try:
        text = Path(path).read_text()
    except UnicodeDecodeError:
        raise ValueError(f"{path} is not text (not a metrics.jsonl)") from None
    records = []
    for n, line in enumerate(text.splitlines(), 1):
        if line.strip():
            try:
                records.append(json.loads(line))
            except json.JSONDecodeError:
                raise ValueError(f"{path}: line {n} is not JSON") from None
            if not isinstance(records[-1], dict):
                raise ValueError(f"{path}: line {n} is not a JSON object")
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


def plot_seed_bands(path, panels: dict, xlabel: str, title: str, log_y: bool = False) -> Path:
    """One panel per entry of ``panels`` (``{panel title: {label: curve}}``, a curve being
    ``{"iteration", "mean", "min", "max"}`` lists): the mean over seeds as a line, min to max
    shaded (paper Figs. 7 and 8)."""
    fig, axes = plt.subplots(1, len(panels), figsize=(max(6.4, 4.6 * len(panels)), 4.2), squeeze=False)
    for ax, (name, curves) in zip(axes[0], panels.items()):
        for i, (label, c) in enumerate(curves.items()):
            ax.plot(c["iteration"], c["mean"], lw=1.6, color=f"C{i}", label=label)
            ax.fill_between(c["iteration"], c["min"], c["max"], color=f"C{i}", alpha=0.2, lw=0)
        ax.set_title(name)
        ax.set_xlabel(xlabel)
        ax.grid(alpha=0.3)
        if log_y:
            ax.set_yscale("log")
    axes[0][0].legend(fontsize=8)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def plot_mode_identification(path, time, state, true_mode, identified: dict, title: str) -> Path:
    """The state over time (top, shaded by the true mode) and one band per model in
    ``identified`` (``{label: modes}``, already mapped onto the true modes' labels) coloured
    by the mode it identifies, under a band of the true modes."""
    time, state = np.asarray(time), np.asarray(state)
    rows = {"true": np.asarray(true_mode), **{k: np.asarray(v) for k, v in identified.items()}}
    fig, axes = plt.subplots(1 + len(rows), 1, figsize=(10, 2.4 + 0.6 * len(rows)), sharex=True,
                             gridspec_kw={"height_ratios": [4] + [1] * len(rows)})
    _shade_modes(axes[0], time, rows["true"])
    for j in range(state.shape[1]):
        axes[0].plot(time, state[:, j], lw=1.2, label=f"x{j + 1}")
    axes[0].legend(loc="upper right", fontsize=8)
    for ax, (label, modes) in zip(axes[1:], rows.items()):
        _shade_modes(ax, time, modes)
        ax.set_yticks([])
        ax.set_ylabel(label, rotation=0, ha="right", va="center")
    axes[-1].set_xlabel("step")
    _mode_legend(fig, range(int(max(m.max() for m in rows.values())) + 1))
    fig.suptitle(title)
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
        path = Path(args.out or run / "training_curves.png")
        check_writable(path)
        path = plot_training_curves(path, metrics)
    except (OSError, ValueError) as err:
        print(f"error: {str(err).splitlines()[0]}", file=sys.stderr)
        return 2
    print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Figures (Fig. 6, 9, 10, the latent map, training curves), t-SNE and the headless mp4 renderer."""

import json

import imageio.v3 as iio
import jax
import mujoco
import numpy as np
import pytest

from dhal_jax.resources import mjcf_path
from dhal_jax.io import plots, video
from dhal_jax.io.style import mode_color
from rollout_fakes import synthetic_rollout


def _is_png(path):
    return path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_mode_segments():
    assert plots.mode_segments(np.array([0, 0, 2, 2, 2, 1])) == [(0, 2, 0), (2, 5, 2), (5, 6, 1)]


def test_rollout_figures(tmp_path):
    steps = synthetic_rollout(length=60, num_modes=3)
    fig9 = plots.plot_modes(tmp_path / "fig9.png", steps["time"], steps["q"], steps["mode"], 3)
    fig6, error = plots.plot_prediction(tmp_path / "fig6.png", steps["time"], steps["predicted_dynamics"],
                                        steps["actual_dynamics"], steps["mode"])
    assert _is_png(fig9) and _is_png(fig6)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fig6.png", "fig9.png"]
    assert error["steps"] == 59 and error["rmse"] >= 0 and error["persistence_rmse"] >= 0


def test_prediction_error_against_persistence():
    """An exact predictor scores 0 beside persistence; predicting 'no change' scores exactly
    persistence; the front-right leg is the first three joint offsets."""
    actual = synthetic_rollout(length=40, num_modes=3)["actual_dynamics"]
    exact = plots.prediction_error(actual, actual)
    assert exact["rmse"] == 0 and exact["rmse_FR"] == 0 and exact["persistence_rmse"] > 0
    lagged = np.concatenate([actual[:1], actual[:-1]])            # predicts the current offsets
    same = plots.prediction_error(lagged, actual)
    assert same["rmse"] == pytest.approx(same["persistence_rmse"])
    assert same["rmse_FR"] == pytest.approx(same["persistence_rmse_FR"])
    assert same["rmse_jumps"] == pytest.approx(same["persistence_rmse_jumps"])
    assert same["persistence_rmse_jumps"] > same["persistence_rmse"]
    assert exact["jump_steps"] == 4                                # the tenth of 39 steps that change most
    dq = actual[:, plots.DQ_SLICE]
    assert exact["persistence_rmse_FR"] == pytest.approx(float(np.sqrt(np.mean((dq[1:, :3] - dq[:-1, :3]) ** 2))))
    with pytest.raises(ValueError, match="at least 2 steps"):
        plots.prediction_error(actual[:1], actual[:1])


def _clusters(n_per=50, dim=32, seed=0):
    rng = np.random.default_rng(seed)
    labels = np.repeat(np.arange(3), n_per)
    centres = rng.normal(size=(3, dim)) * 0.6
    return centres[labels] + rng.normal(size=(3 * n_per, dim)) * 0.5, labels


def test_tsne_separates_clusters(tmp_path):
    x, labels = _clusters()
    y = plots.tsne_embedding(x, perplexity=20)
    assert y.shape == (150, 2)
    d = ((y[:, None] - y[None]) ** 2).sum(-1)
    np.fill_diagonal(d, np.inf)
    assert (labels[d.argmin(1)] == labels).mean() > 0.95
    within = np.mean([np.linalg.norm(y[labels == c] - y[labels == c].mean(0), axis=1).mean()
                      for c in range(3)])
    between = np.linalg.norm(y[labels == 0].mean(0) - y[labels == 1].mean(0))
    assert between > 2 * within
    np.testing.assert_array_equal(plots.tsne_embedding(x, perplexity=20), y)   # seeded
    assert _is_png(plots.plot_tsne(tmp_path / "fig10.png", x, labels, 3)[0])


def test_tsne_of_a_short_rollout_and_bad_input():
    x, _ = _clusters(n_per=3, dim=4)            # 9 points: perplexity capped at (9 - 1) / 3
    assert plots.tsne_embedding(x).shape == (9, 2)
    with pytest.raises(ValueError, match="at least 4 points"):
        plots.tsne_embedding(np.zeros((3, 2)))
    with pytest.raises(ValueError, match="at least 4 points"):
        plots.tsne_embedding(np.zeros(10))


def test_separation_against_chance():
    rng = np.random.default_rng(0)
    labels = np.repeat(np.arange(3), [60, 30, 10])              # unequal: chance is not 1/3
    centres = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]])
    emb = centres[labels] + rng.normal(size=(100, 2))
    chance = (60 * 59 + 30 * 29 + 10 * 9) / (100 * 99)
    sep = plots.separation(emb, labels, k=5)
    assert sep["knn_agreement"] > 0.98 and sep["silhouette"] > 0.7
    assert sep["chance"] == pytest.approx(chance) and (sep["points"], sep["k"], sep["labels"]) == (100, 5, 3)
    shuffled = [plots.separation(emb, rng.permutation(labels), k=5) for _ in range(5)]
    assert abs(np.mean([s["knn_agreement"] for s in shuffled]) - chance) < 0.05
    assert all(s["silhouette"] < 0.1 for s in shuffled)
    one = plots.separation(emb, np.zeros(100, int))
    assert one["silhouette"] is None and one["knn_agreement"] == one["chance"] == 1.0
    assert plots.separation(emb[:3], labels[:3], k=10)["k"] == 2  # capped at N - 1
    json.dumps(sep)
    with pytest.raises(ValueError, match="embedding"):
        plots.separation(emb, labels[:50])


def test_tsne_figures_report_separation(tmp_path):
    x, labels = _clusters(n_per=20, dim=8)
    path, sep = plots.plot_tsne(tmp_path / "fig10.png", x, labels, 3)
    assert _is_png(path) and sep["points"] == 60 and sep["knn_agreement"] > 0.9 > 0.4 > sep["chance"]
    path, sep = plots.plot_latent_tsne(tmp_path / "latent.png", x, labels, labels == 1, 3)
    assert _is_png(path) and set(sep) == {"by_mode", "by_phase"}
    assert sep["by_phase"]["labels"] == 2
    assert sep["by_phase"]["chance"] == pytest.approx((40 * 39 + 20 * 19) / (60 * 59))


def test_latent_tsne_figure(tmp_path, monkeypatch):
    latent, mode = _clusters(n_per=40, dim=20)
    push = (mode == 1).astype(np.float32)
    assert _is_png(plots.plot_latent_tsne(tmp_path / "latent_tsne.png", latent, mode, push, 3)[0])
    assert [p.name for p in tmp_path.iterdir()] == ["latent_tsne.png"]
    figures = []
    monkeypatch.setattr(plots, "_save", lambda fig, path: figures.append(fig))
    plots.plot_latent_tsne(tmp_path / "x.png", latent, mode, push, 3, max_points=100)
    by_mode, by_phase = figures[0].axes
    counts = lambda ax: {c.get_label(): len(c.get_offsets()) for c in ax.collections}
    kept_latent, kept_mode, kept_push = plots._subsample(100, 0, latent, mode, push)
    rows = [int(np.flatnonzero((latent == r).all(1))[0]) for r in kept_latent]
    assert rows == sorted(set(rows)) and np.array_equal(kept_mode, mode[rows])   # same rows, in time order
    assert counts(by_mode) == {f"mode {m + 1}": int(np.sum(kept_mode == m)) for m in range(3)}
    assert counts(by_phase) == {"glide": int(np.sum(kept_push < 0.5)), "push": int(np.sum(kept_push > 0.5))}


def test_training_curves(tmp_path, capsys):
    metrics = tmp_path / "metrics.jsonl"
    metrics.write_text("\n".join(json.dumps({"iteration": i, "env_steps": 100 * i, "reward/glide": 0.1 * i,
                                             "reward/push": 0.2, "reward/sim2real": -0.1, "lr": 1e-3})
                                 for i in range(5)) + "\n")
    assert plots.reward_group_keys(plots.read_metrics(metrics)) == {
        "glide": "reward/glide", "push": "reward/push", "sim2real": "reward/sim2real"}
    assert _is_png(plots.plot_training_curves(tmp_path / "curves.png", metrics))
    assert plots.main([str(tmp_path), "--out", str(tmp_path / "cli.png")]) == 0
    assert _is_png(tmp_path / "cli.png")
    capsys.readouterr()
    assert plots.main([str(tmp_path / "missing")]) == 2
    assert capsys.readouterr().err == f"error: no metrics.jsonl in {tmp_path / 'missing'}\n"
    assert plots.main([]) == 2                     # no run directory: one line, no usage block
    assert capsys.readouterr().err == "error: the following arguments are required: run\n"
    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"lr": 1}\n')
    with pytest.raises(ValueError, match="no reward-group"):
        plots.plot_training_curves(tmp_path / "x.png", bad)


def test_led_bar_colours():
    frame = np.zeros((48, 64, 3), np.uint8)
    out = video.draw_led_bar(frame, 2, np.array([0.5, 0.25, 0.25]))
    assert tuple(out[0, 0]) == tuple((np.array(mode_color(2)) * 255).astype(np.uint8))
    band = out[video.LED_HEIGHT]
    assert tuple(band[10]) == tuple((np.array(mode_color(0)) * 255).astype(np.uint8))
    assert tuple(band[40]) == tuple((np.array(mode_color(1)) * 255).astype(np.uint8))
    assert tuple(band[60]) == tuple((np.array(mode_color(2)) * 255).astype(np.uint8))
    assert not frame.any()


def test_video_of_scene_has_expected_frames(tmp_path):
    model = mujoco.MjModel.from_xml_path(str(mjcf_path("scene_flat.xml")))
    length = 9
    qpos = np.tile(model.qpos0, (length, 1))
    qpos[:, 0] = np.linspace(0.0, 0.3, length)       # slide the trunk's free joint
    mode = np.array([0, 0, 0, 1, 1, 1, 2, 2, 2])
    path = video.write_rollout_video(tmp_path / "rollout.mp4", model, qpos, mode,
                                     np.full((length, 3), 1 / 3), control_dt=0.02, stride=2,
                                     width=160, height=128)
    frames = iio.imread(path)
    assert frames.shape == (5, 128, 160, 3)
    led = frames[:, 4, 80].astype(int)               # LED bar of frames at steps 0, 2, 4, 6, 8
    want = [(np.array(mode_color(m)) * 255).astype(int) for m in mode[::2]]
    assert np.abs(led - np.array(want)).max() < 40
    assert frames[:, 40:].std() > 5                   # the scene itself was drawn
    assert [p.name for p in tmp_path.iterdir()] == ["rollout.mp4"]


def test_video_rejects_wrong_qpos(tmp_path):
    model = mujoco.MjModel.from_xml_path(str(mjcf_path("scene_flat.xml")))
    with pytest.raises(ValueError, match="qpos"):
        video.write_rollout_video(tmp_path / "x.mp4", model, np.zeros((3, 2)), np.zeros(3, int))


def test_label_is_drawn_in_the_corner():
    frame = np.full((96, 160, 3), 128, np.uint8)
    out = video.draw_label(frame, "mode 2   t = 1.20 s")
    changed = np.any(out != frame, axis=-1)
    rows, cols = np.nonzero(changed)
    assert rows.min() > 96 // 2 and cols.min() < 10            # bottom-left only
    assert (out[changed] == 255).all(-1).any() and (out[changed] == 0).all(-1).any()
    assert (frame == 128).all()


def _backend_error(monkeypatch, **patches):
    for name, value in patches.items():
        if value is None:
            monkeypatch.delattr(mujoco, name)
        else:
            monkeypatch.setattr(mujoco, name, value)
    video.select_gl_backend.cache_clear()
    try:
        with pytest.raises(video.RenderError) as err:
            video.select_gl_backend()
    finally:
        video.select_gl_backend.cache_clear()
    message = str(err.value)
    assert "\n" not in message and "libosmesa6" in message and "MUJOCO_GL=egl" in message
    return message


def test_unloadable_backend_is_a_clear_error(monkeypatch):
    monkeypatch.setenv("MUJOCO_GL", "egl")
    assert "could not load the OpenGL backend MUJOCO_GL='egl'" in _backend_error(monkeypatch, GLContext=None)


def test_no_working_backend_is_a_clear_error(monkeypatch):
    def no_context(*args, **kwargs):
        raise RuntimeError("eglInitialize failed\nsecond line")

    backend = mujoco.GLContext.__module__.rsplit(".", 1)[-1]
    message = _backend_error(monkeypatch, Renderer=no_context)
    assert message.startswith(f"cannot render with MUJOCO_GL={backend} "
                              "(RuntimeError: eglInitialize failed)")


# --- a short real rollout of a fresh policy (shares its compile with tests/test_eval.py) ---

SECONDS = 1.0


@pytest.fixture(scope="module")
def played(tmp_path_factory):
    from dhal_jax.envs.config import EnvConfig
    from dhal_jax.eval import scenario_config
    from dhal_jax.play import play
    from dhal_jax.rollout import cached_env
    from rollout_fakes import fresh_params, small_learner_config

    cfg = small_learner_config()
    env = cached_env("skateboard", scenario_config(EnvConfig(), "ceramic", SECONDS))
    params = fresh_params(env.obs_spec, cfg)
    out = tmp_path_factory.mktemp("play")
    summary = play(params, cfg, EnvConfig(), out, seconds=SECONDS, width=160, height=128)
    return env, params, cfg, out, summary


@pytest.mark.filterwarnings("ignore:os.fork:RuntimeWarning")   # imageio starts ffmpeg (fork + exec)
def test_play_writes_every_output(played):
    from dhal_jax.play import OUTPUTS

    env, _, _, out, summary = played
    assert sorted(p.name for p in out.iterdir()) == sorted(OUTPUTS)
    steps = env.config.episode_steps
    assert iio.imread(out / "rollout.mp4").shape[0] == (steps + 1) // 2
    for name in ("fig9_modes.png", "fig6_prediction.png", "fig10_tsne.png", "latent_tsne.png"):
        assert _is_png(out / name)
    from mcap.reader import make_reader
    with open(out / "rollout.mcap", "rb") as f:
        stats = make_reader(f).get_summary().statistics
    assert set(stats.channel_message_counts.values()) == {1, steps}   # static scene once
    assert summary["episodes"] == 1 and set(summary["files"]) == {"mcap", "fig9", "fig6", "fig10", "latent_tsne", "video"}
    assert set(summary["tsne"]) == {"hidden_by_mode", "latent_by_mode", "latent_by_phase"}
    assert all(s["points"] == steps and 0 <= s["chance"] <= 1 for s in summary["tsne"].values())


def test_rollout_records_are_aligned(played):
    from dhal_jax.envs import robot
    from dhal_jax.io.record import DYNAMICS_NAMES
    from dhal_jax.rollout import run_rollout

    env, params, cfg, _, _ = played
    _, rec = run_rollout(env, params, cfg, jax.random.PRNGKey(0), 1, env.config.episode_steps)
    live = np.cumsum(rec["done"][0]) == 0
    dq = slice(DYNAMICS_NAMES.index("dq_FR_hip_joint"), DYNAMICS_NAMES.index("dq_RL_calf_joint") + 1)
    # obs["dynamics"] of step t is the clean frame of the pose recorded at step t
    np.testing.assert_allclose(rec["actual_dynamics"][0, live, dq],
                               rec["q"][0, live] - robot.DEFAULT_POSE, atol=1e-5)
    assert np.all(rec["mode"] == rec["mode_probs"].argmax(-1))
    pred_contacts = rec["predicted_dynamics"][..., -3:]
    assert np.all((pred_contacts >= 0) & (pred_contacts <= 1))
    assert rec["hidden"].shape[-1] == cfg.actor_hidden[-1]
    assert rec["latent"].shape[-1] == cfg.latent_dim          # the input of latent_tsne.png
    np.testing.assert_allclose(rec["time"][0, :3], np.array([1, 2, 3]) * env.config.control_dt, rtol=1e-6)
    np.testing.assert_allclose(rec["command"][0, 0], [1.0, 0.0, 0.0])


def test_play_cli_errors(monkeypatch, tmp_path, capsys):
    from dhal_jax import cli, play

    monkeypatch.setattr(cli, "SHIPPED_POLICY", tmp_path / "no_policy")
    assert play.main(["--out", str(tmp_path / "out")]) == 2
    assert capsys.readouterr().err == "error: no shipped policy in dhal_jax/assets/policy; pass --checkpoint\n"
    assert play.main(["--checkpoint", str(tmp_path), "--command", "fast"]) == 2
    assert "--command" in capsys.readouterr().err

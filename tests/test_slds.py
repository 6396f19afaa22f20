"""Hybrid-system check (paper appendix): the automaton + per-mode VAEs on a switching linear
system with known modes: K = 3 recovers the true modes and predicts better than K = 1; the
CLI writes its JSON and the identification figure.
"""

import contextlib
import dataclasses
import io
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dhal_jax import learner
from dhal_jax.experiments import slds


CFG = slds.SLDSConfig()


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    """The CLI's JSON with the defaults for K = 1 and 3 (``python -m dhal_jax.experiments.slds
    --modes 1,3 --out DIR``), and DIR."""
    out_dir = tmp_path_factory.mktemp("slds")
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert slds.main(["--modes", "1,3", "--out", str(out_dir)]) == 0
    return json.loads(out.getvalue()), out_dir


@pytest.fixture(scope="module")
def result(written):
    return written[0]["results"]


def test_three_modes_recover_the_true_modes_and_predict_better(result):
    assert result["K3"]["mode_accuracy"] >= 0.9, result
    assert result["K3"]["prediction_mse"] <= 0.7 * result["K1"]["prediction_mse"], result


def test_models_are_fitted_and_use_their_modes(result):
    rng = np.random.default_rng(CFG.seed)
    slds.simulate(rng, CFG.num_train, CFG)
    _, target, modes = slds.windows(*slds.simulate(rng, CFG.num_test, CFG), CFG.history)
    # K = 1: accuracy is the majority mode's share; both models predict far better than the mean
    assert result["K1"]["mode_accuracy"] == pytest.approx(np.bincount(modes).max() / len(modes))
    for k in ("K1", "K3"):
        assert result[k]["prediction_mse"] < 0.25 * target.var(0).mean(), result
    usage = np.asarray(result["K3"]["mode_usage"]) / len(modes)
    assert usage.min() > 0.05, result


def test_simulation_follows_its_modes():
    cfg = slds.SLDSConfig(num_train=4, length=30, noise=0.0)
    frames, modes = slds.simulate(np.random.default_rng(0), 4, cfg)
    assert set(np.unique(modes)) <= set(range(slds.NUM_MODES))
    mats = slds.mode_matrices()
    d = slds.STATE_DIM
    pred = np.einsum("ntij,ntj->nti", mats[modes], frames[:, :-1, :d]) + slds.mode_offsets()[modes]
    np.testing.assert_allclose(frames[:, 1:, :d], pred, rtol=1e-5, atol=1e-6)
    hist, target, m = slds.windows(frames, modes, cfg.history)
    assert hist.shape[1:] == (cfg.history, frames.shape[-1]) and target.shape == (len(m), d)
    np.testing.assert_array_equal(hist[:, -1, :d], frames[:, cfg.history - 1:-1, :d].reshape(-1, d))


def test_linear_vae_is_affine_in_the_history():
    lcfg = slds.learner_config(1, CFG)
    spec = slds.obs_spec(CFG)
    params = learner.init_learner(jax.random.key(0), spec, lcfg).params
    a, b = jax.random.normal(jax.random.key(1), (2, 4, CFG.history, slds.STATE_DIM + 1))
    f = lambda h: learner.predict_dynamics(params, h, lcfg)[0]
    np.testing.assert_allclose(f(a + b) - f(a), f(b) - f(jnp.zeros_like(b)), atol=1e-4)
    # the paper's (ELU) VAE is not
    elu = dataclasses.replace(lcfg, vae_linear=False)
    params = learner.init_learner(jax.random.key(0), spec, elu).params
    g = lambda h: learner.predict_dynamics(params, h, elu)[0]
    assert np.abs(g(a + b) - g(a) - g(b) + g(jnp.zeros_like(b))).max() > 1e-3


def test_best_matching_accuracy():
    true = np.array([0, 0, 1, 1, 2, 2])
    assert slds.best_matching_accuracy(np.array([2, 2, 0, 0, 1, 1]), true, 3, 3) == 1.0
    assert slds.best_matching_accuracy(np.zeros(6, int), true, 1, 3) == pytest.approx(1 / 3)
    # one-to-one up to the true count: two true modes merged into one predicted mode cost
    assert slds.best_matching_accuracy(np.array([0, 0, 1, 1, 1, 1]), true, 3, 3) == pytest.approx(2 / 3)
    # more modes than true ones: a true mode split over two predicted modes costs nothing
    assert slds.best_matching_accuracy(np.array([0, 3, 1, 1, 2, 2]), true, 4, 3) == 1.0
    np.testing.assert_array_equal(slds.best_label_map(np.array([0, 3, 1, 1, 2, 2]), true, 4, 3), [0, 1, 2, 0])


def test_cli_rejects_bad_overrides(capsys):
    assert slds.main(["steps=0"]) == 2
    assert "steps must be >= 1" in capsys.readouterr().err
    assert slds.main(["nonsense=1"]) == 2
    err = capsys.readouterr().err
    assert "unknown SLDSConfig key 'nonsense'; keys: num_train," in err and err.count("\n") == 1
    assert slds.main(["steps"]) == 2
    assert slds.main(["--K", "3"]) == 2       # an unknown option: one line, no usage dump
    assert capsys.readouterr().err.splitlines()[-1] == "error: unrecognized arguments: --K"
    assert slds.main(["--modes", "0,2"]) == 2
    assert capsys.readouterr().err == "error: --modes must be distinct integers >= 1, got '0,2'\n"


def test_cli_prints_and_writes_json_and_the_figure(written):
    printed, out_dir = written
    assert set(printed["results"]) == {"K1", "K3"}
    assert {"mode_accuracy", "prediction_mse", "label_map"} <= set(printed["results"]["K3"])
    assert printed["config"]["seed"] == 0 and printed["noise_floor_mse"] == pytest.approx(CFG.noise ** 2)
    assert json.loads((out_dir / "slds_seed0.json").read_text()) == printed
    assert (out_dir / "mode_identification_seed0.png").stat().st_size > 0

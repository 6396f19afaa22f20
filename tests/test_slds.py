"""Hybrid-system check (paper appendix): the automaton + per-mode VAEs on a switching linear
system with known modes.

The paper's claims (K = 3 recovers the true modes, and predicts better than K = 1) are NOT
reproduced yet (see the experiment's docstring); these tests pin the pipeline: simulation,
windows, label matching, CLI, and that both models are fitted and K = 3 keeps all modes in use.
"""

import contextlib
import io
import json

import numpy as np
import pytest

from dhal_jax.experiments import slds


CFG = slds.SLDSConfig(num_train=128, num_test=32, steps=300)


@pytest.fixture(scope="module")
def result():
    """The CLI's JSON for CFG (``python -m dhal_jax.experiments.slds num_train=128 ...``)."""
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert slds.main(["num_train=128", "num_test=32", "steps=300"]) == 0
    return json.loads(out.getvalue())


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
    pred = np.einsum("ntij,ntj->nti", mats[modes], frames[:, :-1, :d])
    np.testing.assert_allclose(frames[:, 1:, :d], pred, rtol=1e-5, atol=1e-6)
    hist, target, m = slds.windows(frames, modes, cfg.history)
    assert hist.shape[1:] == (cfg.history, frames.shape[-1]) and target.shape == (len(m), d)
    np.testing.assert_array_equal(hist[:, -1, :d], frames[:, cfg.history - 1:-1, :d].reshape(-1, d))


def test_best_matching_accuracy():
    true = np.array([0, 0, 1, 1, 2, 2])
    assert slds.best_matching_accuracy(np.array([2, 2, 0, 0, 1, 1]), true, 3, 3) == 1.0
    assert slds.best_matching_accuracy(np.zeros(6, int), true, 1, 3) == pytest.approx(1 / 3)
    with pytest.raises(ValueError, match="exceeds"):
        slds.best_matching_accuracy(true, true, 4, 3)


def test_cli_rejects_bad_overrides(capsys):
    assert slds.main(["steps=0"]) == 2
    assert "steps must be >= 1" in capsys.readouterr().err
    assert slds.main(["nonsense=1"]) == 2
    assert slds.main(["steps"]) == 2


def test_cli_prints_json(result):
    assert set(result) == {"K1", "K3"} and {"mode_accuracy", "prediction_mse"} <= set(result["K3"])

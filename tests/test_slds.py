"""Hybrid-system check (paper appendix): the automaton finds the known modes of a switching
linear system, and K = 3 predicts the next state better than K = 1."""

import json

import numpy as np
import pytest

from dhal_jax.experiments import slds


@pytest.fixture(scope="module")
def result():
    return slds.run(slds.SLDSConfig())


def test_three_modes_are_identified(result):
    assert result["K3"]["mode_accuracy"] >= 0.9, result


def test_three_modes_predict_better_than_one(result):
    assert result["K3"]["prediction_mse"] < 0.7 * result["K1"]["prediction_mse"], result


def test_simulation_follows_its_modes():
    cfg = slds.SLDSConfig(num_train=4, length=30, noise=0.0)
    frames, modes = slds.simulate(np.random.default_rng(0), 4, cfg)
    assert set(np.unique(modes)) <= set(range(slds.NUM_MODES))
    mats = slds.mode_matrices(cfg)
    d = cfg.state_dim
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


def test_cli_prints_json(capsys):
    assert slds.main(["steps=2", "num_train=2", "num_test=2", "length=16", "batch_size=8"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) == {"K1", "K3"} and {"mode_accuracy", "prediction_mse"} <= set(out["K3"])

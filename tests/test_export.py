"""The exported numpy controller matches the JAX policy (deterministic mode and Beta mean)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dhal_jax import export
from dhal_jax.envs.types import ObsSpec
from dhal_jax.learner import LearnerConfig, act
from rollout_fakes import fresh_params, save_fake_checkpoint

SPEC = ObsSpec(history=20, frame=48, critic=16, dynamics=33, contacts=3, action=12)


def _sharpened(params):
    """Fresh parameters with a larger actor output layer, so the Beta means spread over [-h, h]."""
    net = jax.tree.map(lambda x: x, params.network)
    last = net["actor"]["MLP_0"]["Dense_3"]
    net["actor"]["MLP_0"]["Dense_3"] = {"kernel": last["kernel"] * 300.0, "bias": last["bias"]}
    return params.replace(network=net)


@pytest.fixture(scope="module", params=["beta", "gaussian"])
def exported(request, tmp_path_factory):
    cfg = LearnerConfig(policy=request.param)
    params = _sharpened(fresh_params(SPEC, cfg, seed=3))
    path = export.export_policy(tmp_path_factory.mktemp("export") / "policy.npz", params, cfg)
    return cfg, params, path


def test_numpy_policy_matches_jax(exported):
    cfg, params, path = exported
    histories = jax.random.normal(jax.random.PRNGKey(0), (24, SPEC.history, SPEC.frame)) * 2.0
    obs = {"actor": histories, "critic": jnp.zeros((24, SPEC.critic))}
    action, info = jax.jit(lambda o: act(params, o, jax.random.PRNGKey(1), cfg, deterministic=True))(obs)
    policy = export.numpy_policy(path)
    weights, meta = export.load_weights(path)
    modes = []
    for i in range(len(histories)):
        a, mode = policy(np.asarray(histories[i]))
        modes.append(mode)
        assert mode == int(info["mode"][i])
        np.testing.assert_allclose(a, np.asarray(action[i]), atol=1e-5)
        out = export.forward(weights, meta, np.asarray(histories[i]))
        np.testing.assert_allclose(out["mode_probs"], np.asarray(info["mode_probs"][i]), atol=1e-5)
        np.testing.assert_allclose(out["latent"], np.asarray(info["latent"][i]), atol=1e-4)
    assert np.ptp(np.asarray(action)) > 0.5          # the comparison is not between near-zeros
    assert len(set(modes)) > 1                        # several modes were exercised


def test_export_holds_only_the_deployable_controller(exported):
    _, _, path = exported
    weights, meta = export.load_weights(path)
    assert {k.split("/")[0] for k in weights} == {"selector", "encoders", "actor"}
    assert not any("logvar" in k for k in weights)
    assert meta["num_modes"] == 3 and meta["history"] == 20 and meta["encoder_strides"] == [2, 2]


def test_bad_inputs_are_clear_errors(exported, tmp_path):
    _, params, path = exported
    policy = export.numpy_policy(path)
    with pytest.raises(ValueError, match="history must have shape"):
        policy(np.zeros((10, 48)))
    with pytest.raises(ValueError, match="only the DHAL actor"):
        export.export_arrays(params, LearnerConfig(actor_input="privileged"))
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="cannot read exported policy"):
        export.load_weights(junk)


def test_cli_exports_a_checkpoint(exported, tmp_path, capsys):
    cfg, params, _ = exported
    run = save_fake_checkpoint(tmp_path / "run", params, cfg)
    out = tmp_path / "policy.npz"
    assert export.main(["--checkpoint", str(run), "--out", str(out)]) == 0
    assert "exported" in capsys.readouterr().out
    weights, meta = export.load_weights(out)
    np.testing.assert_array_equal(weights["selector/Dense_0/kernel"],
                                  np.asarray(params.network["selector"]["Dense_0"]["kernel"]))
    assert meta["policy"] == cfg.policy and meta["control_dt"] == 0.02
    assert export.main(["--checkpoint", str(tmp_path / "missing")]) == 2
    assert capsys.readouterr().err.startswith("error: no such run")

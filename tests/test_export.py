"""The ONNX export of the shipped policy reproduces the JAX policy in onnxruntime."""

import dataclasses
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dhal_jax import export
from dhal_jax.cli import load_skateboard_policy
from dhal_jax.eval import scenario_config
from dhal_jax.learner import LearnerConfig, act, small_config
from dhal_jax.rollout import cached_env, run_episodes
from rollout_fakes import fresh_params, save_fake_checkpoint

#: ONNX (float32 graph) against the shipped bfloat16 policy on a real rollout: the largest
#: action difference (actions in [-3, 3]; x ACTION_SCALE 0.25 in rad) and the mode agreement.
BF16_ACTION_ATOL = 0.1
BF16_MODE_AGREEMENT = 0.98


def _jax_policy(params, cfg, history):
    obs = {"actor": jnp.asarray(history), "critic": jnp.zeros((len(history), params.obs_spec.critic))}
    action, info = jax.jit(lambda o: act(params, o, jax.random.PRNGKey(1), cfg, deterministic=True))(obs)
    return np.asarray(action), np.asarray(info["mode"]), np.asarray(info["mode_probs"])


@pytest.fixture(scope="module")
def shipped(tmp_path_factory):
    """The shipped policy, its export and the histories of a short rollout (the same rollout
    as tests/test_mode_fit.py: one compile)."""
    policy = load_skateboard_policy()
    path = tmp_path_factory.mktemp("export") / "policy.onnx"
    result = export.export_onnx(path, policy.params, policy.learner_config, policy.env_config)
    cfg = scenario_config(policy.env_config, "ceramic", 2.0)
    _, rec = run_episodes(cached_env("skateboard", cfg), policy.params, policy.learner_config,
                          jax.random.PRNGKey(0), 2, cfg.episode_steps, record_history=True)
    return policy, path, result, rec


def test_onnx_matches_the_float32_policy_on_a_rollout(shipped):
    policy, path, result, rec = shipped
    assert result["exported"] == str(path) and result["check_action_error"] <= export.CHECK_ATOL
    history = rec["history"].reshape((-1,) + rec["history"].shape[2:])
    out = export.OnnxPolicy(path)(history)
    cfg32 = dataclasses.replace(policy.learner_config, compute_dtype="float32")
    action, mode, probs = _jax_policy(policy.params, cfg32, history)
    np.testing.assert_allclose(out["action"], action, atol=2e-5)
    np.testing.assert_array_equal(out["mode"], mode)
    np.testing.assert_allclose(out["mode_probs"], probs, atol=1e-5)
    assert out["mode"].dtype == np.int32 and out["action"].dtype == np.float32
    assert len(np.unique(mode)) > 1 and np.ptp(action) > 1.0   # several modes, actions spread
    single = export.OnnxPolicy(path)(history[7])                  # one (H, F) history
    np.testing.assert_allclose(single["action"], out["action"][7], atol=1e-6)
    assert single["mode"] == out["mode"][7]


def test_onnx_against_the_bfloat16_policy(shipped):
    policy, path, _, rec = shipped
    assert policy.learner_config.compute_dtype == "bfloat16"
    history = rec["history"].reshape((-1,) + rec["history"].shape[2:])
    out = export.OnnxPolicy(path)(history)
    action, mode, _ = _jax_policy(policy.params, policy.learner_config, history)
    assert np.abs(out["action"] - action).max() < BF16_ACTION_ATOL
    assert np.mean(out["mode"] == mode) >= BF16_MODE_AGREEMENT
    # the rollout itself ran the bfloat16 policy
    np.testing.assert_array_equal(rec["mode"].reshape(-1), mode)


def test_metadata_describes_the_controller(shipped):
    _, path, _, _ = shipped
    meta = export.OnnxPolicy(path).meta
    assert meta["format"] == export.FORMAT and meta["outputs"] == ["action", "mode", "mode_probs"]
    assert (meta["num_modes"], meta["history"], meta["frame"], meta["action"]) == (3, 20, 48, 12)
    assert sum(size for _, size in meta["frame_layout"]) == meta["frame"]
    assert meta["trained_compute_dtype"] == "bfloat16" and meta["graph_dtype"] == "float32"
    assert len(meta["default_pose"]) == len(meta["joint_names"]) == 12 and meta["control_dt"] == 0.02


def test_gaussian_policy_exports(tmp_path):
    from dhal_jax.envs.types import ObsSpec

    spec = ObsSpec(history=20, frame=48, critic=16, dynamics=33, contacts=3, action=12)
    cfg = small_config(policy="gaussian")
    params = fresh_params(spec, cfg, seed=3)
    net = jax.tree.map(lambda x: x, params.network)          # spread the means past the bound
    last = net["actor"]["MLP_0"]["Dense_1"]
    net["actor"]["MLP_0"]["Dense_1"] = {"kernel": last["kernel"] * 3000.0, "bias": last["bias"]}
    params = params.replace(network=net)
    export.export_onnx(tmp_path / "g.onnx", params, cfg)
    history = np.random.default_rng(0).normal(size=(32, 20, 48)).astype(np.float32)
    out = export.OnnxPolicy(tmp_path / "g.onnx")(history)
    action, mode, _ = _jax_policy(params, cfg, history)
    np.testing.assert_allclose(out["action"], action, atol=1e-5)
    np.testing.assert_array_equal(out["mode"], mode)
    assert np.abs(action).max() == cfg.action_bound               # the clip is in the graph


def test_bad_inputs_are_clear_errors(shipped, tmp_path):
    policy, path, _, _ = shipped
    with pytest.raises(ValueError, match="history must have shape"):
        export.OnnxPolicy(path)(np.zeros((10, 48)))
    with pytest.raises(ValueError, match="only the DHAL actor"):
        export.deployed_policy(policy.params, LearnerConfig(actor_input="privileged"))
    with pytest.raises(ValueError, match="must end in .onnx"):
        export.export_onnx(tmp_path / "policy.npz", policy.params, policy.learner_config)
    junk = tmp_path / "junk.onnx"
    junk.write_bytes(b"not a model")
    with pytest.raises(ValueError, match="cannot read exported policy"):
        export.OnnxPolicy(junk)


def test_cli_exports_a_checkpoint(tmp_path, capsys, monkeypatch):
    from dhal_jax.envs.types import ObsSpec

    spec = ObsSpec(history=20, frame=48, critic=16, dynamics=33, contacts=3, action=12)
    cfg = small_config()
    run = save_fake_checkpoint(tmp_path / "run", fresh_params(spec, cfg), cfg)
    out = tmp_path / "policy.onnx"
    assert export.main(["--checkpoint", str(run), "--out", str(out)]) == 0
    assert '"exported"' in capsys.readouterr().out
    assert export.OnnxPolicy(out).meta["policy"] == cfg.policy
    assert export.main(["--checkpoint", str(tmp_path / "missing")]) == 2
    assert capsys.readouterr().err.startswith("error: no such run")
    monkeypatch.setitem(sys.modules, "jax2onnx", None)        # the export extra is not installed
    assert export.main(["--checkpoint", str(run), "--out", str(tmp_path / "x.onnx")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ONNX export needs jax2onnx and onnxruntime") and err.count("\n") == 1
    assert "pip install 'dhal_jax[export]'" in err and not (tmp_path / "x.onnx").exists()

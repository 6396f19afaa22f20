"""``dhal_jax.profiling`` / ``bench profile``: device time by named scope from a trace."""

import json
import tempfile

import jax
import jax.numpy as jnp

from dhal_jax import bench, profiling, runtime


def test_scope_label_keeps_the_known_scopes_through_transformations():
    op = "jit(chunk)/while/body/env_step/vmap(physics)/step/forward/fwd_position/collision/add"
    assert profiling.scope_label(op) == "env_step/physics/step/forward/fwd_position/collision"
    assert profiling.scope_label("jit(f)/while/body/transpose(jvp(ppo_grad))/dot_general") == "ppo_grad"
    assert profiling.scope_label("jit(f)/while/body/add") == "other"


def test_exclusive_time_leaves_out_nested_events():
    # a while thunk [0, 10) holding two body thunks, then a sibling [12, 15)
    out = profiling._exclusive([(0, 10, "while"), (1, 4, "a"), (5, 9, "b"), (12, 15, "c")])
    assert out == {"while": 3, "a": 3, "b": 4, "c": 3}


def test_breakdown_sums_every_prefix_and_shares():
    names = {"k1": "jit(f)/env_step/physics/x", "k2": "jit(f)/env_step/y", "k3": "jit(f)/ppo_grad/z"}
    out = profiling.breakdown({"k1": 6e9, "k2": 2e9, "k3": 2e9, "k4": 1e9}, names, per=2)
    scopes = out["scopes"]
    assert out["total_s"] == 5.5 and out["unlabelled_ops"] == 1
    assert scopes["env_step"]["s"] == 4 and scopes["env_step/physics"]["s"] == 3
    assert scopes["other"]["s"] == 0.5 and list(scopes)[0] == "env_step"
    assert abs(sum(v["share"] for k, v in scopes.items() if "/" not in k) - 1) < 1e-9


def _scoped_program(x):
    with jax.named_scope("physics"):
        y = jnp.sin(x) @ x
    with jax.named_scope("ppo_grad"):
        return jnp.tanh(y) @ y


def test_a_traced_program_is_split_by_its_scopes(tmp_path, monkeypatch):
    x = jnp.ones((256, 256))
    compiled = jax.jit(_scoped_program).lower(x).compile()
    names = profiling.op_names(compiled.as_text())
    assert any("physics" in v for v in names.values()) and any("ppo_grad" in v for v in names.values())
    jax.block_until_ready(compiled(x))
    times, lines = profiling.traced_kernel_times(compiled, x, trace_dir=str(tmp_path))
    assert times and lines and list(tmp_path.glob("**/*.xplane.pb"))
    scratch = tmp_path / "scratch"
    scratch.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))
    assert profiling.traced_kernel_times(compiled, x)[0] and not list(scratch.iterdir())   # removed
    scopes = profiling.breakdown(times, names)["scopes"]
    assert scopes["physics"]["s"] > 0 and scopes["ppo_grad"]["s"] > 0


def test_mjx_stage_labels_are_restored():
    from mujoco.mjx._src import collision_driver, smooth

    before = (smooth.kinematics, collision_driver.collision)
    with profiling.label_mjx_stages():
        assert smooth.kinematics is not before[0] and smooth.kinematics.__wrapped__ is before[0]
    assert (smooth.kinematics, collision_driver.collision) == before


def test_bench_profile_names_the_trainer_parts(capsys, monkeypatch):
    """It also turns XLA:GPU's command buffers off, whose kernels a trace does not show."""
    monkeypatch.setenv("XLA_FLAGS", "")
    assert bench.main(["profile", "--preset", "toy", "--iterations", "1"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert runtime.COMMAND_BUFFER_OFF_FLAG in result["xla_flags"].split()
    assert result["iteration_s"] > 0 and result["kernel_s_per_iteration"] > 0
    for scope in ("act", "env_step", "ppo_grad", "dynamics_grad", "optimizer"):
        assert result["scopes"][scope]["s"] > 0, scope


def test_iteration_split_groups_scopes_into_the_iterations_parts():
    from dhal_jax.profiling import iteration_split
    scopes = {"env_step": {"s": 5.0}, "env_step/physics": {"s": 4.0}, "act": {"s": 1.0},
              "prepare_samples": {"s": 0.5}, "prepare_samples/gae": {"s": 0.2},
              "ppo_grad": {"s": 2.0}, "optimizer": {"s": 0.3}, "dynamics_grad": {"s": 1.0}}
    split = iteration_split(scopes, total_s=10.0)
    seconds = {k: round(v["s"], 6) for k, v in split.items()}
    assert seconds == {"physics": 4.0, "env_other": 1.0, "policy_forward": 1.0, "gae": 0.2,
                       "ppo_epochs": 2.6, "dynamics_update": 1.0, "other": 0.2}
    assert abs(sum(v["share"] for v in split.values()) - 1.0) < 1e-9

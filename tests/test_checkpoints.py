"""Checkpoints: bit-exact resume, clear errors for missing/corrupt/mismatching checkpoints,
the NaN stop, and ``load_policy`` (toy env; shares test_train's compiled chunk)."""

import io
import json
import logging
import os
import shutil
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import struct

from dhal_jax import learner, train
from dhal_jax.config import TrainConfig, apply_overrides, build_config
from dhal_jax.config_utils import fields_dict, to_dict
from dhal_jax.envs import make
from dhal_jax.io.checkpoints import CheckpointError, Checkpointer, check_layout, load_policy
from dhal_jax.training.loop import check_matches, restore_state, run
from dhal_jax.training.step import get_trainer


def toy_config(**overrides) -> TrainConfig:
    return build_config("toy", {k: str(v) for k, v in overrides.items()})


def records(run_dir):
    return [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]


def assert_trees_equal(a, b):
    la, lb = jax.tree.leaves(a), jax.tree.leaves(b)
    assert len(la) == len(lb)
    for x, y in zip(la, lb):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """4 iterations straight, and 2 + resume (through the CLI parser) + 2."""
    base = tmp_path_factory.mktemp("ckpt")
    straight = run(toy_config(iterations=4, chunk=2), base / "straight", stream=io.StringIO())
    run(toy_config(iterations=2, chunk=2), base / "split", stream=io.StringIO())
    cfg, run_dir, resume = train.resolve_cli(["--resume", str(base / "split"), "iterations=4"])
    assert resume and cfg == toy_config(iterations=4, chunk=2)
    resumed = run(cfg, run_dir, resume=True, stream=io.StringIO())
    return base, straight, resumed


def test_resume_is_bit_exact(runs):
    base, straight, resumed = runs
    assert_trees_equal(straight, resumed)
    timing = ("seconds", "env_steps_per_s")
    strip = lambda rs: [{k: v for k, v in r.items() if k not in timing} for r in rs]
    assert strip(records(base / "split")) == strip(records(base / "straight"))
    assert sorted(int(p.name) for p in (base / "split" / "checkpoints").iterdir()) == [2, 4]


def test_load_policy_gives_the_trained_parameters(runs):
    base, straight, _ = runs
    policy = load_policy(base / "straight")
    assert policy.iteration == 4 and policy.env_name == "toy_hybrid"
    assert_trees_equal(policy.params.network, straight.learner.params.network)
    same = load_policy(base / "straight" / "checkpoints" / "4")
    assert_trees_equal(same.params.network, policy.params.network)
    env = make(policy.env_name, **fields_dict(policy.env_config))
    state = env.reset(jax.random.PRNGKey(0))
    obs = {"actor": state.obs["actor"], "critic": state.obs["critic"]}
    act = jax.jit(learner.act, static_argnums=(3, 4))
    action, _ = act(policy.params, obs, jax.random.PRNGKey(1), policy.learner_config, True)
    assert action.shape == (env.obs_spec.action,) and np.all(np.isfinite(action))


def _copy(runs, name):
    base = runs[0]
    dst = base / name
    shutil.copytree(base / "straight", dst)
    return dst


def _main_error(capsys, argv) -> str:
    assert train.main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: "), err
    return err[0]


def test_missing_checkpoint_is_a_clear_error(runs, capsys):
    """Checkpoints gone from a run whose log went past its first checkpoint (every 2
    iterations here): a resume would throw the progress away, so it is refused."""
    run_dir = _copy(runs, "missing")
    shutil.rmtree(run_dir / "checkpoints")
    (run_dir / "checkpoints").mkdir()
    saved = json.loads((run_dir / "config.json").read_text())
    (run_dir / "config.json").write_text(json.dumps(dict(saved, checkpoint_every=2)))
    before = (run_dir / "metrics.jsonl").read_text()
    msg = _main_error(capsys, ["--resume", str(run_dir)])
    assert "no checkpoint in" in msg and "logs iteration 3, past the first checkpoint (iteration 2)" in msg
    assert (run_dir / "metrics.jsonl").read_text() == before
    assert "no config.json" in _main_error(capsys, ["--resume", str(runs[0] / "nowhere")])
    with pytest.raises(CheckpointError, match="no checkpoint"):
        load_policy(run_dir)


def test_a_run_killed_before_its_first_checkpoint_resumes_from_zero(runs, capsys):
    """No checkpoint yet, the log short of the first one: --resume starts again from
    iteration 0 with the saved config, and ends where an uninterrupted run does."""
    base, straight, _ = runs
    run_dir = _copy(runs, "no_checkpoint_yet")
    shutil.rmtree(run_dir / "checkpoints")
    lines = (run_dir / "metrics.jsonl").read_text().splitlines(keepends=True)
    (run_dir / "metrics.jsonl").write_text("".join(lines[:3]) + lines[3][:10])    # and a torn line
    assert train.main(["--resume", str(run_dir)]) == 0
    assert "starting from iteration 0" in capsys.readouterr().out
    resumed = Checkpointer(run_dir / "checkpoints", read_only=True)
    try:
        state, _ = resumed.restore(get_trainer(toy_config(iterations=4, chunk=2)).abstract_state())
    finally:
        resumed.close()
    assert_trees_equal(state, straight)
    timing = ("seconds", "env_steps_per_s")
    strip = lambda rs: [{k: v for k, v in r.items() if k not in timing} for r in rs]
    assert strip(records(run_dir)) == strip(records(base / "straight"))


def test_corrupt_checkpoint_is_a_clear_error(runs, capsys, caplog):
    run_dir = _copy(runs, "corrupt")
    (run_dir / "checkpoints" / "4" / "meta" / "metadata").write_text("{not json")
    assert "cannot read checkpoint" in _main_error(capsys, ["--resume", str(run_dir), "iterations=6"])
    run_dir = _copy(runs, "corrupt_arrays")
    for f in (run_dir / "checkpoints" / "4" / "train_state").rglob("*"):
        if f.is_file() and f.parent.name == "d":
            f.write_bytes(b"garbage")
    assert "cannot read checkpoint" in _main_error(capsys, ["--resume", str(run_dir), "iterations=6"])
    with caplog.at_level(logging.ERROR, logger="asyncio"):   # the failed read's leftover tasks
        logging.getLogger("asyncio").error("Task exception was never retrieved\nfuture: <Task>")
        logging.getLogger("asyncio").error("another asyncio error")
    assert [r.getMessage() for r in caplog.records] == ["another asyncio error"]
    (run_dir / "config.json").write_text("{")
    assert "corrupt" in _main_error(capsys, ["--resume", str(run_dir)])


def test_corrupt_policy_arrays_give_one_line_at_exit_too(runs):
    """A failed read leaves tensorstore reads behind that used to print "Event loop is
    closed" tracebacks at interpreter exit, after the one error line; tensorstore's spec
    dump made that line over 1,000 characters."""
    run_dir = _copy(runs, "corrupt_policy")
    for f in (run_dir / "checkpoints" / "4" / "policy").rglob("*"):
        if f.is_file() and f.parent.name == "d":
            f.write_bytes(b"garbage")
    code = ("import sys; from dhal_jax.cli import cli_errors, print_error\n"
            "from dhal_jax.io.checkpoints import load_policy\n"
            "try: load_policy(sys.argv[1])\n"
            "except cli_errors() as e: sys.exit(print_error(e))")
    proc = subprocess.run([sys.executable, "-W", "ignore", "-c", code, str(run_dir)], capture_output=True,
                          text=True, timeout=300, env=dict(os.environ, JAX_PLATFORMS="cpu"))
    err = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(err) == 1, proc.stderr
    assert err[0].startswith("error: cannot read checkpoint") and len(err[0]) < 600, err


def test_config_mismatch_is_a_clear_error(runs, capsys):
    run_dir = _copy(runs, "mismatch")
    saved = json.loads((run_dir / "config.json").read_text())
    saved["num_steps"] = 8
    (run_dir / "config.json").write_text(json.dumps(saved))
    before = (run_dir / "metrics.jsonl").read_text()
    msg = _main_error(capsys, ["--resume", str(run_dir), "iterations=6"])
    assert "does not match the checkpoint" in msg and "num_steps" in msg
    assert (run_dir / "metrics.jsonl").read_text() == before       # nothing overwritten
    msg = _main_error(capsys, ["--resume", str(_copy(runs, "fixed")), "num_envs=4"])
    assert "cannot change 'num_envs'" in msg


def test_layout_check_names_the_leaf():
    saved = [[".a", [3], "float32"], [".b", [2, 2], "int32"]]
    check_layout(saved, [list(x) for x in saved])
    with pytest.raises(CheckpointError, match=r"\.b is int32\[2, 2\] in the checkpoint, int32\[2, 3\]"):
        check_layout(saved, [[".a", [3], "float32"], [".b", [2, 3], "int32"]])


def test_nan_stops_naming_the_iteration_and_keeps_last_good_checkpoint(tmp_path, capsys):
    # 16 steps per iteration: the glide reward turns NaN at env step 56, i.e. in iteration 3,
    # the second of the chunk (2, 3); a small learner keeps this extra compile cheap
    run_dir = tmp_path / "nan"
    argv = ["--preset", "toy", "--out", str(run_dir), "iterations=6", "chunk=2",
            "checkpoint_every=2", "env.nan_reward_after_steps=56", "tensorboard=false",
            "num_envs=4", "learner.num_modes=1", "learner.num_epochs=1", "learner.num_minibatches=1"]
    assert train.main(argv) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: non-finite ") and " at iteration 3;" in err[0], err
    assert "last good checkpoint: iteration 2" in err[0]
    assert sorted(int(p.name) for p in (run_dir / "checkpoints").iterdir()) == [2]
    assert [r["iteration"] for r in records(run_dir)] == [0, 1, 2, 3]


def test_checkpoint_without_env_state_resumes_from_fresh_envs(tmp_path):
    """checkpoint_env_state=False: env leaves saved as zeros; resume resets the envs and keeps
    learner, key and iteration."""
    run_dir = tmp_path / "small"
    first = run(toy_config(iterations=2, chunk=2, checkpoint_env_state="false"), run_dir,
                      stream=io.StringIO())
    ckpt = Checkpointer(run_dir / "checkpoints", create=False)
    try:
        assert ckpt.read_meta()["env_state_saved"] is False
    finally:
        ckpt.close()
    cfg, _, _ = train.resolve_cli(["--resume", str(run_dir), "iterations=4"])
    resumed = run(cfg, run_dir, resume=True, stream=io.StringIO())
    assert int(resumed.iteration) == 4
    assert [r["iteration"] for r in records(run_dir)] == [0, 1, 2, 3]
    # the restored learner was the trained one: iteration 2's params differ from a fresh init
    fresh = get_trainer(cfg).init_state(cfg.seed)
    diff = jax.tree.leaves(jax.tree.map(lambda a, b: float(np.abs(np.asarray(a) - np.asarray(b)).max()),
                                        first.learner.params.network, fresh.learner.params.network))
    assert max(diff) > 0


@struct.dataclass
class _State:
    learner: dict
    env_state: dict


def _abstract(tree):
    return jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype), tree)


def test_fresh_prefix_restores_around_a_changed_env_state(tmp_path):
    """A checkpoint without env state resumes after the env's fields changed (e.g. a new
    reward metric): env leaves come back as zeros, the rest exactly; a strict restore, or a
    changed leaf outside the prefix, is a one-line error."""
    saved = _State(learner={"w": jnp.arange(6.0).reshape(2, 3), "n": jnp.int32(7)},
                   env_state={"a": jnp.zeros(4)})
    ckpt = Checkpointer(tmp_path / "c")
    try:
        ckpt.save(1, saved, saved.learner, {"config": {}})
        changed = _State(learner=saved.learner, env_state={"a": jnp.zeros(4), "b": jnp.ones((4, 2))})
        with pytest.raises(CheckpointError, match="it has 3 state arrays, the config makes 4"):
            ckpt.restore(_abstract(changed))
        out, meta = ckpt.restore(_abstract(changed), fresh_prefix=".env_state")
        assert meta["step"] == 1
        assert_trees_equal(out.learner, saved.learner)
        assert out.env_state["b"].shape == (4, 2) and not np.asarray(out.env_state["b"]).any()
        bad = _State(learner={"w": jnp.zeros((3, 2)), "n": jnp.int32(0)}, env_state=changed.env_state)
        with pytest.raises(CheckpointError, match=r"\.learner\['w'\] is float32\[2, 3\] in the checkpoint"):
            ckpt.restore(_abstract(bad), fresh_prefix=".env_state")
    finally:
        ckpt.close()


class _Trainer:
    """The two methods of a Trainer that restore_state uses."""

    def __init__(self, abstract):
        self.abstract, self.refreshed = abstract, False

    def abstract_state(self):
        return self.abstract

    def with_fresh_envs(self, ts):
        self.refreshed = True
        return ts


def test_an_env_batch_of_an_earlier_layout_resumes_with_fresh_envs(tmp_path, capsys):
    """A run saved with its env batch by a version whose env state had other fields (a new
    randomised parameter, say) resumes: the learner exactly, the envs fresh, a note on stderr;
    a learner that does not match is still the one-line error."""
    cfg = build_config("toy")
    saved = _State(learner={"w": jnp.arange(6.0).reshape(2, 3)}, env_state={"a": jnp.ones(4)})
    ckpt = Checkpointer(tmp_path / "c")
    try:
        ckpt.save(1, saved, saved.learner, {"config": to_dict(cfg), "env_state_saved": True})
        same = _Trainer(_abstract(saved))
        out = restore_state(same, ckpt, cfg)
        assert not same.refreshed and np.asarray(out.env_state["a"]).all()
        assert capsys.readouterr().err == ""
        grown = _Trainer(_abstract(_State(learner=saved.learner,
                                          env_state={"a": jnp.ones(4), "b": jnp.ones(4)})))
        out = restore_state(grown, ckpt, cfg)
        assert grown.refreshed
        assert_trees_equal(out.learner, saved.learner)
        assert "the envs start fresh episodes" in capsys.readouterr().err
        other = _Trainer(_abstract(_State(learner={"w": jnp.zeros(3)}, env_state={"b": jnp.ones(4)})))
        with pytest.raises(CheckpointError, match=r"\.learner\['w'\] is float32\[2, 3\] in the checkpoint"):
            restore_state(other, ckpt, cfg)
    finally:
        ckpt.close()


def test_config_from_an_older_version_matches():
    """A checkpoint written before an option existed resumes while that option keeps its default."""
    cfg = build_config("paper")
    saved = to_dict(cfg)
    del saved["env"]["rewards"]                       # an older version had no such field
    check_matches(cfg, saved)
    changed = apply_overrides(cfg, {"env.rewards.push_feet_ground": "0.3"})
    with pytest.raises(CheckpointError, match="env.rewards.push_feet_ground"):
        check_matches(changed, saved)


def test_init_from_warm_starts_the_policy(runs, tmp_path, capsys):
    """init_from copies a trained policy into a fresh run (iteration 0, fresh optimiser)."""
    base, straight, _ = runs
    warm = run(toy_config(iterations=0, init_from=base / "straight"), tmp_path / "warm",
                     stream=io.StringIO())
    assert int(warm.iteration) == 0 and int(warm.learner.step) == 0
    assert_trees_equal(warm.learner.params.network, straight.learner.params.network)
    assert_trees_equal(load_policy(tmp_path / "warm").params.network, straight.learner.params.network)
    # another architecture, or a missing run: one line, exit 2
    msg = _main_error(capsys, ["--preset", "toy", "--out", str(tmp_path / "bad"), "learner.latent_dim=5",
                               f"init_from={base / 'straight'}"])
    assert "init_from=" in msg and "network parameter" in msg
    msg = _main_error(capsys, ["--preset", "toy", "--out", str(tmp_path / "bad2"), "init_from=/no/such/run"])
    assert "no such run or checkpoint" in msg
    assert not (tmp_path / "bad").exists() and not (tmp_path / "bad2").exists()


_LEFTOVER = """
import gc, sys
from dhal_jax.io import checkpoints
if sys.argv[1] == "silenced":
    checkpoints._silence_leftovers()
async def write_fragment():
    pass
leftover = write_fragment()     # a write a failed save never ran
del leftover
gc.collect()
"""


@pytest.mark.parametrize("mode", ["silenced", "plain"])
def test_a_failed_saves_unawaited_write_is_not_reported(mode):
    """After a failed save the one-line error stays the only output: orbax's write coroutines
    that never ran are not reported as "never awaited" when collected."""
    proc = subprocess.run([sys.executable, "-c", _LEFTOVER, mode], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert ("never awaited" in proc.stderr) == (mode == "plain"), proc.stderr


def test_background_write_failures_stay_unlogged_after_a_save(tmp_path):
    """A writing Checkpointer keeps orbax's reports of a failed background write out of the
    log (``wait`` raises them as one line) also after a save, which silences them itself."""
    ckpt = Checkpointer(tmp_path / "c")
    try:
        ckpt.save(1, {"w": jnp.ones(3)}, {"w": jnp.ones(3)}, {"config": {}})
        ckpt.wait()
        record = logging.LogRecord("absl", logging.ERROR, __file__, 0,
                                   "[process=0] Failed to run 5 Handler Commit operations or the "
                                   "Commit callback in background save thread", None, None)
        assert not logging.getLogger("absl").filter(record)
        other = logging.LogRecord("absl", logging.ERROR, __file__, 0, "another error", None, None)
        assert logging.getLogger("absl").filter(other)
    finally:
        ckpt.close()

"""Data-parallel training on 2 forced host CPU devices (a subprocess: XLA_FLAGS must be set
before jax is imported).

Two devices at the same total batch must reproduce the one-device run: identical rollouts
(per-env keys from global env indices) and, with one minibatch (so the split of the batch
does not matter) and a negligible dynamics learning rate (the dynamics loss samples its
noise per device), the same PPO losses and parameters to float tolerance (mode usage, an
argmax of near-uniform initial logits, may flip and is not compared). Checkpoints
written on 2 devices resume on 1 and vice versa. The same holds in the MJX skateboard
world (``smoke`` preset at its tiniest), whose rollout runs in its own shard_map.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

#: Runs a preset on 1 and on 2 devices (``over``: its overrides) and compares them into ``out``.
COMPARE = r"""
import io, json, sys
from pathlib import Path
import jax, numpy as np
from dhal_jax.config import build_config
from dhal_jax.training.loop import run

assert jax.device_count() == 2, jax.devices()
# sampled per device (dynamics loss noise) or argmax of near-uniform initial logits
DISCRETE_OR_SAMPLED = ("learner/dynamics/", "learner/mode_usage/")
base = Path(sys.argv[1])
leaves = lambda t: [np.asarray(x) for x in jax.tree.leaves(t)]


def compare(preset, over):
    cfg = {d: build_config(preset, dict(over, devices=str(d))) for d in (1, 2)}
    final = {d: run(cfg[d], base / f"d{d}", stream=io.StringIO()) for d in (1, 2)}
    records = {d: [json.loads(l) for l in (base / f"d{d}" / "metrics.jsonl").read_text().splitlines()]
               for d in (1, 2)}
    out = {"metric_diffs": {}, "sharded": len(final[2].env_state.done.sharding.device_set),
           "records": records[2]}
    for r1, r2 in zip(records[1], records[2]):
        for k, v in r1.items():
            if isinstance(v, float) and k not in ("seconds", "env_steps_per_s") and not k.startswith(DISCRETE_OR_SAMPLED):
                d = abs(v - r2[k]) / (1e-6 + abs(v))
                out["metric_diffs"][k] = max(out["metric_diffs"].get(k, 0.0), d if abs(v - r2[k]) > 1e-6 else 0.0)
    out["param_diff"] = max(float(np.max(np.abs(a - b))) for a, b in
                            zip(leaves(final[1].learner.params), leaves(final[2].learner.params)))
    return cfg, final, out
"""

SCRIPT = COMPARE + r"""
from dhal_jax.io.checkpoints import Checkpointer
from dhal_jax.train import resolve_cli
from dhal_jax.training.step import get_trainer

over = {"num_envs": "8", "num_steps": "8", "iterations": "2", "chunk": "2",
        "learner.num_minibatches": "1", "learner.num_epochs": "2", "learner.dynamics_lr": "1e-9",
        "tensorboard": "false"}
cfg, final, out = compare("toy", over)
# a 2-device checkpoint restored on 1 device (and back) is the same state, bit for bit
for saved, other in ((2, 1), (1, 2)):
    trainer = get_trainer(cfg[other])
    ckpt = Checkpointer(base / f"d{saved}" / "checkpoints", create=False)
    restored, _ = ckpt.restore(trainer.abstract_state())
    ckpt.close()
    out[f"restore_{saved}_on_{other}"] = all(np.array_equal(a, b) for a, b in zip(leaves(restored), leaves(final[saved])))
    c, run_dir, resume = resolve_cli(["--resume", str(base / f"d{saved}"), "iterations=4",
                                      "--devices", str(other)])
    assert resume and c.devices == other
    final[f"{saved}to{other}"] = run(c, run_dir, resume=True, stream=io.StringIO())
    out[f"resumed_{saved}_on_{other}_iterations"] = int(final[f"{saved}to{other}"].iteration)
out["resumed_param_diff"] = max(float(np.max(np.abs(a - b))) for a, b in
                                zip(leaves(final["2to1"].learner.params), leaves(final["1to2"].learner.params)))

# physics faults in 3 of device 0's envs: the 2-device update weighs the whole batch as one
import functools
import jax.numpy as jnp
from dhal_jax import parallel
from dhal_jax.training import step as S
trainer = get_trainer(cfg[1])
ts = trainer.init_state(cfg[1].seed)
phys = ts.env_state.pipeline_state
ts = ts.replace(env_state=ts.env_state.replace(pipeline_state=phys.replace(v=phys.v.at[:3].set(jnp.nan))))
_, batch, m = jax.jit(lambda t, k: S.collect(t, k, trainer.env, cfg[1]))(ts, ts.key)
out["faults"] = float(m["physics_fault"])
args = jax.device_get((ts.learner, batch, jax.random.PRNGKey(5)))
rep = parallel.REPLICATED
learned = {d: jax.jit(parallel.Placement(d).map(functools.partial(S.learn, cfg=cfg[d]), (rep, S.BATCH_SPECS, rep),
                                               (rep, rep)))(*args) for d in (1, 2)}
out["fault_param_diff"] = max(float(np.max(np.abs(a - b))) for a, b in
                              zip(leaves(learned[1][0].params), leaves(learned[2][0].params)))
out["fault_metric_diffs"] = {k: abs(float(v) - float(learned[2][1][k])) / (1e-6 + abs(float(v)))
                             for k, v in learned[1][1].items() if not k.startswith(DISCRETE_OR_SAMPLED)}
print("RESULT " + json.dumps(out))
"""


#: The smoke preset at its tiniest (4 envs x 4 steps, one iteration, a small learner).
SMOKE_SCRIPT = COMPARE + r"""
from dhal_jax.learner import SMALL_NETWORKS

small = {f"learner.{k}": ",".join(map(str, v)) if isinstance(v, tuple) else str(v)
         for k, v in SMALL_NETWORKS.items()}
over = dict(small, num_envs="4", num_steps="4", iterations="1", chunk="1", checkpoint_every="1",
            tensorboard="false", **{"learner.num_minibatches": "1", "learner.num_epochs": "1",
                                    "learner.dynamics_lr": "1e-9"})
cfg, final, out = compare("smoke", over)
out["steps"] = [int(final[d].learner.step) for d in (1, 2)]
print("RESULT " + json.dumps(out))
"""


def run_two_devices(script: str, tmp_path, timeout: int) -> dict:
    """``script``'s ``RESULT`` JSON, run with 2 forced host devices."""
    env = dict(os.environ, JAX_PLATFORMS="cpu", PYTHONPATH=str(ROOT),
               XLA_FLAGS="--xla_force_host_platform_device_count=2")
    proc = subprocess.run([sys.executable, "-c", script, str(tmp_path)], capture_output=True,
                          text=True, env=env, cwd=ROOT, timeout=timeout)
    assert proc.returncode == 0, proc.stderr[-3000:]
    line = [l for l in proc.stdout.splitlines() if l.startswith("RESULT ")][-1]
    return json.loads(line[len("RESULT "):])


def test_two_devices_match_one_checkpoints_move_and_faults_weigh_alike(tmp_path):
    out = run_two_devices(SCRIPT, tmp_path, timeout=600)
    assert out["sharded"] == 2
    bad = {k: v for k, v in out["metric_diffs"].items() if v > 1e-4}
    assert not bad, bad
    assert "learner/policy_loss" in out["metric_diffs"] and "reward/glide" in out["metric_diffs"]
    # float tolerance: the 2-device gradient is an all-reduce (other rounding), and Adam's
    # normalised steps magnify rounding in near-zero gradient entries (a step is ~1e-3)
    assert out["param_diff"] < 1e-4
    assert out["restore_2_on_1"] and out["restore_1_on_2"]
    assert out["resumed_2_on_1_iterations"] == out["resumed_1_on_2_iterations"] == 4
    assert out["resumed_param_diff"] < 1e-4
    # faulty (weight-0) samples are out of the losses of all devices alike
    assert out["faults"] == 3
    assert out["fault_param_diff"] < 1e-4
    bad = {k: v for k, v in out["fault_metric_diffs"].items() if v > 1e-4}
    assert not bad and "learner/policy_loss" in out["fault_metric_diffs"], bad


def test_skateboard_world_trains_on_two_devices_as_on_one(tmp_path):
    """MJX's solver cannot be traced under a vma-checked shard_map; the rollout's own map lets
    the real world train data-parallel, matching one device at the same total batch."""
    out = run_two_devices(SMOKE_SCRIPT, tmp_path, timeout=1800)
    assert out["sharded"] == 2 and out["steps"] == [1, 1]
    (record,) = out["records"]
    assert record["physics_fault"] == 0 and record["env_steps"] == 16
    bad = {k: v for k, v in out["metric_diffs"].items() if v > 1e-3}
    assert not bad, bad
    assert "learner/policy_loss" in out["metric_diffs"] and "reward/glide" in out["metric_diffs"]
    assert out["param_diff"] < 1e-4

"""Bad input to every command line: one table of wrong inputs (types, ranges, unknown keys and
scenarios, missing / corrupt / mismatching checkpoints, unwritable outputs, a full disk).

Each case must exit with status 2, print exactly one stderr line ``error: ...`` naming the
problem (no traceback, no warning), and leave every file that existed before it byte for
byte as it was. Most cases run in process through the tool's ``main(argv)`` (stderr read at
the file-descriptor level, log records of level WARNING and up counted as stderr lines, as
a process would print them); those whose process matters run in a subprocess: a full disk
(``RLIMIT_FSIZE``, so that writes fail with EFBIG) and a read-only folder (for root, the
permission-bypassing capabilities are dropped first).
"""

import ctypes
import hashlib
import importlib
import importlib.util
import io
import json
import logging
import os
import resource
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from dhal_jax.config import build_config
from dhal_jax.io.checkpoints import Checkpointer
from dhal_jax.resources import shipped_policy_dir
from dhal_jax.training.loop import run

ROOT = Path(__file__).resolve().parent.parent
TINY = ["num_envs=4", "num_steps=4"]


def load_recipe():
    spec = importlib.util.spec_from_file_location("recipe_script", ROOT / "experiments" / "recipe.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def tool_main(tool: str):
    """The ``main(argv)`` of a tool of the table."""
    if tool == "recipe":
        return load_recipe().main
    module = {"plots": "dhal_jax.io.plots"}.get(tool, f"dhal_jax.{tool}")
    return importlib.import_module(module).main


def tool_command(tool: str) -> list:
    if tool == "recipe":
        return [sys.executable, str(ROOT / "experiments" / "recipe.py")]
    return [sys.executable, "-m", {"plots": "dhal_jax.io.plots"}.get(tool, f"dhal_jax.{tool}")]


# --- what a case starts from: setups write into the case's folder ------------------------

def copy_run(ctx, name="run"):
    dst = ctx["work"] / name
    shutil.copytree(ctx["skate"], dst)
    return dst


def edit_config(**changes):
    def setup(ctx):
        path = copy_run(ctx) / "config.json"
        saved = json.loads(path.read_text())
        saved.update(changes)
        path.write_text(json.dumps(saved))
    return setup


def write_config(text):
    def setup(ctx):
        (copy_run(ctx) / "config.json").write_text(text)
    return setup


def truncate_arrays(item):
    """Every array data file of the checkpoint's ``item`` cut to half its length."""
    def setup(ctx):
        for f in (copy_run(ctx) / "checkpoints" / "0" / item).rglob("*"):
            if f.is_file() and f.parent.name == "d":
                f.write_bytes(f.read_bytes()[: f.stat().st_size // 2])
    return setup


def corrupt_meta(ctx):
    (copy_run(ctx) / "checkpoints" / "0" / "meta" / "metadata").write_text("{not json")


def other_env_checkpoint(ctx):
    run_dir = copy_run(ctx)
    shutil.rmtree(run_dir / "checkpoints")
    shutil.copytree(ctx["toy"] / "checkpoints", run_dir / "checkpoints")


def empty_checkpoints(ctx):
    run_dir = copy_run(ctx)
    shutil.rmtree(run_dir / "checkpoints")
    (run_dir / "checkpoints").mkdir()


def lost_checkpoints(ctx):
    """A run whose log went past its first checkpoint, its checkpoints gone."""
    empty_checkpoints(ctx)
    (ctx["work"] / "run" / "metrics.jsonl").write_text("".join(json.dumps({"iteration": i}) + "\n" for i in range(3)))


def a_file(ctx):
    (ctx["work"] / "file").write_text("not a folder\n")


def a_folder(ctx):
    (ctx["work"] / "folder").mkdir()


def text_file(name, text):
    def setup(ctx):
        path = ctx["work"] / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(text if isinstance(text, bytes) else text.encode())
    return setup


def curves_run(ctx):
    """A run folder with a plottable metrics.jsonl and an earlier figure."""
    run_dir = ctx["work"] / "curves"
    run_dir.mkdir()
    rec = lambda i: {"iteration": i, "env_steps": 16 * (i + 1), "reward/glide": 0.1 * i,
                     "reward/push": 0.2, "reward/sim2real": 0.0}
    (run_dir / "metrics.jsonl").write_text("".join(json.dumps(rec(i)) + "\n" for i in range(4)))
    (run_dir / "training_curves.png").write_bytes(b"an earlier figure")


def exported(ctx):
    (ctx["work"] / "policy.onnx").write_bytes(b"an earlier export")


def setups(*functions):
    def setup(ctx):
        for f in functions:
            f(ctx)
    return setup


NEW = ["--preset", "smoke", "--out", "{work}/new", *TINY]

# (id, tool, argv, part of the error line, setup)
IN_PROCESS = [
    # train: the command line
    ("train-unknown-preset", "train", ["--preset", "nope", "--out", "{work}/new"], "unknown preset 'nope'", None),
    ("train-unknown-key", "train", NEW + ["bogus=1"], "unknown key 'bogus'", None),
    ("train-unknown-env-key", "train", NEW + ["env.bogus=1"], "unknown key 'env.bogus'", None),
    ("train-unknown-scene", "train", NEW + ["env.scene=moon"], "unknown scene 'moon'", None),
    ("train-unknown-env", "train", NEW + ["env_name=moon"], "unknown env 'moon'", None),
    ("train-negative-envs", "train", NEW + ["num_envs=-4"], "num_envs must be > 0", None),
    ("train-not-an-integer", "train", NEW + ["num_steps=four"], "expected an integer, got 'four'", None),
    ("train-not-a-boolean", "train", NEW + ["tensorboard=maybe"], "expected a boolean, got 'maybe'", None),
    ("train-not-a-list", "train", NEW + ["learner.actor_hidden=wide"], "expected a comma-separated list", None),
    ("train-zero-learning-rate", "train", NEW + ["learner.learning_rate=0"], "learning_rate must be > 0", None),
    ("train-no-equals", "train", NEW + ["iterations"], "expected key=value, got 'iterations'", None),
    ("train-zero-devices", "train", NEW + ["--devices", "0"], "--devices must be in", None),
    ("train-devices-not-a-number", "train", NEW + ["--devices", "two"], "invalid int value: 'two'", None),
    ("train-unknown-option", "train", NEW + ["--bogus"], "unrecognized arguments: --bogus", None),
    ("train-out-exists", "train", ["--preset", "smoke", "--out", "{work}/run"], "already exists", copy_run),
    ("train-out-under-a-file", "train", ["--preset", "smoke", "--out", "{work}/file/run"],
     "it is a file, not a folder", a_file),
    ("train-init-from-missing", "train", NEW + ["init_from={work}/nowhere"], "no such run or checkpoint", None),
    ("train-init-from-other-env", "train", NEW + ["init_from={toy}"], "init_from={toy}: its policy was built for",
     None),
    # train: resuming a wrong run dir
    ("train-resume-missing", "train", ["--resume", "{work}/nowhere"], "no config.json in", None),
    ("train-resume-a-file", "train", ["--resume", "{work}/file"], "is a file, not a folder", a_file),
    ("train-resume-with-preset", "train", ["--resume", "{work}/run", "--preset", "smoke"],
     "--resume takes neither", copy_run),
    ("train-resume-core-change", "train", ["--resume", "{work}/run", "num_envs=8"], "cannot change 'num_envs'",
     copy_run),
    ("train-resume-edited-config", "train", ["--resume", "{work}/run"],
     "config does not match the checkpoint: num_steps is 4 in the checkpoint, 8", edit_config(num_steps=8)),
    ("train-resume-truncated-config", "train", ["--resume", "{work}/run"], "corrupt", write_config('{"preset": "sm')),
    ("train-resume-config-not-an-object", "train", ["--resume", "{work}/run"], "is not a run config",
     write_config("[1, 2]")),
    ("train-resume-config-wrong-type", "train", ["--resume", "{work}/run"],
     "config.json: train.num_envs must be an integer, got 'four'", edit_config(num_envs="four")),
    ("train-resume-config-unknown-key", "train", ["--resume", "{work}/run"],
     "unknown train key(s) in saved config: bogus", edit_config(bogus=1)),
    ("train-resume-config-unknown-env", "train", ["--resume", "{work}/run"], "unknown env 'moon'",
     edit_config(env_name="moon")),
    ("train-resume-truncated-arrays", "train", ["--resume", "{work}/run", "iterations=2"], "cannot read checkpoint",
     truncate_arrays("train_state")),
    ("train-resume-corrupt-meta", "train", ["--resume", "{work}/run"], "cannot read checkpoint", corrupt_meta),
    ("train-resume-other-env-checkpoint", "train", ["--resume", "{work}/run"], "checkpoint does not match the config",
     other_env_checkpoint),
    ("train-resume-lost-checkpoints", "train", ["--resume", "{work}/run"],
     "but metrics.jsonl logs iteration 2, past the first checkpoint", lost_checkpoints),
    # play
    ("play-unknown-scenario", "play", ["--scenario", "moon", "--out", "{work}/play"], "unknown scenario 'moon'", None),
    ("play-negative-seconds", "play", ["--seconds", "-1", "--out", "{work}/play"], "--seconds must be > 0", None),
    ("play-bad-command", "play", ["--command", "fast", "--out", "{work}/play"], "--command must be 'vx,yaw'", None),
    ("play-zero-cycle-period", "play", ["--cycle-period", "0", "--out", "{work}/play"], "cycle_period_s must be > 0",
     None),
    ("play-seed-not-a-number", "play", ["--seed", "one"], "invalid int value: 'one'", None),
    ("play-other-env", "play", ["--checkpoint", "{toy}", "--out", "{work}/play"],
     "holds a policy for env 'toy_hybrid'", None),
    ("play-missing-checkpoint", "play", ["--checkpoint", "{work}/nowhere", "--out", "{work}/play"],
     "no such run or checkpoint", None),
    ("play-out-is-a-file", "play", ["--out", "{work}/file"], "is a file, not a folder", a_file),
    # eval
    ("eval-unknown-scenario", "eval", ["--scenario", "moon"], "unknown scenario 'moon'", None),
    ("eval-zero-episodes", "eval", ["--episodes", "0"], "--episodes must be >= 1, got 0", None),
    ("eval-unknown-env-key", "eval", ["--scenario", "ceramic", "env.bogus=1"], "unknown key 'bogus'", None),
    ("eval-not-an-env-key", "eval", ["--scenario", "ceramic", "learner.num_modes=2"],
     "only env.KEY=VALUE overrides apply here", None),
    ("eval-negative-sim-dt", "eval", ["--scenario", "ceramic", "env.sim_dt=-0.01"], "sim_dt must be > 0", None),
    ("eval-truncated-policy", "eval", ["--checkpoint", "{work}/run", "--scenario", "ceramic"],
     "cannot read checkpoint", truncate_arrays("policy")),
    ("eval-no-checkpoint", "eval", ["--checkpoint", "{work}/run", "--scenario", "ceramic"], "no checkpoint in",
     empty_checkpoints),
    ("eval-out-under-a-file", "eval", ["--scenario", "ceramic", "--out", "{work}/file/eval.json"],
     "it is a file, not a folder", a_file),
    ("eval-out-is-a-folder", "eval", ["--scenario", "ceramic", "--out", "{work}/folder"], "is a folder, not a file",
     a_folder),
    # sim2sim
    ("sim2sim-unknown-scenario", "sim2sim", ["--scenario", "moon"], "unknown scenario 'moon'", None),
    ("sim2sim-three-numbers", "sim2sim", ["--scenario", "ceramic", "--command", "1,0,0"],
     "--command must be 'vx,yaw'", None),
    ("sim2sim-missing-step", "sim2sim", ["--checkpoint", "{work}/run/checkpoints/7", "--scenario", "ceramic"],
     "no such run or checkpoint", copy_run),
    ("sim2sim-corrupt-meta", "sim2sim", ["--checkpoint", "{work}/run", "--scenario", "ceramic"],
     "cannot read checkpoint", corrupt_meta),
    # export
    ("export-not-onnx", "export", ["--out", "{work}/policy.txt"], "must end in .onnx", None),
    ("export-other-env", "export", ["--checkpoint", "{toy}", "--out", "{work}/p.onnx"],
     "holds a policy for env 'toy_hybrid'", None),
    ("export-out-under-a-file", "export", ["--out", "{work}/file/p.onnx"], "it is a file, not a folder", a_file),
    ("export-truncated-policy", "export", ["--checkpoint", "{work}/run", "--out", "{work}/p.onnx"],
     "cannot read checkpoint", truncate_arrays("policy")),
    # bench
    ("bench-unknown-benchmark", "bench", ["moon"], "invalid choice: 'moon'", None),
    ("bench-zero-envs", "bench", ["env", "--envs", "0"], "--envs and --steps must be >= 1", None),
    ("bench-unknown-scene", "bench", ["env", "--scene", "moon"], "unknown scene 'moon'", None),
    ("bench-train-unknown-key", "bench", ["train", "--preset", "smoke", "bogus=1"], "unknown key 'bogus'", None),
    ("bench-zero-repeats", "bench", ["learner", "--repeats", "0"], "--iterations, --repeats and --seeds must be >= 1", None),
    ("bench-cost-unknown-preset", "bench", ["cost", "--preset", "nope"], "unknown preset 'nope'", None),
    # the experiments
    ("criteria-stats-unknown-scenario", "experiments.criteria_stats", ["--scenario", "ceramic,moon"],
     "unknown scenario 'moon'", None),
    ("criteria-stats-zero-episodes", "experiments.criteria_stats", ["--episodes", "0"], "--episodes must be >= 1",
     None),
    ("foot-contacts-unknown-scenario", "experiments.foot_contacts", ["--scenario", "moon"],
     "unknown scenario 'moon'", None),
    ("foot-contacts-soft-feet", "experiments.foot_contacts", ["env.foot_ground_timeconst=0.001"],
     "foot_ground_timeconst must be >= 2 sim_dt", None),
    ("contact-slots-bad-limits", "experiments.contact_slots", ["--limits", "16,x"],
     "--limits must be comma-separated integers >= 1", None),
    ("contact-slots-limit-above-slots", "experiments.contact_slots", ["--limits", "34"],
     "--limits must stay below the scene's 34 contact slots", None),
    ("contact-slots-negative-env-limit", "experiments.contact_slots", ["env.max_contacts=-2"],
     "max_contacts must be an integer >= 0", None),
    ("eval-table-missing-file", "experiments.eval_table", ["{work}/nowhere.json"], "no eval result at", None),
    ("eval-table-not-json", "experiments.eval_table", ["{work}/e.json"], "is not an eval JSON",
     text_file("e.json", "ceramic: good")),
    ("eval-table-wrong-shape", "experiments.eval_table", ["{work}/e.json"], "is not an eval JSON",
     text_file("e.json", "[1, 2]")),
    ("eval-table-three-files", "experiments.eval_table", ["a.json", "b.json", "c.json"],
     "give one or two eval JSON files, got 3", None),
    ("eval-table-one-label", "experiments.eval_table", ["a.json", "--labels", "T=4"],
     "--labels must be two names separated by a comma", None),
    ("compare-missing-file", "experiments.compare", ["{work}/e.json", "{work}/nowhere.json"], "no eval result at",
     text_file("e.json", '{"ceramic": {"success_rate": 1.0, "episodes": 10}}')),
    ("compare-zero-tolerance", "experiments.compare", ["a.json", "b.json", "--tolerance", "0"],
     "--tolerance must be > 0", None),
    ("compare-out-folder", "experiments.compare", ["a.json", "b.json", "--out", "{work}/folder"],
     "is a folder, not a file", a_folder),
    ("mode-fit-forbidden-field", "experiments.mode_fit", ["bad:learning_rate=1"], "cannot set 'learning_rate'", None),
    ("mode-fit-no-colon", "experiments.mode_fit", ["paper"], "is not NAME:key=value", None),
    ("mode-fit-zero-train", "experiments.mode_fit", ["--train", "0"], "--train must be >= 1, got 0", None),
    ("mode-fit-unknown-start", "experiments.mode_fit", ["--start", "moon"], "unknown --start 'moon'", None),
    ("pose-rewards-zero-seconds", "experiments.pose_rewards", ["--seconds", "0"], "--seconds must be > 0", None),
    ("pose-rewards-unknown-key", "experiments.pose_rewards", ["env.bogus=1"], "unknown key 'bogus'", None),
    ("push-probe-unknown-variant", "experiments.push_probe", ["--variants", "policy,moon"],
     "unknown variant 'moon'", None),
    ("push-probe-unknown-scenario", "experiments.push_probe", ["--scenario", "moon"], "unknown scenario 'moon'", None),
    ("slds-unknown-key", "experiments.slds", ["bogus=1"], "unknown SLDSConfig key 'bogus'", None),
    ("slds-length-below-history", "experiments.slds", ["length=5"], "length must exceed history", None),
    ("slds-not-a-number", "experiments.slds", ["noise=loud"], "expected a number, got 'loud'", None),
    ("solver-niter-unknown-scenario", "experiments.solver_niter", ["--scenario", "moon"], "unknown scenario 'moon'",
     None),
    ("recipe-unknown-scenario", "recipe", ["--scenarios", "ceramic,moon", "--out", "{work}/r"],
     "unknown scenario 'moon'", None),
    ("recipe-zero-jobs", "recipe", ["--jobs", "0", "--out", "{work}/r"], "--jobs must be >= 1, got 0", None),
    ("recipe-zero-episodes", "recipe", ["--episodes", "0", "--out", "{work}/r"], "--episodes must be >= 1", None),
    ("recipe-out-is-a-file", "recipe", ["--out", "{work}/file"], "is a file, not a folder", a_file),
    # io.plots
    ("plots-no-metrics", "plots", ["{work}/folder"], "no metrics.jsonl in", a_folder),
    ("plots-torn-line", "plots", ["{work}/m"], "line 2 is not JSON",
     text_file("m/metrics.jsonl", '{"iteration": 0, "reward/glide": 1.0}\n{"iterat')),
    ("plots-not-records", "plots", ["{work}/m"], "line 1 is not a JSON object",
     text_file("m/metrics.jsonl", "[1, 2]\n")),
    ("plots-not-text", "plots", ["{work}/m"], "is not text", text_file("m/metrics.jsonl", b"\xff\xfe\x00garbage")),
    ("plots-no-reward-keys", "plots", ["{work}/m"], "no reward-group metrics",
     text_file("m/metrics.jsonl", '{"iteration": 0}\n')),
    ("plots-out-under-a-file", "plots", ["{work}/curves", "--out", "{work}/file/c.png"], "it is a file, not a folder",
     setups(curves_run, a_file)),
]

FULL_DISK = 1 << 20     # bytes a process may write to one file: the run dir's checkpoint does not fit
# (id, tool, argv, part of the error line, setup, file size limit)
SUBPROCESS_FULL_DISK = [
    ("train-full-disk-checkpoint", "train", NEW + ["iterations=0"], "cannot write checkpoint", None, FULL_DISK),
    ("train-full-disk-resume", "train", ["--resume", "{work}/run", "iterations=2"],
     "cannot write {work}/run/config.json: File too large", copy_run, 1024),
    ("plots-full-disk", "plots", ["{work}/curves"], "cannot write {work}/curves/training_curves.png: File too large",
     curves_run, 4096),
    ("export-full-disk", "export", ["--out", "{work}/policy.onnx"], "cannot write {work}/policy.onnx: File too large",
     exported, 64 << 10),
]
# (id, tool, argv, part of the error line, setup); {ro} is a folder nobody may write in
SUBPROCESS_READ_ONLY = [
    ("train-read-only-out", "train", ["--preset", "smoke", "--out", "{ro}/run"],
     "cannot write in {ro}: permission denied", None),
    ("eval-read-only-out", "eval", ["--scenario", "ceramic", "--out", "{ro}/sub/eval.json"],
     "cannot write in {ro}: permission denied", None),
    ("plots-read-only-out", "plots", ["{work}/curves", "--out", "{ro}/c.png"],
     "cannot write in {ro}: permission denied", curves_run),
]


# --- fixtures and checks ------------------------------------------------------------------

@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Run dirs at iteration 0 (no training compile): a tiny skateboard run and a toy run."""
    base = tmp_path_factory.mktemp("bad_input_runs")
    run(build_config("smoke", dict(o.split("=") for o in TINY + ["iterations=0"])), base / "skate",
        stream=io.StringIO())
    run(build_config("toy", {"iterations": "0"}), base / "toy", stream=io.StringIO())
    return {"skate": base / "skate", "toy": base / "toy"}


@pytest.fixture(scope="module")
def read_only_dir(tmp_path_factory):
    """A folder with read and search permission only; skips where a child process could
    write in it all the same (root that cannot drop its capabilities)."""
    ro = tmp_path_factory.mktemp("read_only") / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    probe = f"open({str(ro / 'probe')!r}, 'w')"
    try:
        held = subprocess.run([sys.executable, "-c", probe], capture_output=True,
                              preexec_fn=without_permission_bypass).returncode != 0
    except subprocess.SubprocessError:
        held = False
    if not held:
        ro.chmod(0o755)
        pytest.skip("this process tree is not held to file permissions")
    yield ro
    ro.chmod(0o755)


def snapshot(*roots) -> dict:
    """``{path: sha256}`` of every file under ``roots``."""
    out = {}
    for root in roots:
        for f in Path(root).rglob("*"):
            if f.is_file():
                out[f] = hashlib.sha256(f.read_bytes()).hexdigest()
    return out


def prepare(setup, runs, tmp_path, **extra) -> dict:
    ctx = dict(runs, work=tmp_path, **extra)
    if setup is not None:
        setup(ctx)
    return ctx


def fill(argv, ctx) -> list:
    return [a.format(**ctx) for a in argv]


def check_error(code, err: str, message: str, ctx) -> None:
    lines = err.strip().splitlines()
    assert code == 2, f"exit {code}: {err[-3000:]}"
    assert "Traceback" not in err, err[-3000:]
    assert len(lines) == 1 and lines[0].startswith("error: "), lines
    assert message.format(**ctx) in lines[0], lines[0]


def check_unchanged(before: dict) -> None:
    changed = [str(f) for f, digest in before.items()
               if not f.is_file() or hashlib.sha256(f.read_bytes()).hexdigest() != digest]
    assert not changed, f"changed or removed: {changed}"


def roots(ctx) -> list:
    return [ctx["work"], ctx["skate"], ctx["toy"], shipped_policy_dir()]


@pytest.mark.parametrize("case", IN_PROCESS, ids=[c[0] for c in IN_PROCESS])
def test_bad_input_in_process(case, runs, tmp_path, capfd, caplog):
    name, tool, argv, message, setup = case
    ctx = prepare(setup, runs, tmp_path)
    before = snapshot(*roots(ctx))
    capfd.readouterr()
    with caplog.at_level(logging.WARNING):
        code = tool_main(tool)(fill(argv, ctx))
    _, err = capfd.readouterr()
    logged = [f"{r.levelname}: {r.getMessage()}" for r in caplog.records if r.levelno >= logging.WARNING]
    check_error(code, "".join(line + "\n" for line in logged) + err, message, ctx)
    check_unchanged(before)


def subprocess_env() -> dict:
    # the compile cache is read, never written: a write cut by the file size limit would
    # leave a torn cache entry
    return dict(os.environ, PYTHONPATH=str(ROOT), PYTHONHASHSEED="0",
                JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="1000000")


def limit_file_size(limit: int):
    def preexec():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)      # a write past the limit fails with EFBIG
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    return preexec


def without_permission_bypass():
    """For root: drop CAP_DAC_OVERRIDE and CAP_DAC_READ_SEARCH from the bounding set, so
    the new program is held to file permissions like any user."""
    if os.geteuid() == 0:
        prctl = ctypes.CDLL(None, use_errno=True).prctl
        for capability in (1, 2):
            if prctl(24, capability, 0, 0, 0) != 0:          # PR_CAPBSET_DROP
                raise OSError(ctypes.get_errno(), "cannot drop a capability")


def run_tool(tool, argv, preexec):
    return subprocess.run(tool_command(tool) + argv, capture_output=True, text=True, env=subprocess_env(),
                          cwd=ROOT, timeout=900, preexec_fn=preexec)


@pytest.mark.filterwarnings("ignore:os.fork:RuntimeWarning")     # the child only execs
@pytest.mark.parametrize("case", SUBPROCESS_FULL_DISK, ids=[c[0] for c in SUBPROCESS_FULL_DISK])
def test_full_disk(case, runs, tmp_path):
    name, tool, argv, message, setup, limit = case
    ctx = prepare(setup, runs, tmp_path)
    before = snapshot(*roots(ctx))
    proc = run_tool(tool, fill(argv, ctx), limit_file_size(limit))
    check_error(proc.returncode, proc.stderr, message, ctx)
    check_unchanged(before)
    for run_dir in (tmp_path / "new", tmp_path / "run"):     # the trainer's: nothing half-written listed
        if (run_dir / "checkpoints").is_dir():
            ckpt = Checkpointer(run_dir / "checkpoints", read_only=True)
            try:
                steps = ckpt.all_steps()
                for step in steps:
                    ckpt.restore_policy(step)
            finally:
                ckpt.close()
            assert steps == ([0] if run_dir.name == "run" else [])
        if (run_dir / "metrics.jsonl").exists():
            assert all(json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines())


@pytest.mark.filterwarnings("ignore:os.fork:RuntimeWarning")
@pytest.mark.parametrize("case", SUBPROCESS_READ_ONLY, ids=[c[0] for c in SUBPROCESS_READ_ONLY])
def test_read_only_output(case, runs, tmp_path, read_only_dir):
    name, tool, argv, message, setup = case
    ctx = prepare(setup, runs, tmp_path, ro=read_only_dir)
    before = snapshot(*roots(ctx))
    proc = run_tool(tool, fill(argv, ctx), without_permission_bypass)
    check_error(proc.returncode, proc.stderr, message, ctx)
    check_unchanged(before)
    assert list(read_only_dir.iterdir()) == []


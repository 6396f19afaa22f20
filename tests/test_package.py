"""Importing dhal_jax leaves the process alone; the tools set their XLA flags first thing."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from dhal_jax import resources, runtime

ROOT = Path(__file__).resolve().parent.parent
TOOLS = ("train", "play", "eval", "sim2sim", "export", "bench", "experiments.mode_fit",
         "experiments.pose_rewards", "experiments.push_probe", "experiments.slds",
         "experiments.solver_niter", "experiments.criteria_stats")

#: jax and mujoco set variables of their own on import (TF_CPP_MIN_LOG_LEVEL,
#: PYOPENGL_PLATFORM under MUJOCO_GL): the probe imports them before it looks.
_PROBE = """
import contextlib, importlib, io, json, os, sys
import jax, mujoco
before = dict(os.environ)
modules = {t: importlib.import_module("dhal_jax." + t) for t in sys.argv[1:]}
after_import = dict(os.environ)
flags = {}
for tool, module in modules.items():
    os.environ.pop("XLA_FLAGS", None)
    with contextlib.redirect_stdout(io.StringIO()), contextlib.suppress(SystemExit):
        module.main(["--help"])
    flags[tool] = os.environ.get("XLA_FLAGS")
print(json.dumps({"import_changed": sorted(k for k in before.keys() | after_import.keys()
                                             if before.get(k) != after_import.get(k)),
                  "flags": flags}))
"""


@pytest.fixture(scope="module")
def probe():
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    env.update(JAX_PLATFORMS="cpu", PYTHONPATH=str(ROOT))
    proc = subprocess.run([sys.executable, "-c", _PROBE, *TOOLS], capture_output=True, text=True,
                          env=env, cwd=ROOT, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_importing_the_package_and_its_tools_leaves_the_environment_unchanged(probe):
    assert probe["import_changed"] == []


def test_each_tool_sets_its_xla_flags_before_parsing(probe):
    expected = runtime.xla_flags("", runtime.jaxlib_version()) or None
    assert probe["flags"] == {t: expected for t in TOOLS}


@pytest.mark.parametrize("version, added", [((0, 10, 2), True), ((0, 11, 2), True),
                                            ((0, 10, 1), False), ((0, 12, 0), False), ((), False)])
def test_ynn_fusion_is_turned_off_on_affected_jaxlib(version, added):
    """jaxlib 0.10.2-0.11.x hang in XLA:CPU's YNN fusion on our rollouts (jax-ml/jax#39257)."""
    user = "--xla_cpu_enable_fast_math=false"
    assert runtime.xla_flags(user, version) == (f"{user} {runtime.YNN_OFF_FLAG}" if added else user)
    mine = "--xla_cpu_experimental_ynn_fusion_type=default"
    assert runtime.xla_flags(mine, version) == mine          # the user's own setting wins


def test_profiling_turns_command_buffers_off_unless_the_user_set_them():
    version = runtime.jaxlib_version()
    assert runtime.COMMAND_BUFFER_OFF_FLAG not in runtime.xla_flags("", version)
    assert runtime.COMMAND_BUFFER_OFF_FLAG in runtime.xla_flags("", version, profiling=True).split()
    mine = "--xla_gpu_enable_command_buffer=FUSION"
    assert runtime.xla_flags(mine, (), profiling=True) == mine


def test_configure_process_adds_the_flag_once(monkeypatch):
    monkeypatch.setattr(runtime, "jaxlib_version", lambda: (0, 10, 2))
    monkeypatch.setenv("XLA_FLAGS", "--xla_force_host_platform_device_count=2")
    runtime.configure_process()
    runtime.configure_process()
    assert os.environ["XLA_FLAGS"] == f"--xla_force_host_platform_device_count=2 {runtime.YNN_OFF_FLAG}"


def test_a_source_checkout_uses_its_mjcf_folder():
    """Imported from the checkout (PYTHONPATH or ``pip install -e``) there is no
    dhal_jax/mjcf: the models come from mjcf/ at the repository root."""
    if (ROOT / "dhal_jax" / "mjcf").is_dir():
        pytest.skip("dhal_jax/mjcf exists in this tree")
    assert resources.mjcf_dir() == ROOT / "mjcf"
    assert resources.mjcf_path("scene_flat.xml").is_file()
    assert (resources.shipped_policy_dir() / "2500").is_dir()


@pytest.mark.parametrize("environ, platform, headless", [
    ({}, "linux", True), ({"DISPLAY": ":0"}, "linux", False), ({"WAYLAND_DISPLAY": "w"}, "linux", False),
    ({"MUJOCO_GL": "osmesa"}, "linux", False), ({}, "darwin", False)])
def test_headless_gl_only_on_linux_without_a_display_or_a_choice(environ, platform, headless):
    assert runtime.headless_gl(environ, platform) is headless


def test_console_scripts_configure_the_process_before_the_tool_loads():
    """``dhal-bench`` (dhal_jax.console) sets MUJOCO_GL and the XLA flags before the tool
    imports mujoco, which fixes its GL backend on import."""
    code = ("import os, sys\nfrom dhal_jax import console\nsys.argv = ['dhal-bench', '--help']\n"
            "try:\n    console.bench()\nexcept SystemExit:\n    pass\n"
            "print(os.environ.get('MUJOCO_GL'), 'mujoco' in sys.modules)")
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "DISPLAY", "WAYLAND_DISPLAY")}
    env.update(JAX_PLATFORMS="cpu", PYTHONPATH=str(ROOT))
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                          cwd=ROOT, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    expected = "egl" if sys.platform.startswith("linux") else "None"
    assert proc.stdout.strip().splitlines()[-1] == f"{expected} True"


def test_compilation_cache_folder(tmp_path):
    assert runtime.compilation_cache_dir({"JAX_COMPILATION_CACHE_DIR": "/c", "XDG_CACHE_HOME": "/x"}) == "/c"
    assert runtime.compilation_cache_dir({"XDG_CACHE_HOME": str(tmp_path)}) == str(tmp_path / "dhal_jax" / "xla")
    assert runtime.compilation_cache_dir({}).endswith(os.path.join(".cache", "dhal_jax", "xla"))


#: Compiles one program twice in fresh processes; prints its cache hits and the files written.
_CACHE_PROBE = """
import json, os, sys
from dhal_jax.runtime import configure_process
configure_process(compilation_cache=sys.argv[1] == "on")
import jax, jax.numpy as jnp
hits = []
jax.monitoring.register_event_listener(
    lambda name, **kw: hits.append(name) if name == "/jax/compilation_cache/cache_hits" else None)
jax.jit(lambda x: jnp.sin(x) @ x.T + 1.0)(jnp.ones((64, 64))).block_until_ready()
folder = os.path.join(os.environ["XDG_CACHE_HOME"], "dhal_jax", "xla")
print(json.dumps({"hits": len(hits), "files": len(os.listdir(folder)) if os.path.isdir(folder) else 0}))
"""


def _cache_probe(tmp_path, mode):
    env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
    env.update(JAX_PLATFORMS="cpu", PYTHONPATH=str(ROOT), XDG_CACHE_HOME=str(tmp_path),
               JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0")
    proc = subprocess.run([sys.executable, "-c", _CACHE_PROBE, mode], capture_output=True, text=True,
                          env=env, cwd=ROOT, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_tools_load_a_program_compiled_by_an_earlier_run(tmp_path):
    """A repeated or resumed run loads its compiled programs from the user's cache folder;
    ``configure_process(compilation_cache=False)`` (the benchmarks) neither reads nor writes it."""
    assert _cache_probe(tmp_path / "off", "off") == {"hits": 0, "files": 0}
    first = _cache_probe(tmp_path / "on", "on")
    assert first["hits"] == 0 and first["files"] >= 1
    assert _cache_probe(tmp_path / "on", "on") == {"hits": first["files"], "files": first["files"]}
    assert _cache_probe(tmp_path / "on", "off")["hits"] == 0


def test_an_unusable_cache_folder_means_compiling_without_a_cache(tmp_path):
    (tmp_path / "a_file").write_text("")
    env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
    env.update(JAX_PLATFORMS="cpu", PYTHONPATH=str(ROOT), XDG_CACHE_HOME=str(tmp_path / "a_file"))
    code = ("from dhal_jax.runtime import configure_process; configure_process(); import jax; "
            "print(jax.config.jax_compilation_cache_dir, float(jax.jit(lambda x: 2 * x)(1.0)))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode == 0 and proc.stdout.split() == ["None", "2.0"] and "Warning" not in proc.stderr


def test_a_repeated_training_run_says_it_loaded_its_chunk_from_the_cache(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
    env.update(JAX_PLATFORMS="cpu", PYTHONPATH=str(ROOT), XDG_CACHE_HOME=str(tmp_path / "cache"))
    logs = []
    for run in ("a", "b"):
        proc = subprocess.run([sys.executable, "-m", "dhal_jax.train", "--preset", "toy", "iterations=2",
                               "tensorboard=false", "--out", str(tmp_path / run)],
                              capture_output=True, text=True, env=env, cwd=ROOT, timeout=600)
        assert proc.returncode == 0, proc.stderr[-3000:]
        logs.append([line for line in proc.stdout.splitlines() if line.startswith("compiled in")])
    assert len(logs[0]) == 1 and "cache" not in logs[0][0]
    assert len(logs[1]) == 1 and logs[1][0].endswith("(loaded from the compilation cache)")

"""The built wheel (through its sdist, as from PyPI) holds everything an installed package
needs: every module, the MJCF models with the files the scenes include, the shipped policy,
the LICENSE and the console scripts; installed, it finds its files without the checkout."""

import json
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SCRIPTS = {f"dhal-{tool}": f"dhal_jax.console:{tool}"
           for tool in ("train", "play", "eval", "sim2sim", "export", "bench")}
#: what a build must not see of a working checkout (virtualenvs, build outputs, runs)
NOT_SOURCE = shutil.ignore_patterns(".git", "__pycache__", "*.egg-info", "build", "dist", ".venv",
                                    ".ci-venv", "runs", ".whl", "carried", ".pytest_cache")


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    pytest.importorskip("build", reason="the build frontend is not installed (pip install build)")
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"       # a clean copy: no stale build/ of the checkout ends up in the wheel
    shutil.copytree(ROOT, src, ignore=NOT_SOURCE)
    proc = subprocess.run([sys.executable, "-m", "build", "--outdir", str(tmp / "dist"), str(src)],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    (path,) = (tmp / "dist").glob("dhal_jax-*.whl")
    return path


def _names(wheel) -> set:
    with zipfile.ZipFile(wheel) as z:
        return set(z.namelist())


def _dist_info(wheel, name) -> str:
    with zipfile.ZipFile(wheel) as z:
        (member,) = [n for n in z.namelist() if n.split("/")[0].endswith(".dist-info") and n.endswith(name)]
        return z.read(member).decode()


def test_wheel_holds_modules_mjcf_and_policy(wheel):
    names = _names(wheel)
    modules = {p.relative_to(ROOT).as_posix() for p in (ROOT / "dhal_jax").rglob("*.py")
               if "__pycache__" not in p.parts}
    assert modules and modules <= names, f"modules missing from the wheel: {sorted(modules - names)}"
    models = [p for p in (ROOT / "mjcf").iterdir() if p.is_file() and p.suffix != ".py"]
    assert {p.suffix for p in models} >= {".xml", ".png"}
    missing = {f"dhal_jax/mjcf/{p.name}" for p in models} - names
    assert not missing, f"MJCF files missing from the wheel: {sorted(missing)}"
    policy = {p.relative_to(ROOT).as_posix() for p in (ROOT / "dhal_jax" / "assets" / "policy").rglob("*")
              if p.is_file()}
    assert policy and policy <= names, f"policy files missing: {sorted(policy - names)}"


def test_wheel_metadata_license_and_console_scripts(wheel):
    assert "Copyright (c) 2026 the dhal_jax authors" in _dist_info(wheel, "/licenses/LICENSE")
    metadata = _dist_info(wheel, "/METADATA")
    assert "License-Expression: MIT" in metadata
    for extra in ("cuda", "notebooks", "dev"):
        assert f"Provides-Extra: {extra}\n" in metadata
    entry_points = _dist_info(wheel, "/entry_points.txt")
    section = entry_points.split("[console_scripts]\n")[1].split("\n[")[0]
    scripts = dict(line.split(" = ") for line in section.strip().splitlines())
    assert scripts == SCRIPTS


_INSTALLED_CHECK = """
import json, sys
from importlib import metadata
import mujoco
import dhal_jax
from dhal_jax import resources
from dhal_jax.envs.config import SCENES
from dhal_jax.envs.sim import scene_path
from dhal_jax.cli import load_skateboard_policy
loaded = {s: mujoco.MjModel.from_xml_path(str(scene_path(s))).nbody for s in SCENES}
mains = [ep.load() for ep in metadata.distribution("dhal_jax").entry_points if ep.group == "console_scripts"]
print(json.dumps({"package": dhal_jax.__file__, "mjcf": str(resources.mjcf_dir()),
                  "policy": str(resources.shipped_policy_dir()), "scenes": loaded,
                  "policy_iteration": load_skateboard_policy(None).iteration,
                  "mains": sorted(f"{m.__module__}:{m.__name__}" for m in mains)}))
"""


def test_installed_wheel_loads_its_scenes_and_policy(wheel, tmp_path):
    """Installed apart from the checkout (``--target``, dependencies from this environment), the
    package loads every scene and the shipped policy from its own files."""
    site = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-compile",
                    "--target", str(site), str(wheel)], check=True, timeout=300)
    env = {"PATH": "/usr/bin:/bin", "PYTHONPATH": str(site), "JAX_PLATFORMS": "cpu", "HOME": str(tmp_path)}
    proc = subprocess.run([sys.executable, "-c", _INSTALLED_CHECK], capture_output=True, text=True,
                          env=env, cwd=tmp_path, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    found = json.loads(proc.stdout.strip().splitlines()[-1])
    for key in ("package", "mjcf", "policy"):
        assert Path(found[key]).is_relative_to(site), (key, found[key])
    assert Path(found["mjcf"]) == site / "dhal_jax" / "mjcf"
    assert len(found["scenes"]) >= 4 and all(n > 0 for n in found["scenes"].values())
    assert found["policy_iteration"] > 0
    assert found["mains"] == sorted(SCRIPTS.values())

"""Console-script entry points (``dhal-train``, ``dhal-play``, ...; pyproject.toml): the process
settings of ``dhal_jax.runtime`` first, then the tool, so that they apply before JAX or
mujoco load."""

import importlib

from dhal_jax.runtime import configure_process


def _run(tool: str) -> int:
    configure_process()
    return importlib.import_module(f"dhal_jax.{tool}").main()


def train() -> int:
    return _run("train")


def play() -> int:
    return _run("play")


def eval() -> int:  # noqa: A001  (the tool's name)
    return _run("eval")


def sim2sim() -> int:
    return _run("sim2sim")


def export() -> int:
    return _run("export")


def bench() -> int:
    return _run("bench")

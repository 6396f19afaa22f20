"""Process settings for the command-line tools, applied before JAX starts a backend.

Importing dhal_jax changes nothing in the process. Each tool calls ``configure_process()``
first (its console script through ``dhal_jax.console``, ``python -m dhal_jax.TOOL`` at the top
of the module); a program that drives dhal_jax from Python calls it too (opt-in), before its
first JAX computation and before it imports mujoco: XLA reads ``XLA_FLAGS`` once, when the
backend starts, and mujoco fixes its OpenGL backend (``MUJOCO_GL``) when first imported.
"""

import os
import sys
from importlib import metadata

#: XLA:CPU's YNN fusion in jaxlib 0.10.2-0.11.x hangs (or crashes) some programs
#: (jax-ml/jax#39257); here: the policy + MJX rollout with >= ~32 envs on CPU never returns.
#: An empty fusion type turns it off; both pinned jaxlib versions know the flag.
YNN_OFF_FLAG = "--xla_cpu_experimental_ynn_fusion_type="


def jaxlib_version() -> tuple:
    """The installed jaxlib's (major, minor, patch), or () if unknown."""
    try:
        return tuple(int(p) for p in metadata.version("jaxlib").split(".")[:3])
    except (metadata.PackageNotFoundError, ValueError):
        return ()


def xla_flags(flags: str, version: tuple) -> str:
    """``flags`` (the current XLA_FLAGS) with ``YNN_OFF_FLAG`` added where ``version`` needs it;
    a YNN setting of the user's is kept."""
    if (0, 10, 2) <= version < (0, 12, 0) and "ynn_fusion_type" not in flags:
        return f"{flags} {YNN_OFF_FLAG}".strip()
    return flags


def headless_gl(environ, platform: str = sys.platform) -> bool:
    """True where rendering must go headless: Linux without a display and no ``MUJOCO_GL``
    chosen (mujoco's default backend, GLFW, needs a display)."""
    display = environ.get("DISPLAY") or environ.get("WAYLAND_DISPLAY")
    return platform.startswith("linux") and not display and "MUJOCO_GL" not in environ


def configure_process() -> None:
    """Set the XLA flags the tools run with (``xla_flags``) and, on a headless Linux machine
    where mujoco is not imported yet, ``MUJOCO_GL=egl`` in ``os.environ``."""
    flags = os.environ.get("XLA_FLAGS", "")
    wanted = xla_flags(flags, jaxlib_version())
    if wanted != flags:
        os.environ["XLA_FLAGS"] = wanted
    if headless_gl(os.environ) and "mujoco" not in sys.modules:
        os.environ["MUJOCO_GL"] = "egl"

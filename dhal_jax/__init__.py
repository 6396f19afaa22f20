"""dhal_jax: DHAL (Discrete-time Hybrid Automata Learning) for a Go1 on a skateboard, in JAX + MJX."""

import os
import sys
from importlib import metadata
from pathlib import Path

__version__ = "0.1.0"

#: Folder holding the MJCF models (``mjcf/`` at the repository root).
MJCF_DIR = Path(__file__).resolve().parent.parent / "mjcf"

#: XLA:CPU's YNN fusion in jaxlib 0.10.2-0.11.x hangs (or crashes) some programs
#: (jax-ml/jax#39257); here: the policy + MJX rollout with >= ~32 envs on CPU never returns.
#: An empty fusion type turns it off; both pinned jaxlib versions know the flag.
YNN_OFF_FLAG = "--xla_cpu_experimental_ynn_fusion_type="


def jaxlib_version() -> tuple:
    try:
        return tuple(int(p) for p in metadata.version("jaxlib").split(".")[:3])
    except (metadata.PackageNotFoundError, ValueError):
        return ()


def _turn_off_cpu_ynn_fusion() -> None:
    """Add ``YNN_OFF_FLAG`` to XLA_FLAGS (read when JAX starts its backends) where it applies."""
    flags = os.environ.get("XLA_FLAGS", "")
    if (0, 10, 2) <= jaxlib_version() < (0, 12, 0) and "ynn_fusion_type" not in flags:
        os.environ["XLA_FLAGS"] = f"{flags} {YNN_OFF_FLAG}".strip()


def _headless_gl_default() -> None:
    """``MUJOCO_GL=egl`` on a Linux machine without a display when ``MUJOCO_GL`` is unset:
    mujoco fixes its OpenGL backend when first imported, and its default (GLFW) needs a
    display; the video renderer (``io/video.py``) then works headless as it is."""
    headless = not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    if sys.platform.startswith("linux") and headless and "mujoco" not in sys.modules:
        os.environ.setdefault("MUJOCO_GL", "egl")


_turn_off_cpu_ynn_fusion()
_headless_gl_default()

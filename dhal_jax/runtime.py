"""Process settings for the command-line tools, applied before JAX starts a backend.

Importing dhal_jax changes nothing in the process. Each tool's ``main`` calls
``configure_process()`` first; a program that drives dhal_jax from Python on the CPU calls it
too (opt-in), before its first JAX computation: XLA reads ``XLA_FLAGS`` once, when the
backend starts, so a later call has no effect.
"""

import os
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


def configure_process() -> None:
    """Set the XLA flags the tools run with (``xla_flags``) in ``os.environ``."""
    flags = os.environ.get("XLA_FLAGS", "")
    wanted = xla_flags(flags, jaxlib_version())
    if wanted != flags:
        os.environ["XLA_FLAGS"] = wanted

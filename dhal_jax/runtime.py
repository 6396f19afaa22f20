"""Process settings for the command-line tools, applied before JAX starts a backend.

Importing dhal_jax changes nothing in the process. Each tool calls ``configure_process()``
first (its console script through ``dhal_jax.console``, ``python -m dhal_jax.TOOL`` at the top
of the module); a program that drives dhal_jax from Python calls it too (opt-in), before its
first JAX computation and before it imports mujoco: XLA reads ``XLA_FLAGS`` once, when the
backend starts, and mujoco fixes its OpenGL backend (``MUJOCO_GL``) when first imported.

The tools also keep compiled programs on disk (JAX's persistent compilation cache), so a
resumed or repeated run loads its training program instead of compiling it again (the smoke
preset on a 2-core CPU: 72 s to compile, 10 s from the cache). The folder is the user's
``JAX_COMPILATION_CACHE_DIR``, else ``$XDG_CACHE_HOME/dhal_jax/xla`` (``~/.cache/dhal_jax/xla``);
``JAX_ENABLE_COMPILATION_CACHE=false`` turns it off; deleting the folder is always safe.
"""

import contextlib
import os
import sys
from importlib import metadata

#: XLA:CPU's YNN fusion in jaxlib 0.10.2-0.11.x hangs (or crashes) some programs
#: (jax-ml/jax#39257); here: the policy + MJX rollout with >= ~32 envs on CPU never returns.
#: An empty fusion type turns it off; both pinned jaxlib versions know the flag.
YNN_OFF_FLAG = "--xla_cpu_experimental_ynn_fusion_type="
#: XLA:GPU runs loops as CUDA graphs ("command buffers") whose kernels a profiler trace does
#: not show one by one; an empty command-buffer list turns them off (``bench profile``).
COMMAND_BUFFER_OFF_FLAG = "--xla_gpu_enable_command_buffer="


def jaxlib_version() -> tuple:
    """The installed jaxlib's (major, minor, patch), or () if unknown."""
    try:
        return tuple(int(p) for p in metadata.version("jaxlib").split(".")[:3])
    except (metadata.PackageNotFoundError, ValueError):
        return ()


def xla_flags(flags: str, version: tuple, profiling: bool = False) -> str:
    """``flags`` (the current XLA_FLAGS) with ``YNN_OFF_FLAG`` added where ``version`` needs it
    and, when ``profiling``, ``COMMAND_BUFFER_OFF_FLAG``; a setting of the user's is kept."""
    if (0, 10, 2) <= version < (0, 12, 0) and "ynn_fusion_type" not in flags:
        flags = f"{flags} {YNN_OFF_FLAG}".strip()
    if profiling and "xla_gpu_enable_command_buffer" not in flags:
        flags = f"{flags} {COMMAND_BUFFER_OFF_FLAG}".strip()
    return flags


def headless_gl(environ, platform: str = sys.platform) -> bool:
    """True where rendering must go headless: Linux without a display and no ``MUJOCO_GL``
    chosen (mujoco's default backend, GLFW, needs a display)."""
    display = environ.get("DISPLAY") or environ.get("WAYLAND_DISPLAY")
    return platform.startswith("linux") and not display and "MUJOCO_GL" not in environ


def compilation_cache_dir(environ) -> str:
    """The folder of the persistent compilation cache: ``JAX_COMPILATION_CACHE_DIR`` if set,
    else ``dhal_jax/xla`` under ``XDG_CACHE_HOME`` (default ``~/.cache``)."""
    if environ.get("JAX_COMPILATION_CACHE_DIR"):
        return environ["JAX_COMPILATION_CACHE_DIR"]
    base = environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "dhal_jax", "xla")


def configure_process(compilation_cache: bool = True, profiling: bool = False) -> None:
    """Set the XLA flags the tools run with (``xla_flags``; ``profiling``: kernels one by one
    in a profiler trace, for ``bench profile``), on a headless Linux machine
    where mujoco is not imported yet ``MUJOCO_GL=egl`` in ``os.environ``, and JAX's
    persistent compilation cache (``compilation_cache_dir``; ``compilation_cache=False``
    turns it off for this process, as the benchmarks do: they time real compiles)."""
    flags = os.environ.get("XLA_FLAGS", "")
    wanted = xla_flags(flags, jaxlib_version(), profiling)
    if wanted != flags:
        os.environ["XLA_FLAGS"] = wanted
    if headless_gl(os.environ) and "mujoco" not in sys.modules:
        os.environ["MUJOCO_GL"] = "egl"
    import jax      # no backend starts here; the cache is opened at the first compile

    if not compilation_cache:
        jax.config.update("jax_enable_compilation_cache", False)
    elif jax.config.jax_compilation_cache_dir is None:
        folder = compilation_cache_dir(os.environ)
        try:                # a cache is only a speed-up: without a writable folder, compile
            os.makedirs(folder, exist_ok=True)
        except OSError:
            return
        if os.access(folder, os.W_OK):
            jax.config.update("jax_compilation_cache_dir", folder)


#: The event JAX records for each program it loads from the persistent compilation cache.
CACHE_HIT_EVENT = "/jax/compilation_cache/cache_hits"


@contextlib.contextmanager
def cache_hits():
    """Yields a list that gets one entry per program loaded from the persistent compilation
    cache inside the ``with`` block (the trainer says so beside its compile time)."""
    import jax

    hits = []

    def listener(event, **_):
        if event == CACHE_HIT_EVENT:
            hits.append(event)

    jax.monitoring.register_event_listener(listener)
    try:
        yield hits
    finally:
        jax.monitoring.unregister_event_listener(listener)


def device_description() -> str:
    """The local devices JAX computes on, as results name their card: ``gpu NVIDIA H100 80GB
    HBM3 x1``, ``cpu cpu x1``."""
    import jax

    devices = jax.local_devices()
    return f"{devices[0].platform} {devices[0].device_kind} x{len(devices)}"

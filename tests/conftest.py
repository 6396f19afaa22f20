"""Test-session settings: CPU JAX and a persistent compile cache shared by all tests.

Many tests compile the same jitted functions (env step, learner update) in separate
processes or fixtures; XLA's on-disk cache turns the repeats into loads. Subprocesses
started by tests inherit these variables. The session also gets the XLA flags that the
command-line tools set for themselves (``dhal_jax.runtime``): tests run the tools in process.
"""

import os
import tempfile

os.environ.setdefault("JAX_PLATFORMS", "cpu")
# mujoco fixes its OpenGL backend at its first import, which a test module may do before dhal_jax
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", os.path.join(tempfile.gettempdir(), "dhal_jax_test_jit_cache"))
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "1")

from dhal_jax.runtime import configure_process  # noqa: E402

configure_process()

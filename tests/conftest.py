"""Test-session settings: CPU JAX and a persistent compile cache shared by all tests.

Many tests compile the same jitted functions (env step, learner update) in separate
processes or fixtures; XLA's on-disk cache turns the repeats into loads. Subprocesses
started by tests inherit these variables. The session also gets the XLA flags that the
command-line tools set for themselves (``dhal_jax.runtime``): tests run the tools in process.

XLA compiles on one core, so the suite runs one pytest-xdist worker per core
(``pytest_xdist_auto_num_workers``), a whole test file per worker, the longest files first
(``pytest_collection_modifyitems``); ``-n 0`` runs it in one process.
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

#: at most this many workers, and one per ``WORKER_GIB`` of memory: a worker's compiled programs
#: grow to 5-7 GiB over the suite (two workers on 2 cores: 12.7 GiB in use at the peak)
MAX_WORKERS, WORKER_GIB = 4, 7


def pytest_xdist_auto_num_workers(config) -> int:
    """``-n auto``: one worker per core this process may use, capped by memory."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    try:
        memory_gib = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30
    except (ValueError, OSError, AttributeError):
        memory_gib = WORKER_GIB * MAX_WORKERS
    workers = min(cores, MAX_WORKERS, int(memory_gib // WORKER_GIB))
    return workers if workers > 1 else 0


#: the files that take longest with an empty compile cache (3 to 7 minutes each on 2 cores),
#: started first so that none of them is the suite's tail
LONGEST_FIRST = ("test_parallel.py", "test_experiments.py", "test_kill.py", "test_recipe_preset.py")


def pytest_collection_modifyitems(session, config, items) -> None:
    """Collection order is dispatch order (``--no-loadscope-reorder``): longest files first."""
    rank = {name: i for i, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))

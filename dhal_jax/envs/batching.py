"""``vmap_envs``: a function of one env applied to a batch of envs (leading axis).

On a GPU (and with jaxlib >= 0.11) this is ``jax.vmap``. On the CPU with jaxlib 0.10.x
(Python 3.11) a vmapped MJX step of more than about 32 envs can hang for good: jaxlib's
batched LAPACK Cholesky (MJX factorises the mass matrix and the Newton Hessian with it)
splits a large batch into chunks on XLA's CPU thread pool and waits for them, and two such
factorisations running at once can occupy every worker of a small pool while waiting
(seen in gdb on 2 cores: both workers in ``CholeskyFactorization`` ->
``BlockingCounter::Wait``; the 128-env smoke trainer hung in 3 of 3 runs, the bench at 64
envs in 5 of 6). jaxlib 0.11 no longer fans the batch out. On the CPU with jaxlib < 0.11
the batch is therefore stepped in chunks of at most ``CPU_CHUNK`` envs, one chunk after
another (``lax.map`` over vmapped chunks): the same per-env computation, at a modest cost
in CPU parallelism.
"""

import jax

from dhal_jax import jaxlib_version

#: the most envs one vmapped MJX step takes on the CPU with jaxlib < 0.11
CPU_CHUNK = 32


def chunk_size(num_envs: int) -> int:
    """Envs per chunk for a batch of ``num_envs``: all of them unless the CPU needs chunks
    (module docstring); then the largest divisor of ``num_envs`` up to ``CPU_CHUNK``."""
    if num_envs <= CPU_CHUNK or jax.default_backend() != "cpu" or jaxlib_version() >= (0, 11, 0):
        return num_envs
    return max(d for d in range(1, CPU_CHUNK + 1) if num_envs % d == 0)


def _split(x, size):
    return x.reshape((x.shape[0] // size, size) + x.shape[1:])


def _merge(x):
    return x.reshape((x.shape[0] * x.shape[1],) + x.shape[2:])


def vmap_envs(fn, *args):
    """``jax.vmap(fn)(*args)`` over the leading env axis of every leaf of ``args``, in
    chunks of ``chunk_size`` envs where the CPU needs them."""
    num_envs = jax.tree.leaves(args)[0].shape[0]
    size = chunk_size(num_envs)
    batched = jax.vmap(fn)
    if size == num_envs:
        return batched(*args)
    chunks = jax.tree.map(lambda x: _split(x, size), args)
    return jax.tree.map(_merge, jax.lax.map(lambda a: batched(*a), chunks))

"""``vmap_envs``: a function of one env applied to a batch of envs (leading axis).

On a GPU (and with jaxlib >= 0.11) this is ``jax.vmap``. On the CPU with jaxlib 0.10.x
(Python 3.11) a vmapped MJX step of more than 30 envs can hang for good: jaxlib's batched
LAPACK Cholesky (MJX factorises the mass matrix and the Newton Hessian with it) splits a batch
into chunks on XLA's CPU thread pool and waits for them, and two such factorisations running
at once can occupy every worker of a small pool while waiting (seen in gdb on 2 cores: both
workers in ``CholeskyFactorization`` -> ``BlockingCounter::Wait``; the 128-env smoke trainer
hung in 3 of 3 runs, the bench at 64 envs in 5 of 6 and at 32 envs in 2 of 3). It splits only
when the batch's cost, ``batch * n**3 / 3`` for n x n matrices, reaches 200,000 (read off
jaxlib 0.10.2's ``_lapack.so``; jaxlib 0.11 never splits): for this scene's n = nv = 27 from
31 matrices on. On the CPU with jaxlib < 0.11 the batch is therefore stepped in chunks of at
most ``CPU_CHUNK`` envs, one chunk after another (``lax.map`` over vmapped chunks): the same
per-env computation, each factorisation done inline, at a modest cost in CPU parallelism.
"""

import jax

from dhal_jax.runtime import jaxlib_version

#: jaxlib 0.10's LAPACK kernels run a batch inline below this cost (module docstring)
LAPACK_INLINE_COST = 200_000
#: the most envs one vmapped MJX step takes on the CPU with jaxlib < 0.11: the largest batch
#: of the scene's 27 x 27 factorisations that stays below LAPACK_INLINE_COST
CPU_CHUNK = 30


def chunk_size(num_envs: int) -> int:
    """Envs per chunk for a batch of ``num_envs``: all of them unless the CPU needs chunks
    (module docstring); then the largest divisor of ``num_envs`` up to ``CPU_CHUNK``."""
    if num_envs <= CPU_CHUNK or jax.default_backend() != "cpu" or jaxlib_version() >= (0, 11, 0):
        return num_envs
    return max(d for d in range(1, CPU_CHUNK + 1) if num_envs % d == 0)


def _split(x, size):
    # not lax.map(batch_size=): its reshape(-1, ...) fails on MJX's zero-size leaves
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

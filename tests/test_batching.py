"""vmap_envs: chunked on the CPU with jaxlib < 0.11 (envs/batching.py), else a plain vmap."""

import jax
import jax.numpy as jnp
import numpy as np

from dhal_jax.envs import batching


def _one_env(state, action):
    """A per-env function with a zero-size leaf and a pytree output, like env.step."""
    return {"x": state["x"] * action.sum(), "empty": state["empty"], "n": jnp.linalg.norm(action)}


def test_chunk_size(monkeypatch):
    monkeypatch.setattr(batching, "jaxlib_version", lambda: (0, 10, 2))
    assert jax.default_backend() == "cpu"
    assert [batching.chunk_size(n) for n in (8, 30, 32, 64, 128, 100, 37)] == [8, 30, 16, 16, 16, 25, 1]
    monkeypatch.setattr(batching, "jaxlib_version", lambda: (0, 11, 2))
    assert batching.chunk_size(100) == 100


def test_cpu_chunk_keeps_the_scene_factorisations_inline():
    """A chunk of CPU_CHUNK envs factorises its nv x nv matrices below jaxlib 0.10's split
    cost, one env more does not (so the chunk is as large as it can safely be)."""
    from dhal_jax.envs.config import EnvConfig
    from dhal_jax.envs.sim import load_scene

    cost = load_scene(EnvConfig()).nv ** 3 // 3
    assert batching.CPU_CHUNK * cost < batching.LAPACK_INLINE_COST <= (batching.CPU_CHUNK + 1) * cost


def test_chunked_equals_vmap(monkeypatch):
    monkeypatch.setattr(batching, "jaxlib_version", lambda: (0, 10, 2))
    n = 100
    state = {"x": jnp.arange(n * 3, dtype=jnp.float32).reshape(n, 3), "empty": jnp.zeros((n, 0))}
    action = jax.random.normal(jax.random.PRNGKey(0), (n, 12))
    chunked = jax.jit(lambda s, a: batching.vmap_envs(_one_env, s, a))
    assert "while" in chunked.lower(state, action).as_text()     # chunks stepped in a loop
    want = jax.vmap(_one_env)(state, action)
    got = chunked(state, action)
    for k in want:
        assert got[k].shape == want[k].shape
        np.testing.assert_allclose(got[k], want[k], rtol=1e-6)

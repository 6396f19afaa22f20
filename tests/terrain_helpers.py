"""Helpers of the terrain tests: the scene generators (``mjcf/make_*.py``, scripts rather than
package modules) loaded as modules, and a few env steps holding the reset pose."""

import importlib.util

import jax
import jax.numpy as jnp
import numpy as np

from dhal_jax.envs import robot
from dhal_jax.resources import mjcf_path

GLIDE_ACTION = (robot.GLIDE_POSE - robot.DEFAULT_POSE) / robot.ACTION_SCALE


def generator(name: str):
    """``mjcf/<name>.py`` as a module."""
    spec = importlib.util.spec_from_file_location(name, mjcf_path(f"{name}.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def hold_reset_pose(env, state, steps: int = 10):
    """``steps`` env steps of a batch holding its reset keyframe's pose (glide or push); the
    episodes must stay alive, finite and fault-free with all four wheels down. Returns the
    trunk's height above the terrain (N,) and the final state."""
    glide = np.asarray(state.info["contacts"].on_board[:, robot.LEGS.index("FR")]) > 0.5
    action = jnp.asarray(np.where(glide[:, None], GLIDE_ACTION, 0.0), jnp.float32)
    step_fn = jax.jit(jax.vmap(env.step))
    for _ in range(steps):
        state = step_fn(state, action)
        assert np.all(np.asarray(state.done) == 0.0)
    sim = state.info["sim"]
    assert all(np.isfinite(np.asarray(x)).all() for x in jax.tree.leaves(sim))
    assert np.all(np.asarray(state.info["contacts"].wheels) == 1.0)
    assert np.all(np.asarray(state.metrics["physics_fault"]) == 0.0)
    base = np.asarray(sim.base_pos)
    return base[:, 2] - np.asarray(env.terrain.height(jnp.asarray(base[:, :2]))), state

"""Environments: ``make(name, **overrides)`` builds one by name (docs/architecture.md).

``"skateboard"`` is the MJX Go1-on-a-skateboard world (``EnvConfig`` overrides); names
starting with ``"toy"`` are the small pure-JAX envs of ``dhal_jax.envs.toy`` (imported
lazily, with ``ToyConfig`` overrides).
"""

import importlib

#: env name -> "module:factory"; the factory takes ``**overrides``.
ENVS = {"skateboard": "dhal_jax.envs.skateboard:make_skateboard"}
TOY_PREFIX = "toy"


def make(name: str, **overrides):
    """Build env ``name``; raises ValueError naming the valid envs for an unknown name."""
    if name.startswith(TOY_PREFIX):
        from dhal_jax.envs import toy
        if name not in toy.TOY_ENVS:
            raise ValueError(f"unknown env {name!r}; valid envs: {', '.join(env_names())}")
        return toy.make_toy(name, **overrides)
    if name not in ENVS:
        raise ValueError(f"unknown env {name!r}; valid envs: {', '.join(env_names())}")
    module, factory = ENVS[name].split(":")
    return getattr(importlib.import_module(module), factory)(**overrides)


def env_names() -> list:
    """All names ``make`` accepts."""
    from dhal_jax.envs import toy
    return sorted(ENVS) + sorted(toy.TOY_ENVS)

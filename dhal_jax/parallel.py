"""Data-parallel training: the env batch sharded over devices, parameters replicated.

``Placement(n)`` decides where a ``TrainState`` lives and how the trainer's per-device parts
run. With one device everything is a plain ``jax.jit`` (no collectives, ``axis_name=None``).
With ``n > 1`` the chunk is still one ``jax.jit``; inside it each iteration runs two
``jax.shard_map``s over a 1-D mesh with axis ``"devices"`` (``Placement.map``):

- the rollout (policy act + MJX step, ``training.step.collect``): embarrassingly parallel,
  mapped with ``check_vma=False``. MJX's constraint solver cannot be traced with vma checks
  (its ``lax.cond`` returns a constant ``False`` on one branch and device-varying bools on
  the other), so the check is off for exactly this part; its only collectives are the
  ``pmean``/``psum`` of its metrics;
- the learner update (``training.update.update(..., axis_name="devices")``), vma-checked:
  gradients, advantage statistics and the metrics are ``pmean``ed.

Every ``TrainState`` field listed in ``SHARDED_FIELDS`` (env states, env indices, running
episode statistics) is split along its leading env axis, the rest (learner state, key,
iteration counter) is replicated; the rollout batch passes from one map to the other split
along its env axis (``TIME_ENV``). Per-env random keys are ``fold_in``s of global env
indices, so a run gives the same rollouts for any device count at the same total batch. The
update then matches a one-device run to float rounding when the minibatch split does not
matter (``num_minibatches=1``) apart from the dynamics loss's noise samples (every device
draws them from the same key for its own shard, so they differ from a one-device draw;
tests/test_parallel.py); otherwise each device shuffles its own envs into
minibatches, which is statistically but not numerically the same. Checkpoints hold global
arrays, so a run may resume on another device count.

Multi-host (not testable on one machine): set ``DHAL_COORDINATOR_ADDRESS`` (host:port of
process 0), ``DHAL_NUM_PROCESSES`` and ``DHAL_PROCESS_ID`` on every host and start the same
command; ``maybe_initialize_distributed()`` (called first by the train CLI) then runs
``jax.distributed.initialize`` and the mesh spans ``jax.devices()`` of all processes.
"""

import dataclasses
import functools
import os

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec as P

from dhal_jax.config_utils import ConfigError

AXIS = "devices"
#: TrainState fields split over devices along the env axis; all others are replicated.
SHARDED_FIELDS = ("env_state", "env_ids", "episode_return", "episode_length")
#: Specs of arrays split along a leading env axis, along a (time, env, ...) env axis, and
#: of replicated ones.
ENV = P(AXIS)
TIME_ENV = P(None, AXIS)
REPLICATED = P()


def maybe_initialize_distributed() -> bool:
    """``jax.distributed.initialize`` from ``DHAL_*`` env vars; True if it ran."""
    address = os.environ.get("DHAL_COORDINATOR_ADDRESS")
    if not address:
        return False
    try:
        num = int(os.environ["DHAL_NUM_PROCESSES"])
        pid = int(os.environ["DHAL_PROCESS_ID"])
    except (KeyError, ValueError):
        raise ConfigError("DHAL_COORDINATOR_ADDRESS needs integer DHAL_NUM_PROCESSES and "
                          "DHAL_PROCESS_ID") from None
    jax.distributed.initialize(coordinator_address=address, num_processes=num, process_id=pid)
    return True


def resolve_devices(requested=None) -> int:
    """The device count to use: ``requested``, or all devices when None."""
    available = len(jax.devices())
    if requested is None:
        return available
    if not 1 <= requested <= available:
        raise ConfigError(f"--devices must be in [1, {available}], got {requested}")
    return requested


def state_specs(ts):
    """PartitionSpec prefix tree of a TrainState (sharded env axis, replicated rest)."""
    return ts.replace(**{f.name: ENV if f.name in SHARDED_FIELDS else REPLICATED
                         for f in dataclasses.fields(ts)})


def _is_spec(x) -> bool:
    return isinstance(x, P)


class Placement:
    """Where train states live and how trainer functions are compiled for ``devices``."""

    def __init__(self, devices: int = 1):
        self.devices = devices
        self.mesh = None
        if devices > 1:
            self.mesh = Mesh(np.array(jax.devices()[:devices]), (AXIS,))

    def shardings(self, ts):
        """A sharding per leaf of ``ts`` (arrays or ShapeDtypeStructs)."""
        if self.mesh is None:
            single = jax.sharding.SingleDeviceSharding(jax.devices()[0])
            return jax.tree.map(lambda _: single, ts)
        return jax.tree.map(
            lambda spec, sub: jax.tree.map(lambda _: NamedSharding(self.mesh, spec), sub),
            state_specs(ts), ts, is_leaf=_is_spec)

    def put(self, ts):
        return jax.device_put(ts, self.shardings(ts))

    def abstract(self, shapes):
        """ShapeDtypeStructs of ``shapes`` with this placement's shardings (for restore)."""
        return jax.tree.map(lambda x, s: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=s),
                            shapes, self.shardings(shapes))

    def map(self, fn, in_specs, out_specs, check_vma: bool = True):
        """``fn(*args, axis_name=...)`` run on every device's shard of its arguments
        (``jax.shard_map`` with these specs), or, on one device, ``fn(*args, axis_name=None)``.
        ``check_vma=False`` only for code that cannot be traced with vma checks (MJX)."""
        if self.mesh is None:
            return functools.partial(fn, axis_name=None)
        return jax.shard_map(functools.partial(fn, axis_name=AXIS), mesh=self.mesh, in_specs=in_specs,
                             out_specs=out_specs, check_vma=check_vma)

    def jit(self, fn, ts, donate: bool = True):
        """``jax.jit`` of ``fn(ts) -> (ts, metrics)``, its output placed as ``ts`` (so the next
        call, on the output, hits the same compiled function); ``ts`` gives the structure."""
        donate_argnums = (0,) if donate else ()
        if self.mesh is None:
            return jax.jit(fn, donate_argnums=donate_argnums)
        return jax.jit(fn, donate_argnums=donate_argnums,
                       out_shardings=(self.shardings(ts), NamedSharding(self.mesh, REPLICATED)))

"""Data-parallel training: the env batch sharded over devices, parameters replicated.

``Placement(n)`` decides where a ``TrainState`` lives and how the trainer's functions are
compiled. With one device it is a plain ``jax.jit`` (the single-device code path, no
collectives). With ``n > 1`` the function runs under ``jax.shard_map`` over a 1-D mesh with
axis ``"devices"``: every ``TrainState`` field listed in ``SHARDED_FIELDS`` (env states,
env indices, running episode statistics) is split along its leading env axis, the rest
(learner state, key, iteration counter) is replicated, ``training.update.update(...,
axis_name="devices")`` averages gradients and advantage statistics with ``pmean``, and the
trainer ``pmean``s/``psum``s its metrics. Per-env random keys are ``fold_in``s of global env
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
    return ts.replace(**{f.name: P(AXIS) if f.name in SHARDED_FIELDS else P()
                         for f in dataclasses.fields(ts)})


def _varying(x) -> frozenset:
    """Mesh axes along which ``x`` (a traced value) differs between devices."""
    return jax.typeof(x).manual_axis_type.varying


def match_varying(new, old):
    """Mark leaves of ``new`` device-varying where ``old``'s are, so a ``lax.scan`` carry keeps
    its type under ``shard_map`` (an env may return constants, e.g. a fixed reward term).
    Outside ``shard_map`` nothing varies and this is the identity."""
    def fix(n, o):
        missing = tuple(sorted(_varying(o) - _varying(n)))
        return jax.lax.pcast(n, missing, to="varying") if missing else n
    return jax.tree.map(fix, new, old)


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

    def jit(self, fn, ts, donate: bool = True, **kwargs):
        """Compile ``fn(ts, **kwargs, axis_name=...) -> (ts, metrics)`` for this placement.

        ``ts`` is only used for its structure (the shard_map specs)."""
        donate_argnums = (0,) if donate else ()
        if self.mesh is None:
            return jax.jit(functools.partial(fn, **kwargs), donate_argnums=donate_argnums)
        specs = state_specs(ts)
        mapped = jax.shard_map(functools.partial(fn, axis_name=AXIS, **kwargs), mesh=self.mesh,
                               in_specs=(specs,), out_specs=(specs, P()))
        return jax.jit(mapped, donate_argnums=donate_argnums)

"""Several seeds of one configuration trained at once, in one process and one compiled program.

The paper reports its training curves as mean and spread over seeds (Sec. V-C, Fig. 7).
``run_seeds(cfgs, group_dir)`` trains the configs ``cfgs`` (one per seed, equal in all but
``seed``) together: their ``TrainState``s are stacked along a leading seed axis and each
chunk is ``jax.vmap`` of ``training.step.train_chunk`` over that axis, jitted once for the
group (``SeedGroup``). Every seed keeps its own key, so seed ``s`` of a group follows the
run of ``python -m dhal_jax.train seed=s`` (the same rollouts and updates, to float
rounding). The host loop is ``training.loop.train_loop``; each seed gets an ordinary run
directory ``group_dir/s<seed>/`` (``config.json`` with its seed, ``metrics.jsonl``, ``tb/``,
``checkpoints/``) that the eval and export tools read and that ``python -m dhal_jax.train
--resume group_dir/s<seed>`` continues alone. ``--resume group_dir`` continues the whole
group from the latest checkpoint step that every seed saved (later ones, left by a run
stopped between two seeds' saves, are deleted). In a seed's records ``env_steps_per_s``
is its own rate; the group's is S times that (the progress line shows the group's).
One device only: a seed group of a multi-device run is refused.
"""

import dataclasses
import functools
import io
import time
from contextlib import ExitStack
from pathlib import Path

import jax
import jax.numpy as jnp

from dhal_jax.config import TrainConfig, config_json
from dhal_jax.config_utils import ConfigError, check
from dhal_jax.io.checkpoints import CheckpointError, Checkpointer
from dhal_jax.io.metrics import MetricsLogger
from dhal_jax.training.loop import Run, restore_state, train_loop
from dhal_jax.training.step import TrainState, get_trainer, train_chunk


def parse_seeds(text: str) -> tuple:
    """``"0,1,2"`` -> (0, 1, 2); ConfigError unless distinct integers >= 0."""
    try:
        seeds = tuple(int(part) for part in text.split(","))
    except ValueError:
        seeds = ()
    check(bool(seeds) and all(s >= 0 for s in seeds),
          f"--seeds must be comma-separated integers >= 0 (e.g. 0,1,2), got {text!r}")
    check(len(set(seeds)) == len(seeds), f"--seeds lists a seed twice: {text!r}")
    return seeds


def seed_dir(group_dir, seed: int) -> Path:
    """The run directory of ``seed`` in a seed group."""
    return Path(group_dir) / f"s{seed}"


def seed_dirs(group_dir) -> list:
    """The seed run directories (``s<seed>/config.json``) of ``group_dir`` by seed; empty
    when ``group_dir`` is a run directory itself or holds no seed runs."""
    group_dir = Path(group_dir)
    if not group_dir.is_dir() or (group_dir / "config.json").exists():
        return []
    found = [p for p in group_dir.iterdir()
             if p.name[:1] == "s" and p.name[1:].isdigit() and (p / "config.json").is_file()]
    return sorted(found, key=lambda p: int(p.name[1:]))


def check_group(cfgs: tuple) -> tuple:
    """``cfgs`` if they can train as one seed group (one device, distinct seeds, configs
    equal in all but the seed); else ConfigError."""
    first = cfgs[0]
    check(first.devices == 1, f"a seed group trains on one device, got devices={first.devices}; "
                              "pass --devices 1")
    check(len({c.seed for c in cfgs}) == len(cfgs), "the seed group lists a seed twice")
    for c in cfgs:
        check(dataclasses.replace(c, seed=first.seed) == first,
              f"seed {c.seed}'s config differs from seed {first.seed}'s; a group shares one config")
    return cfgs


def stack(states: list):
    """Trees of equal structure -> one tree with a leading axis (one entry per seed)."""
    return jax.tree.map(lambda *xs: jnp.stack(xs), *states)


def unstack(tree, n: int) -> list:
    """Inverse of ``stack``: the ``n`` trees along the leading axis (arrays or host numpy)."""
    return [jax.tree.map(lambda x, i=i: x[i], tree) for i in range(n)]


class SeedGroup:
    """The vmapped chunk functions of one config for a stack of ``size`` seeds (one device):
    the interface of ``training.step.Trainer`` that ``training.loop.train_loop`` uses."""

    def __init__(self, cfg: TrainConfig, size: int):
        check(cfg.devices == 1, f"a seed group trains on one device, got devices={cfg.devices}")
        self.trainer = get_trainer(cfg)
        self.size = size
        self._chunks = {}
        self.compiled = set()

    def init_state(self, seeds) -> TrainState:
        """Fresh train states of ``seeds``, stacked (seed axis first)."""
        check(len(seeds) == self.size, f"this group trains {self.size} seeds, got {len(seeds)}")
        return stack([self.trainer.init_state(s) for s in seeds])

    def _chunk_fn(self, length: int):
        if length not in self._chunks:
            fn = functools.partial(train_chunk, env=self.trainer.env, cfg=self.trainer.cfg, length=length)
            self._chunks[length] = jax.jit(jax.vmap(fn), donate_argnums=(0,))
        return self._chunks[length]

    def chunk(self, ts: TrainState, length: int):
        """``length`` iterations of every seed from ``ts`` (donated): ``(new state, metrics)``,
        metrics ``(seeds, length)`` per key."""
        return self._chunk_fn(length)(ts)

    def compile_chunk(self, ts: TrainState, length: int) -> float:
        """Compile the ``length``-iteration chunk ahead of time; returns seconds."""
        if length in self.compiled:
            return 0.0
        start = time.perf_counter()
        self._chunks[length] = self._chunk_fn(length).lower(ts).compile()
        self.compiled.add(length)
        return time.perf_counter() - start


@functools.lru_cache(maxsize=4)
def _group_for(core: TrainConfig, size: int) -> SeedGroup:
    return SeedGroup(core, size)


def get_group(cfg: TrainConfig, size: int) -> SeedGroup:
    """A ``SeedGroup`` of ``size`` seeds, shared by configs that ``training.step.get_trainer``
    shares a trainer between (so a resumed group, and tests, reuse the compiled chunks)."""
    return _group_for(get_trainer(cfg).cfg, size)


def _restore_group(group: SeedGroup, ckpts: list, cfgs: tuple) -> TrainState:
    """The seeds' states at the latest step that every seed saved, stacked."""
    steps = [set(c.all_steps()) for c in ckpts]
    common = set.intersection(*steps)
    if not common:
        have = ", ".join(f"seed {c.seed}: {sorted(s) or 'none'}" for c, s in zip(cfgs, steps))
        raise CheckpointError(f"the seeds share no checkpoint step ({have}); resume each with "
                              "python -m dhal_jax.train --resume DIR/s<seed>")
    step = max(common)
    for c in ckpts:
        c.discard_after(step)
    return stack([restore_state(group.trainer, c, cfg, step) for c, cfg in zip(ckpts, cfgs)])


def run_seeds(cfgs: tuple, group_dir, resume: bool = False, stream=None, stop=None) -> TrainState:
    """Train the seed group ``cfgs`` (``check_group``) in ``group_dir/s<seed>/`` (new, or
    resumed); progress lines go to ``stream`` (default stdout), ``stop`` as in
    ``training.loop.run``. Returns the final states, stacked."""
    cfgs = check_group(tuple(cfgs))
    group = get_group(cfgs[0], len(cfgs))
    dirs = [seed_dir(group_dir, c.seed) for c in cfgs]
    if not resume:
        ts = group.init_state([c.seed for c in cfgs])
        existing = [str(d) for d in dirs if d.exists()]
        if existing:
            raise ConfigError(f"{existing[0]} already exists; pick another --out or use --resume")
        for d in dirs:
            d.mkdir(parents=True)
    with ExitStack() as on_exit:
        ckpts = []
        for d, cfg in zip(dirs, cfgs):
            ckpts.append(Checkpointer(d / "checkpoints", keep=cfg.keep_checkpoints, create=not resume))
            on_exit.callback(ckpts[-1].close)
        if resume:
            ts = _restore_group(group, ckpts, cfgs)
        start = int(jnp.max(ts.iteration))
        runs = []
        for i, (d, cfg, ckpt) in enumerate(zip(dirs, cfgs, ckpts)):
            (d / "config.json").write_text(config_json(cfg))
            logger = MetricsLogger(d, start_iteration=start, tensorboard=cfg.tensorboard,
                                   stream=stream if i == 0 else io.StringIO())
            on_exit.callback(logger.close)
            runs.append(Run(cfg, ckpt, logger))
        return train_loop(group, runs, ts, resumed=resume, stop=stop, unstack=unstack)


"""JSON benchmarks: ``python -m dhal_jax.bench {env,...} [options]``.

Each benchmark is a subcommand with its own argparse subparser (``add_<name>_parser``) and a
function ``bench_<name>(args) -> dict``; ``main`` prints the dict as JSON. Compile time is
measured apart (ahead-of-time ``lower().compile()``, no persistent cache) and excluded from
every rate; each timed call runs after one warm-up call and ends with ``block_until_ready``.

env: raw MJX physics steps/s of the scene (``vmap(mjx.step)`` in a jitted ``lax.scan``,
nominal model, random joint targets per control step) and full ``env.step`` env-steps/s
(random actions in [-3, 3], auto-reset included; skipped with ``--physics-only``), at each
batch size. ``key=value`` overrides of
``EnvConfig`` (``env.KEY=`` of ``dhal_jax.train``) measure a variant:
``python -m dhal_jax.bench env --physics-only solver_iterations=3``.

train: end-to-end training env-steps/s of a preset (``--preset paper``, ``key=value``
overrides as for ``dhal_jax.train``), time per iteration, compile time of the training
chunk, device memory, and the rollout-only env-step rate (``learner.act`` + ``env.step``, no
update) measured in the same run; ``learner_share`` = 1 - rollout time / iteration time.
``python -m dhal_jax.bench train --preset smoke --iterations 2 num_envs=8 num_steps=4``

cost: the learner's arithmetic per iteration from XLA's cost analysis (no timing): GFLOP and
GB accessed of one minibatch step (PPO gradient, dynamics gradient, the whole step with both
optimisers) and of the rollout's ``learner.act``; ``python -m dhal_jax.bench cost --preset paper``.

profile: device time per named scope (rollout ``act``, ``env_step``/``physics`` and MJX's
stages, ``ppo_grad``, ``dynamics_grad``, ``optimizer``) of a preset's training chunk, from a
profiler trace (``dhal_jax.profiling``). It runs with XLA:GPU's command buffers off
(``runtime.COMMAND_BUFFER_OFF_FLAG``, unless ``XLA_FLAGS`` sets them), so that the trace shows
every kernel; its ``iteration_s`` is therefore that of this setting, ``bench train`` times the
default one.
``python -m dhal_jax.bench profile --preset smoke --iterations 1 num_envs=8 num_steps=4``
(``--trace-dir DIR`` keeps the trace for TensorBoard or Perfetto).

seeds: training env-steps/s of ``--seeds S`` seeds vmapped together (``training.seeds``, one
compiled program) against one seed alone, in the same run:
``python -m dhal_jax.bench seeds --preset recipe --seeds 4``.

learner: seconds per learner minibatch step (random data of the preset's minibatch size, a
scan of ``--repeats`` steps) for each ``--variant``, the first being the baseline:
``python -m dhal_jax.bench learner --variant learner.encoder_conv=xla --variant ''``.
"""

import argparse
import functools
import json
import os
import sys
import time

import jax
import jax.numpy as jnp
from dhal_jax.envs.mjx_quiet import mjx

from dhal_jax.config_utils import ConfigError, OneLineParser, check, fields_dict
from dhal_jax.envs import make, robot
from dhal_jax.envs.batching import vmap_envs
from dhal_jax.runtime import configure_process
from dhal_jax.xla_cost import cost_analysis


def _platform() -> dict:
    """The device, backend and XLA flags a result was measured with."""
    return {"device": str(jax.devices()[0]), "backend": jax.default_backend(),
            "xla_flags": os.environ.get("XLA_FLAGS", "")}


def _compile(fn, *args):
    """(compiled fn, compile seconds)."""
    start = time.perf_counter()
    compiled = jax.jit(fn).lower(*args).compile()
    return compiled, time.perf_counter() - start


def _timed(compiled, *args):
    """Seconds of one call after a warm-up call."""
    jax.block_until_ready(compiled(*args))
    start = time.perf_counter()
    jax.block_until_ready(compiled(*args))
    return time.perf_counter() - start


def _physics_control_step(model, substeps, d, key):
    """Random joint targets (as ``env.step`` sets them from actions in [-3, 3]), held for
    ``substeps`` batched ``mjx.step`` calls: moving, varied contacts keep the solver
    iterating as in training (a batch at rest converges in one Newton iteration)."""
    action = jax.random.uniform(key, d.ctrl.shape, jnp.float32, -robot.ACTION_BOUND, robot.ACTION_BOUND)
    d = d.replace(ctrl=jnp.asarray(robot.DEFAULT_POSE) + robot.ACTION_SCALE * action)
    step = functools.partial(mjx.step, model)
    return jax.lax.scan(lambda d, _: (vmap_envs(step, d), None), d, None, length=substeps)[0], None


def physics_rollout(model, data, key, steps, substeps):
    """``steps`` control steps of ``substeps`` batched ``mjx.step`` calls each, in one scan
    (data has a leading env axis; nominal model, no env logic)."""
    body = functools.partial(_physics_control_step, model, substeps)
    return jax.lax.scan(body, data, jax.random.split(key, steps))[0]


def env_rollout(env, state, key, steps):
    """``steps`` batched ``env.step`` calls with uniform random actions in one scan."""
    shape = (state.done.shape[0], robot.NUM_JOINTS)

    def body(s, k):
        action = jax.random.uniform(k, shape, jnp.float32, -robot.ACTION_BOUND, robot.ACTION_BOUND)
        return vmap_envs(env.step, s, action), None

    return jax.lax.scan(body, state, jax.random.split(key, steps))[0]


def bench_env(args) -> dict:
    """Physics and env throughput of the skateboard scene at each ``args.envs`` batch."""
    from dhal_jax.config import apply_overrides, parse_overrides
    from dhal_jax.envs.config import EnvConfig

    overrides = parse_overrides(args.overrides)
    env = make("skateboard", **fields_dict(apply_overrides(EnvConfig(scene=args.scene), overrides)))
    key = jax.random.PRNGKey(args.seed)
    results = []
    for n in args.envs:
        reset, reset_compile = _compile(lambda keys: vmap_envs(env.reset, keys), jax.random.split(key, n))
        state = reset(jax.random.split(key, n))
        substeps = args.steps * env.config.decimation
        physics, physics_compile = _compile(
            lambda d, k: physics_rollout(env.model, d, k, args.steps, env.config.decimation),
            state.pipeline_state, key)
        physics_s = _timed(physics, state.pipeline_state, key)
        row = {"envs": n, "physics_steps_per_s": n * substeps / physics_s,
               "physics_compile_s": physics_compile, "reset_compile_s": reset_compile}
        if not args.physics_only:
            rollout, env_compile = _compile(lambda s, k: env_rollout(env, s, k, args.steps), state, key)
            env_s = _timed(rollout, state, key)
            row.update(env_steps_per_s=n * args.steps / env_s, env_compile_s=env_compile)
        results.append(row)
    return {"benchmark": "env", "scene": args.scene, "steps": args.steps,
            "overrides": overrides, "physics_targets": "random",
            "decimation": env.config.decimation, **_platform(), "results": results}


def add_env_parser(sub) -> None:
    p = sub.add_parser("env", help="MJX physics and env.step throughput")
    p.add_argument("--envs", type=int, nargs="+", default=[4096, 8192], help="batch sizes")
    p.add_argument("--steps", type=int, default=100, help="control steps per timed rollout")
    p.add_argument("--scene", default="flat", help="scene name (mjcf/scene_<scene>.xml)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--physics-only", action="store_true", help="skip the env.step rollout")
    p.add_argument("overrides", nargs="*", metavar="key=value", help="EnvConfig overrides")
    p.set_defaults(run=bench_env)


def bench_train(args) -> dict:
    """End-to-end training rate of a preset, and its rollout-only env-step rate in the same run."""
    from dhal_jax import parallel
    from dhal_jax.config import build_config, parse_overrides
    from dhal_jax.envs.rewards import GROUPS
    from dhal_jax.training.step import Trainer

    overrides = parse_overrides(args.overrides)
    cfg = build_config(args.preset, overrides, devices=parallel.resolve_devices(args.devices))
    trainer = Trainer(cfg)        # fresh: its compile time is part of the result
    ts = trainer.init_state(cfg.seed)
    rollout_compile = trainer.compile_rollout(ts)
    jax.block_until_ready(trainer.rollout_only(ts))           # warm-up
    start = time.perf_counter()
    jax.block_until_ready(trainer.rollout_only(ts))
    rollout_s = time.perf_counter() - start
    chunk, metrics = _chunk_rate(trainer, ts, args.iterations, 1, cfg.steps_per_iteration)
    compile_s, iteration_s = chunk["compile_s"], chunk["iteration_s"]
    stats = jax.local_devices()[0].memory_stats()
    memory = None if stats is None else {k: stats[k] for k in ("bytes_in_use", "peak_bytes_in_use",
                                                                "bytes_limit") if k in stats}
    steps = cfg.steps_per_iteration
    return {"benchmark": "train", "preset": cfg.preset, "overrides": overrides, "env": cfg.env_name,
            "num_envs": cfg.num_envs, "num_steps": cfg.num_steps, "devices": cfg.devices,
            "iterations": args.iterations, **_platform(),
            "train_env_steps_per_s": steps / iteration_s, "iteration_s": iteration_s,
            "compile_s": compile_s, "rollout_compile_s": rollout_compile,
            "rollout_env_steps_per_s": steps / rollout_s, "rollout_s": rollout_s,
            "learner_share": max(0.0, 1.0 - rollout_s / iteration_s),
            "final_reward_total": float(sum(jnp.mean(metrics[f"reward/{g}"]) for g in GROUPS)),
            "device_memory": memory}


def _add_chunk_parser(sub, name: str, help: str, iterations: int, run) -> argparse.ArgumentParser:
    """Subcommand timing a preset's training chunk (``train``, ``profile``)."""
    p = sub.add_parser(name, help=help)
    p.add_argument("--preset", default="paper")
    p.add_argument("--iterations", type=int, default=iterations, help="iterations per timed chunk")
    p.add_argument("--devices", type=int, default=None, help="data-parallel devices (default all)")
    p.add_argument("overrides", nargs="*", metavar="key=value", help="TrainConfig overrides")
    p.set_defaults(run=run)
    return p


def add_train_parser(sub) -> None:
    _add_chunk_parser(sub, "train", "end-to-end training iterations/s of a preset", 3, bench_train)


def _chunk_rate(runner, ts, iterations: int, seeds: int, steps: int) -> dict:
    """Compile, warm up and time one ``iterations``-iteration chunk of ``runner`` (a Trainer or
    SeedGroup) from ``ts``: ``({compile_s, iteration_s, env_steps_per_s of all its seeds},
    the timed chunk's metrics)``."""
    compile_s = runner.compile_chunk(ts, iterations)
    ts, _ = jax.block_until_ready(runner.chunk(ts, iterations))   # warm-up
    start = time.perf_counter()
    _, metrics = jax.block_until_ready(runner.chunk(ts, iterations))
    seconds = time.perf_counter() - start
    return {"compile_s": compile_s, "iteration_s": seconds / iterations,
            "env_steps_per_s": seeds * steps * iterations / seconds}, metrics


def bench_seeds(args) -> dict:
    """Training rate of ``--seeds`` seeds in one vmapped program against one seed, same run."""
    from dhal_jax.config import build_config, parse_overrides
    from dhal_jax.training.seeds import SeedGroup
    from dhal_jax.training.step import Trainer

    overrides = parse_overrides(args.overrides)
    cfg = build_config(args.preset, overrides, devices=1)
    steps = cfg.steps_per_iteration
    trainer = Trainer(cfg)
    one, _ = _chunk_rate(trainer, trainer.init_state(cfg.seed), args.iterations, 1, steps)
    group = SeedGroup(cfg, args.seeds)
    together, _ = _chunk_rate(group, group.init_state(range(args.seeds)), args.iterations, args.seeds, steps)
    return {"benchmark": "seeds", "preset": cfg.preset, "overrides": overrides, "env": cfg.env_name,
            "num_envs": cfg.num_envs, "num_steps": cfg.num_steps, "seeds": args.seeds,
            "iterations": args.iterations, **_platform(), "one_seed": one, "seed_group": together,
            "speedup": together["env_steps_per_s"] / one["env_steps_per_s"]}


def add_seeds_parser(sub) -> None:
    p = sub.add_parser("seeds", help="training env-steps/s of S seeds vmapped together vs one seed")
    p.add_argument("--preset", default="recipe")
    p.add_argument("--seeds", type=int, default=4, help="seeds trained together")
    p.add_argument("--iterations", type=int, default=2, help="iterations per timed chunk")
    p.add_argument("overrides", nargs="*", metavar="key=value", help="TrainConfig overrides")
    p.set_defaults(run=bench_seeds)


def bench_profile(args) -> dict:
    """Device time per named scope of a preset's training chunk (``dhal_jax.profiling``): one
    warm call of ``--iterations`` iterations traced by the profiler, seconds per iteration."""
    from dhal_jax import parallel, profiling
    from dhal_jax.config import build_config, parse_overrides
    from dhal_jax.training.step import Trainer

    overrides = parse_overrides(args.overrides)
    cfg = build_config(args.preset, overrides, devices=parallel.resolve_devices(args.devices))
    with profiling.label_mjx_stages():
        trainer = Trainer(cfg)
        ts = trainer.init_state(cfg.seed)
        compile_s = trainer.compile_chunk(ts, args.iterations)
    ts, _ = jax.block_until_ready(trainer.chunk(ts, args.iterations))       # warm-up
    start = time.perf_counter()
    ts, _ = jax.block_until_ready(trainer.chunk(ts, args.iterations))
    iteration_s = (time.perf_counter() - start) / args.iterations
    times, lines = profiling.traced_kernel_times(trainer.chunk, ts, args.iterations, trace_dir=args.trace_dir)
    result = profiling.breakdown(times, profiling.op_names(trainer.chunk_hlo(args.iterations)), per=args.iterations)
    return {"benchmark": "profile", "preset": cfg.preset, "overrides": overrides,
            "num_envs": cfg.num_envs, "num_steps": cfg.num_steps, "iterations": args.iterations,
            **_platform(), "iteration_s": iteration_s, "compile_s": compile_s,
            "kernel_s_per_iteration": result["total_s"], "trace_lines_s": {k: v / 1e9 for k, v in lines.items()},
            "unlabelled_ops": result["unlabelled_ops"], "trace_dir": args.trace_dir,
            "split": profiling.iteration_split(result["scopes"], result["total_s"]), "scopes": result["scopes"]}


def add_profile_parser(sub) -> None:
    p = _add_chunk_parser(sub, "profile", "device time per named scope of a training chunk", 2, bench_profile)
    p.add_argument("--trace-dir", default=None,
                   help="keep the profiler trace here (default: a temporary directory, removed)")


def _learner_inputs(preset: str, overrides: list, concrete: bool):
    """(train config, learner config, learner state, one minibatch of the preset's size,
    ``obs(n)`` for n samples): abstract shapes for the cost analysis, or random arrays in
    +-0.9 h (inside the action bounds) for timing."""
    from dhal_jax import learner as L
    from dhal_jax.config import build_config, make_env, parse_overrides
    from dhal_jax.training.update import Minibatch

    cfg = build_config(preset, parse_overrides(overrides))
    spec, lcfg = make_env(cfg).obs_spec, cfg.learner
    ls = L.init_learner(jax.random.PRNGKey(0), spec, lcfg)
    m = cfg.steps_per_iteration // lcfg.num_minibatches
    keys = iter(jax.random.split(jax.random.PRNGKey(1), 16))

    def f32(*shape):
        if not concrete:
            return jax.ShapeDtypeStruct(shape, jnp.float32)
        return jax.random.uniform(next(keys), shape, jnp.float32, -0.9, 0.9) * lcfg.action_bound

    obs = lambda n: {"actor": f32(n, spec.history, spec.frame), "critic": f32(n, spec.critic)}
    mode = (jnp.zeros((m,), jnp.int32) if concrete else jax.ShapeDtypeStruct((m,), jnp.int32))
    mb = Minibatch(obs=obs(m), action=f32(m, spec.action), log_prob=f32(m), value=f32(m, lcfg.num_critics),
                   returns=f32(m, lcfg.num_critics), advantage=f32(m), next_dynamics=f32(m, spec.dynamics + spec.contacts),
                   mode=mode, weight=jnp.ones((m,), jnp.float32) if concrete else jax.ShapeDtypeStruct((m,), jnp.float32))
    return cfg, lcfg, ls, mb, obs


def bench_cost(args) -> dict:
    """Learner arithmetic per training iteration of a preset, from XLA's cost analysis of one
    minibatch step (PPO gradient, dynamics gradient, both with the optimiser updates) and of
    one batched ``learner.act``; device-independent counts (compiled for the local backend)."""
    from dhal_jax import learner as L
    from dhal_jax.training.update import dynamics_loss, minibatch_step, ppo_loss

    cfg, lcfg, ls, mb, obs = _learner_inputs(args.preset, args.overrides, concrete=False)
    key = jax.random.PRNGKey(0)
    ppo = cost_analysis(lambda p, b: jax.grad(ppo_loss, has_aux=True)(p, b, lcfg), ls.params, mb)
    dynamics = cost_analysis(lambda p, b, k: jax.grad(dynamics_loss, has_aux=True)(
        p, b.obs["actor"], b.next_dynamics, k, lcfg), ls.params, mb, key)
    step = cost_analysis(lambda s, b, k: minibatch_step((s.params, s.opt_state, s.lr), (b, k), lcfg, None),
                         ls, mb, key)
    act = cost_analysis(lambda p, o, k: L.act(p, o, k, lcfg), ls.params, obs(cfg.num_envs), key)
    steps = lcfg.num_epochs * lcfg.num_minibatches
    return {"benchmark": "cost", "preset": cfg.preset, "num_envs": cfg.num_envs, "num_steps": cfg.num_steps,
            "minibatch": mb.advantage.shape[0], "minibatch_steps": steps, "backend": jax.default_backend(),
            "per_minibatch_step": {"ppo_grad": ppo, "dynamics_grad": dynamics, "step": step},
            "per_iteration": {"update_gflop": steps * step["gflop"], "update_gbytes": steps * step["gbytes"],
                              "act_gflop": cfg.num_steps * act["gflop"]}}


def _minibatch_steps(carry, key, lcfg, mb, repeats: int):
    """``repeats`` learner minibatch steps on the same minibatch, in one scan."""
    from dhal_jax.training.update import minibatch_step

    body = lambda c, k: (minibatch_step(c, (mb, k), lcfg, None)[0], None)
    return jax.lax.scan(body, carry, jax.random.split(key, repeats))[0]


def bench_learner(args) -> dict:
    """Seconds of one learner minibatch step (both gradients and optimiser updates) of a preset
    on random data, timed over ``--repeats`` steps in one scan, for each ``--variant`` (a
    comma-separated list of overrides; the first variant is the baseline of the ratios)."""
    rows = []
    for variant in args.variants or [""]:
        overrides = list(args.overrides) + [v for v in variant.split(",") if v]
        _, lcfg, ls, mb, _ = _learner_inputs(args.preset, overrides, concrete=True)
        steps = functools.partial(_minibatch_steps, lcfg=lcfg, mb=mb, repeats=args.repeats)
        carry = (ls.params, ls.opt_state, ls.lr)
        compiled, compile_s = _compile(steps, carry, jax.random.PRNGKey(2))
        step_s = _timed(compiled, carry, jax.random.PRNGKey(2)) / args.repeats
        rows.append({"variant": variant, "step_s": step_s, "compile_s": compile_s,
                     "update_s_per_iteration": step_s * lcfg.num_epochs * lcfg.num_minibatches})
    for row in rows:
        row["vs_baseline"] = rows[0]["step_s"] / row["step_s"]
    return {"benchmark": "learner", "preset": args.preset, "overrides": list(args.overrides),
            "minibatch": int(mb.advantage.shape[0]), "repeats": args.repeats,
            **_platform(), "variants": rows}


def add_learner_parser(sub) -> None:
    p = sub.add_parser("learner", help="seconds per learner minibatch step, per variant")
    p.add_argument("--preset", default="paper")
    p.add_argument("--repeats", type=int, default=10, help="minibatch steps per timed scan")
    p.add_argument("--variant", dest="variants", action="append", default=None,
                   help="comma-separated overrides of one variant (repeatable; '' = as configured)")
    p.add_argument("overrides", nargs="*", metavar="key=value", help="TrainConfig overrides of every variant")
    p.set_defaults(run=bench_learner)


def add_cost_parser(sub) -> None:
    p = sub.add_parser("cost", help="learner FLOPs and bytes per iteration (XLA cost analysis)")
    p.add_argument("--preset", default="paper")
    p.add_argument("overrides", nargs="*", metavar="key=value", help="TrainConfig overrides")
    p.set_defaults(run=bench_cost)


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(prog="python -m dhal_jax.bench", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="benchmark", required=True)
    add_env_parser(sub)
    add_train_parser(sub)
    add_cost_parser(sub)
    add_learner_parser(sub)
    add_profile_parser(sub)
    add_seeds_parser(sub)
    return parser


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    # XLA flags (before parsing: a backend may start there); every compile timed is a real one
    configure_process(compilation_cache=False, profiling=argv[:1] == ["profile"])
    try:
        args = build_parser().parse_args(argv)
        check(getattr(args, "iterations", 1) >= 1 and getattr(args, "repeats", 1) >= 1
              and getattr(args, "seeds", 1) >= 1, "--iterations, --repeats and --seeds must be >= 1")
        check(all(v >= 1 for v in getattr(args, "envs", [1])) and getattr(args, "steps", 1) >= 1,
              "--envs and --steps must be >= 1")
        result = args.run(args)
    except ConfigError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())

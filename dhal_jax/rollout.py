"""Jitted deterministic rollouts of a policy in the skateboard world, recording every step.

``run_rollout(env, params, cfg, key, num_envs, num_steps)`` resets ``num_envs`` envs, then
runs ``num_steps`` control steps of the deployment policy (argmax mode, Beta mean; paper
Sec. IV) inside one ``jit`` (``lax.scan`` over steps, ``vmap`` over envs) and returns numpy
arrays with leading axes ``(num_envs, num_steps)``. Record ``t`` belongs to the transition
from state ``t`` to ``t + 1``:

- decision at state t: ``command``, ``mode``, ``mode_probs``, ``latent``, ``action``,
  ``predicted_dynamics`` (the selected mode's decoder on its encoder mean: next clean frame
  33 + free-foot contact probabilities 3, paper Eqs. 6-7; NaN where a baseline has no such
  prediction, ``DHALNetwork.predicted_dynamics``), ``hidden`` (actor's last hidden
  layer, the t-SNE input of Fig. 10); with ``record_history``, also ``history`` (the actor's
  observation window, (history, frame) per step: the automaton's input);
- outcome, state t + 1: ``actual_dynamics`` (``obs["dynamics"]``, before any auto-reset),
  ``reward`` (glide, push, sim2real), ``reward_terms`` (every weighted term, in
  ``REWARD_TERMS`` order), ``done``, ``truncation``, ``failure_causes`` (0/1 in
  ``FAILURE_METRICS`` order), ``phase`` and the glide/push
  indicators, and the SimFrame-like pose: ``qpos``, ``base_pos``, ``base_quat``,
  ``base_linvel_body``, ``base_linvel`` (world frame), ``base_angvel`` (body frame, the
  gyro), ``deck_pos``, ``deck_quat``, ``q``, ``qd``, ``tau``, contacts
  ``foot_board_contact``, ``foot_ground_contact``, ``wheel_contact``, ``touching_contacts``
  (the env's metric);
- ``time``: (t + 1) x control_dt.

``run_episodes`` runs more envs than one rollout should hold in batches of at most
``max_batch`` (default ``CPU_MAX_BATCH`` on the CPU backend: jaxlib 0.10.2's XLA:CPU never
returns from this program at >= ~64 envs, 32 and 48 run) with keys folded from ``key``.

Where an episode ended (``done``) the pose and contact fields are those of the fresh episode
the env auto-reset to (the world keeps only reward/done/metrics/dynamics of the ended step).
``initial`` holds the reset state's ``base_pos``, ``qpos`` and SimFrame ``sim`` (leading axis
``num_envs``).

``push_override`` (a ``PushOverride``, for experiments such as
``dhal_jax.experiments.push_probe``) replaces chosen action components by fixed values in
every push-phase step (push indicator > 0.5 at state t); ``action`` records what was applied.
"""

import functools
from typing import Callable, NamedTuple, Optional

import jax
import jax.numpy as jnp
import numpy as np

from dhal_jax import learner as learner_lib
from dhal_jax.config_utils import fields_dict
from dhal_jax.envs import make
from dhal_jax.envs.batching import vmap_envs
from dhal_jax.envs.math import quat_rotate_inverse
from dhal_jax.envs.rewards import TERM_WEIGHTS
from dhal_jax.envs.termination import CAUSES
from dhal_jax.models.networks import DHALNetwork


#: Order of the last axis of ``reward_terms``.
REWARD_TERMS = tuple(TERM_WEIGHTS)
#: Order of the last axis of ``failure_causes``: the termination causes, then a physics fault
#: (a non-finite or blown-up state, ``envs.skateboard``).
FAILURE_METRICS = tuple(f"termination/{c}" for c in CAUSES) + ("physics_fault",)


class PushOverride(NamedTuple):
    """Action components (``mask``, 12 bools) set to ``value`` (12 floats) in push phases."""

    mask: tuple
    value: tuple


def apply_push_override(action, push_indicator, override: Optional[PushOverride]):
    """``action`` (N, A) with the override's components replaced where ``push_indicator`` > 0.5."""
    if override is None:
        return action
    mask = jnp.asarray(override.mask, bool) & (push_indicator > 0.5)[:, None]
    return jnp.where(mask, jnp.asarray(override.value, action.dtype), action)


@functools.lru_cache(maxsize=8)
def cached_env(name: str, config):
    """``envs.make(name, **fields of config)``, one object per (name, config): shared compiles."""
    return make(name, **fields_dict(config))


def policy_extras(params, cfg, obs, mode) -> dict:
    """Selected mode's predicted next clean frame + contact probabilities, and actor hidden."""
    net = learner_lib.network(params, cfg)
    variables = {"params": params.network}
    history = obs["actor"]
    onehot = jax.nn.one_hot(mode, cfg.num_modes)
    frame, contact = net.apply(variables, history, onehot, method=DHALNetwork.predicted_dynamics)
    predicted = jnp.concatenate([frame, jax.nn.sigmoid(contact)], axis=-1)
    _, state = net.apply(variables, history, obs["critic"], onehot, method=DHALNetwork.policy,
                         capture_intermediates=True, mutable=["intermediates"])
    last = f"Dense_{len(cfg.actor_hidden) - 1}"
    hidden = jax.nn.elu(state["intermediates"]["actor"]["MLP_0"][last]["__call__"][0])
    return {"predicted_dynamics": predicted, "hidden": hidden}


def _record(state, nxt, action, info, extras, t, dt) -> dict:
    sim, contacts = nxt.info["sim"], nxt.info["contacts"]
    rec = {
        "time": jnp.full(nxt.done.shape, (t + 1).astype(jnp.float32) * dt),
        "qpos": nxt.pipeline_state.qpos,
        "base_pos": sim.base_pos, "base_quat": sim.base_quat,
        "base_linvel_body": jax.vmap(quat_rotate_inverse)(sim.base_quat, sim.base_linvel),
        "base_linvel": sim.base_linvel, "base_angvel": sim.base_angvel,
        "deck_pos": sim.deck_pos, "deck_quat": sim.deck_quat,
        "q": sim.q, "qd": sim.qd, "tau": sim.tau,
        "command": state.info["command"],
        "phase": nxt.metrics["phase"], "glide_indicator": nxt.metrics["glide_indicator"],
        "push_indicator": nxt.metrics["push_indicator"],
        "mode": info["mode"], "mode_probs": info["mode_probs"], "latent": info["latent"],
        "action": action, "actual_dynamics": nxt.obs["dynamics"],
        "foot_board_contact": contacts.on_board, "foot_ground_contact": contacts.ground,
        "wheel_contact": contacts.wheels,
        "reward": jnp.stack([nxt.reward[g] for g in learner_lib.REWARD_GROUPS], axis=-1),
        "reward_terms": jnp.stack([nxt.metrics[k] for k in REWARD_TERMS], axis=-1),
        "done": nxt.done, "truncation": nxt.info["truncation"],
        "failure_causes": jnp.stack([nxt.metrics[k] for k in FAILURE_METRICS], axis=-1),
        "touching_contacts": nxt.metrics["touching_contacts"],
    }
    rec.update(extras)
    return rec


def _scan_step(env, cfg, override, record_history, params, carry, t):
    state, key = carry
    obs = {"actor": state.obs["actor"], "critic": state.obs["critic"]}
    action, info = learner_lib.act(params, obs, key, cfg, deterministic=True)
    action = apply_push_override(action, state.info["phase"].push, override)
    extras = policy_extras(params, cfg, obs, info["mode"])
    if record_history:
        extras["history"] = obs["actor"]
    nxt = vmap_envs(env.step, state, action)
    rec = _record(state, nxt, action, info, extras, t, env.config.control_dt)
    return (nxt, key), rec


def _rollout(env, cfg, num_envs, num_steps, override, record_history, params, key):
    state = vmap_envs(env.reset, jax.random.split(key, num_envs))
    initial = {"base_pos": state.info["sim"].base_pos, "qpos": state.pipeline_state.qpos,
               "sim": state.info["sim"]}
    step = functools.partial(_scan_step, env, cfg, override, record_history, params)
    _, recs = jax.lax.scan(step, (state, key), jnp.arange(num_steps))
    recs = jax.tree.map(lambda x: jnp.swapaxes(x, 0, 1), recs)   # (N, T, ...)
    return initial, recs


@functools.lru_cache(maxsize=16)
def compiled_rollout(env, cfg, num_envs: int, num_steps: int, override: Optional[PushOverride] = None,
                     record_history: bool = False):
    """The jitted ``(params, key) -> (initial, records)`` for one env/learner/size (cached)."""
    return jax.jit(functools.partial(_rollout, env, cfg, num_envs, num_steps, override, record_history))


def run_rollout(env, params, cfg, key, num_envs: int = 1, num_steps: int | None = None,
                push_override: Optional[PushOverride] = None, record_history: bool = False):
    """Deterministic rollout (module docstring); returns ``(initial, records)`` of numpy arrays."""
    if num_steps is None:
        num_steps = env.config.episode_steps
    if num_envs < 1 or num_steps < 1:
        raise ValueError(f"need num_envs >= 1 and num_steps >= 1, got {num_envs}, {num_steps}")
    if params.obs_spec != env.obs_spec:
        raise ValueError(f"policy was built for {params.obs_spec}, the env has {env.obs_spec}")
    # Same avals and uncommitted placement for fresh and restored parameters: one compile.
    params = jax.tree.map(lambda x: jnp.asarray(np.asarray(x, np.float32)), params)
    key = jnp.asarray(np.asarray(key))
    fn = compiled_rollout(env, cfg, int(num_envs), int(num_steps), push_override, bool(record_history))
    return jax.device_get(fn(params, key))


#: Largest rollout batch on the CPU backend (module docstring).
CPU_MAX_BATCH = 32


def run_episodes(env, params, cfg, key, num_envs: int, num_steps: int | None = None, max_batch=None,
                 push_override: Optional[PushOverride] = None, record_history: bool = False,
                 progress: Optional[Callable[[int, int], None]] = None):
    """``run_rollout`` of ``num_envs`` envs in batches of at most ``max_batch`` (default: all at
    once on accelerators, ``CPU_MAX_BATCH`` on CPU); one batch uses ``key`` itself, batch ``i``
    of several ``fold_in(key, i)``. ``progress(done, num_envs)`` is called after each batch of
    several. Returns the concatenated ``(initial, records)``."""
    if max_batch is None:
        max_batch = CPU_MAX_BATCH if jax.default_backend() == "cpu" else num_envs
    if num_envs <= max_batch:
        return run_rollout(env, params, cfg, key, num_envs, num_steps, push_override, record_history)
    batches = -(-num_envs // max_batch)
    size = -(-num_envs // batches)            # equal batches: one compiled size
    parts = []
    for i in range(batches):
        parts.append(run_rollout(env, params, cfg, jax.random.fold_in(key, i), size, num_steps,
                                 push_override, record_history))
        if progress is not None:
            progress(min((i + 1) * size, num_envs), num_envs)
    return jax.tree.map(lambda *xs: np.concatenate(xs, axis=0)[:num_envs], *parts)


def episode(records: dict, index: int = 0) -> dict:
    """Env ``index`` of a rollout: arrays with leading axis T (``io.record.ROLLOUT_FIELDS``...)."""
    return {k: np.asarray(v[index]) for k, v in records.items()}

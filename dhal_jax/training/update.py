"""The DHAL update: PPO + dynamics losses on one rollout (paper Sec. IV, app. A and C).

``ls, metrics = update(ls, batch, key, cfg, axis_name=None)`` runs ``num_epochs`` x
``num_minibatches`` steps on a ``Transition`` (GAE per reward group, ``ppo.gae``).

Gradient routing (appendix C): two losses, two optimisers over overlapping parameter groups.
- PPO loss (surrogate + clipped value losses - entropy, eq. 19; ``ppo.losses``) -> actor,
  critics, encoders; Adam with the adaptive learning rate ``ls.lr`` (rsl_rl style, set per
  minibatch from the KL).
- Dynamics loss (MSE + 0.8 BCE + beta KL + c H(p), eqs. 8-9) -> selector, encoders, decoders;
  Adam with the fixed ``cfg.dynamics_lr``.
Both gradients are taken at the same parameters in every minibatch, each clipped to
``max_grad_norm``, and the encoders receive the sum of both updates. The actor reads the
mode one-hot under stop_gradient, so the PPO loss never reaches the selector.

Baselines (Sec. V-C, ``learner`` module docstring): for DreamWaQ the dynamics optimiser
trains the estimator on its own loss (``estimator_loss``; the actor reads the estimate
detached, so PPO trains actor and critics only); the history actor has no dynamics loss.
With ``curiosity_coef > 0`` the rollout's rewards of ``models.curiosity.CURIOSITY_GROUP``
get coef x the normalised RND novelty of each next clean frame before the GAE
(``add_curiosity``; the rollout's reward metrics stay the env's), and a third Adam at
``dynamics_lr`` trains the RND predictor on the same minibatches (``curiosity_loss``).

Physics faults: a step whose physics faulted (``Transition.weight`` 0) is in no loss. Every
mean over samples (surrogate, value losses, entropy, KL, clip fraction, the advantage
statistics, the dynamics terms, mode usage) is weighted, and the weights are normalised over
all devices (``ppo.losses.normalise_weights``), so the pmean-ed gradients are those of the
whole batch without the faulty samples.
"""

from typing import Optional

import jax
import jax.numpy as jnp
import optax
from flax import struct

from dhal_jax.envs.rewards import GROUPS as REWARD_GROUPS
from dhal_jax.learner import (CURIOSITY_GROUPS, LearnerConfig, LearnerState, Params, apply_network, dynamics_groups,
                              dynamics_tx, param_groups, ppo_groups, ppo_tx)
from dhal_jax.models import curiosity
from dhal_jax.models.automaton import greedy_mode, mode_entropy, sample_mode, select_mode
from dhal_jax.models.estimator import estimator_terms
from dhal_jax.models.vae import gaussian_kl, reconstruction_terms, reparameterise
from dhal_jax.ppo import losses
from dhal_jax.ppo.gae import gae


@struct.dataclass
class Transition:
    """A rollout, leading dims (T, N) (``last_value``: (N, 3)).

    obs: {"actor": (T, N, H, F), "critic": (T, N, C)}; action: what the policy sampled
    (``info["raw_action"]`` of ``act``: equal to the env action for Beta, the unclipped sample
    for Gaussian); log_prob: (T, N); value, reward, bootstrap_value: (T, N, 3); done,
    truncation: (T, N); next_dynamics: (T, N, dynamics + contacts).
    mode (optional): (T, N) int, ``info["mode"]`` of ``act``; the actor latent in the update
    uses it (as at rollout); when None the update uses the automaton's argmax mode.
    weight (optional): (T, N), 0 for a step whose physics faulted (``metrics["physics_fault"]``
    of the env), else 1; None: all 1. A weight-0 step is in no loss, no advantage statistic
    and no metric (``prepare_samples``); only its ``value`` (the critic at the state the fault
    started from) is read, by the GAE of the steps before it (``ppo.gae``).
    """

    obs: dict
    action: jax.Array
    log_prob: jax.Array
    value: jax.Array
    reward: jax.Array
    done: jax.Array
    truncation: jax.Array
    next_dynamics: jax.Array
    bootstrap_value: jax.Array
    last_value: jax.Array
    mode: Optional[jax.Array] = None
    weight: Optional[jax.Array] = None


def merge_rewards(reward: jax.Array, cfg: LearnerConfig) -> jax.Array:
    """(..., 3) reward groups -> (..., G) as the critics see them."""
    if cfg.critic == "multi":
        return reward
    weights = jnp.ones(3) if cfg.critic == "single" else jnp.asarray(cfg.advantage_weights)
    return jnp.sum(reward * weights.astype(reward.dtype), axis=-1, keepdims=True)


def advantage_weights(cfg: LearnerConfig) -> tuple:
    return tuple(cfg.advantage_weights) if cfg.critic == "multi" else (1.0,)


@struct.dataclass
class Minibatch:
    """Flat samples for the losses (leading dim M)."""

    obs: dict
    action: jax.Array
    log_prob: jax.Array
    value: jax.Array        # (M, G) rollout values
    returns: jax.Array      # (M, G)
    advantage: jax.Array    # (M,) normalised, weighted
    next_dynamics: jax.Array
    mode: jax.Array         # (M,) int
    weight: jax.Array       # (M,) 0 (a physics fault: out of every loss) or 1


def ppo_loss(params: Params, mb: Minibatch, cfg: LearnerConfig, axis_name: Optional[str] = None):
    """Surrogate + value_coef x sum of clipped value losses - entropy_coef x entropy (eq. 19),
    each a mean over the samples weighted by ``mb.weight`` (over all devices of ``axis_name``)."""
    history, critic = mb.obs["actor"], mb.obs["critic"]
    w = losses.normalise_weights(mb.weight, axis_name)
    onehot = jax.nn.one_hot(mb.mode, cfg.num_modes)
    dist = apply_network(params, cfg, "policy", history, critic, onehot)
    log_prob = dist.log_prob(mb.action)
    surrogate, clip_fraction = losses.clipped_surrogate(log_prob, mb.log_prob, mb.advantage, cfg.clip_param, w)
    value_losses = losses.clipped_value_loss(apply_network(params, cfg, "value", critic), mb.value, mb.returns,
                                             cfg.clip_param, w)
    entropy = losses.weighted_mean(dist.entropy(), w)
    loss = surrogate + cfg.value_coef * jnp.sum(value_losses) - cfg.entropy_coef * entropy
    metrics = {"policy_loss": surrogate, "entropy": entropy, "clip_fraction": clip_fraction,
               "approx_kl": losses.approx_kl(log_prob, mb.log_prob, w)}
    for name, v in zip(cfg.critic_names, value_losses):
        metrics[f"value_loss/{name}"] = v
    return loss, metrics


def dynamics_loss(params: Params, history: jax.Array, target: jax.Array, key: jax.Array, cfg: LearnerConfig,
                  weight: Optional[jax.Array] = None, axis_name: Optional[str] = None,
                  mode_balance: Optional[jax.Array] = None):
    """L_DHA = MSE + contact_coef BCE + vae_beta KL + mode_entropy_coef H(p) (eqs. 8-9), means
    over the samples weighted by ``weight`` (leading shape of ``history``; None: plain means).

    The mode is a straight-through categorical sample gating every mode's decoder output
    (eq. 7; each mode decodes a sample of its own latent) and KL, so the automaton learns
    which mode's VAE predicts the next clean frame best. ``mode_balance_coef`` (off in the
    paper) adds log K - H(batch-mean p), which keeps every mode in use; ``mode_balance``, when
    given, replaces that coefficient (``update`` passes 0 before ``mode_balance_start``).
    """
    mode_key, z_key = jax.random.split(key)
    logits = apply_network(params, cfg, "mode_logits", history)
    onehot = sample_mode(logits, mode_key, cfg.gumbel_tau)
    mu, logvar = apply_network(params, cfg, "encode", history)
    frame_k, contact_k = apply_network(params, cfg, "decode", reparameterise(z_key, mu, logvar))
    mse, bce = reconstruction_terms(select_mode(onehot, frame_k), select_mode(onehot, contact_k),
                                    target, params.obs_spec.dynamics)
    kl = select_mode(onehot, gaussian_kl(mu, logvar)[..., None])[..., 0]
    entropy = mode_entropy(logits)
    w = None if weight is None else losses.normalise_weights(weight, axis_name)
    mse, bce, kl, entropy = (losses.weighted_mean(x, w) for x in (mse, bce, kl, entropy))
    loss = mse + cfg.contact_coef * bce + cfg.vae_beta * kl + cfg.mode_entropy_coef * entropy
    if cfg.mode_balance_coef:
        coef = cfg.mode_balance_coef if mode_balance is None else mode_balance
        loss = loss + coef * mode_imbalance(logits, w)
    usage = losses.weighted_mean(greedy_mode(logits), w, axis=tuple(range(logits.ndim - 1)))
    metrics = {"dynamics/mse": mse, "dynamics/bce": bce, "dynamics/kl": kl, "mode_entropy": entropy}
    for i in range(cfg.num_modes):
        metrics[f"mode_usage/{i}"] = usage[i]
    return loss, metrics


def estimator_loss(params: Params, history: jax.Array, critic: jax.Array, target: jax.Array, key: jax.Array,
                   cfg: LearnerConfig, weight: Optional[jax.Array] = None, axis_name: Optional[str] = None):
    """DreamWaQ's CENet loss (Nahrendra et al. 2023): MSE(v_hat, v) + MSE of the next clean
    frame decoded from (v_hat, z ~ q) + vae_beta KL, weighted means as in ``dynamics_loss``;
    v is the base velocity in the critic observation (``ObsSpec.velocity_start``)."""
    spec = params.obs_spec
    v_hat, mu, logvar = apply_network(params, cfg, "estimate", history)
    frame = apply_network(params, cfg, "reconstruct", v_hat, reparameterise(key, mu, logvar))
    velocity = critic[..., spec.velocity_start:spec.velocity_start + spec.velocity_size]
    terms = estimator_terms(v_hat, velocity, frame, target[..., :spec.dynamics], mu, logvar)
    w = None if weight is None else losses.normalise_weights(weight, axis_name)
    velocity_mse, recon_mse, kl = (losses.weighted_mean(x, w) for x in terms)
    metrics = {"estimator/velocity_mse": velocity_mse, "estimator/recon_mse": recon_mse, "estimator/kl": kl}
    return velocity_mse + recon_mse + cfg.vae_beta * kl, metrics


def model_loss(params: Params, mb: "Minibatch", key: jax.Array, cfg: LearnerConfig, axis_name: Optional[str],
               mode_balance: Optional[jax.Array] = None):
    """The dynamics optimiser's loss: DreamWaQ's ``estimator_loss`` or the automaton's ``dynamics_loss``."""
    if cfg.actor_input == "dreamwaq":
        return estimator_loss(params, mb.obs["actor"], mb.obs["critic"], mb.next_dynamics, key, cfg, mb.weight,
                              axis_name)
    return dynamics_loss(params, mb.obs["actor"], mb.next_dynamics, key, cfg, mb.weight, axis_name, mode_balance)


def curiosity_loss(params: Params, mb: "Minibatch", cfg: LearnerConfig, axis_name: Optional[str] = None):
    """RND predictor loss: the weighted mean novelty of the minibatch's next clean frames."""
    frames = mb.next_dynamics[..., :params.obs_spec.dynamics]
    loss = losses.weighted_mean(apply_network(params, cfg, "novelty", frames),
                                losses.normalise_weights(mb.weight, axis_name))
    return loss, {"curiosity/predictor_loss": loss}


def add_curiosity(params: Params, moments: curiosity.RewardMoments, batch: "Transition", cfg: LearnerConfig,
                  axis_name: Optional[str] = None):
    """``batch`` with curiosity_coef x the RND intrinsic reward of each next clean frame added
    to the ``CURIOSITY_GROUP`` rewards, the novelty moments updated with this rollout first
    (weight-0 steps left out), and the means of novelty and added reward."""
    weight = jnp.ones(batch.done.shape, jnp.float32) if batch.weight is None else batch.weight
    frames = batch.next_dynamics[..., :params.obs_spec.dynamics]
    novelty = jnp.where(weight > 0, apply_network(params, cfg, "novelty", frames), 0.0)
    moments = curiosity.update_moments(moments, novelty, weight, axis_name)
    bonus = cfg.curiosity_coef * curiosity.intrinsic_reward(novelty, moments)
    w = losses.normalise_weights(weight, axis_name)
    metrics = losses.pmean({"curiosity/novelty": losses.weighted_mean(novelty, w),
                            "curiosity/reward": losses.weighted_mean(bonus, w)}, axis_name)
    reward = batch.reward.at[..., REWARD_GROUPS.index(curiosity.CURIOSITY_GROUP)].add(bonus)
    return batch.replace(reward=reward), moments, metrics


def mode_imbalance(logits: jax.Array, weight: Optional[jax.Array] = None) -> jax.Array:
    """log K - H(mean p over the batch): 0 when the modes are used equally on average
    (``weight``: normalised per-sample weights of that mean, ``ppo.losses``)."""
    mean_p = losses.weighted_mean(jax.nn.softmax(logits, axis=-1), weight, axis=tuple(range(logits.ndim - 1)))
    return jnp.log(logits.shape[-1]) + jnp.sum(mean_p * jnp.log(mean_p + 1e-12))


def _apply_updates(network_params: dict, updates: dict) -> dict:
    out = dict(network_params)
    for k, u in updates.items():
        out[k] = optax.apply_updates(out[k], u)
    return out


def minibatch_step(carry, mb_and_key, cfg: LearnerConfig, axis_name: Optional[str],
                   mode_balance: Optional[jax.Array] = None):
    """One step of each optimiser in use (PPO, dynamics, curiosity), every gradient taken at
    the same parameters (module docstring); ``mode_balance`` as in ``dynamics_loss``."""
    params, opt_state, lr = carry
    mb, key = mb_and_key
    with jax.named_scope("ppo_grad"):
        ppo_grads, metrics = jax.grad(ppo_loss, has_aux=True)(params, mb, cfg, axis_name)
    grads = {"ppo": ppo_grads}
    if "dynamics" in opt_state:
        with jax.named_scope("dynamics_grad"):
            grads["dynamics"], dyn_metrics = jax.grad(model_loss, has_aux=True)(params, mb, key, cfg, axis_name,
                                                                             mode_balance)
        metrics = {**metrics, **dyn_metrics}
    if "curiosity" in opt_state:
        with jax.named_scope("curiosity_grad"):
            grads["curiosity"], rnd_metrics = jax.grad(curiosity_loss, has_aux=True)(params, mb, cfg, axis_name)
        metrics = {**metrics, **rnd_metrics}
    groups = {"ppo": ppo_groups(cfg), "dynamics": dynamics_groups(cfg), "curiosity": CURIOSITY_GROUPS}
    grads = {k: losses.pmean(param_groups(g.network, groups[k]), axis_name) for k, g in grads.items()}
    metrics = losses.pmean(metrics, axis_name)
    with jax.named_scope("optimizer"):
        if cfg.lr_schedule == "adaptive":
            lr = losses.adaptive_lr(lr, metrics["approx_kl"], cfg.desired_kl, cfg.lr_factor, cfg.lr_min,
                                    cfg.lr_max)
        ppo_updates, ppo_state = ppo_tx(cfg).update(grads["ppo"], opt_state["ppo"])
        network_params = _apply_updates(params.network, jax.tree.map(lambda u: -lr * u, ppo_updates))
        new_state = {"ppo": ppo_state}
        for name in ("dynamics", "curiosity"):
            if name in grads:
                updates, new_state[name] = dynamics_tx(cfg).update(grads[name], opt_state[name])
                network_params = _apply_updates(network_params, updates)
    params = params.replace(network=network_params)
    metrics["lr"] = lr
    return (params, new_state, lr), metrics


def _flatten(x: jax.Array) -> jax.Array:
    return x.reshape((-1,) + x.shape[2:])


def _zero_where_masked(tree, valid: jax.Array):
    """Leaves of ``tree`` (leading dims those of ``valid``) set to 0 where ``valid`` is False."""
    def zero(x):
        keep = valid.reshape(valid.shape + (1,) * (x.ndim - valid.ndim))
        return jnp.where(keep, x, jnp.zeros_like(x))
    return jax.tree.map(zero, tree)


def prepare_samples(params: Params, batch: Transition, cfg: LearnerConfig, axis_name: Optional[str] = None):
    """GAE per group, normalised and weighted advantages, flattened to M = T x N samples.

    Weight-0 steps (``Transition.weight``) are left out of the GAE (``ppo.gae``) and the
    advantage statistics, and their samples are zeroed: whatever they held (even NaN) reaches
    no network, loss or gradient.
    """
    g = cfg.num_critics
    weight = jnp.ones(batch.done.shape, jnp.float32) if batch.weight is None else batch.weight
    valid = weight > 0
    with jax.named_scope("gae"):
        adv, returns = gae(merge_rewards(batch.reward, cfg), batch.value[..., :g], batch.done, batch.truncation,
                           batch.bootstrap_value[..., :g], batch.last_value[..., :g], cfg.gamma, cfg.lam, weight)
    adv = losses.normalise_advantages(adv, cfg.adv_eps, axis_name, weight)
    obs = _zero_where_masked(batch.obs, valid)
    if batch.mode is None:
        mode = jnp.argmax(apply_network(params, cfg, "mode_logits", obs["actor"]), axis=-1)
    else:
        mode = batch.mode
    samples = Minibatch(
        obs=obs, action=batch.action, log_prob=batch.log_prob, value=batch.value[..., :g],
        returns=returns, advantage=losses.combine_advantages(adv, advantage_weights(cfg)),
        next_dynamics=batch.next_dynamics, mode=mode.astype(jnp.int32), weight=weight)
    return jax.tree.map(_flatten, _zero_where_masked(samples, valid))


def update(ls: LearnerState, batch: Transition, key: jax.Array, cfg: LearnerConfig,
           axis_name: Optional[str] = None):
    """num_epochs x num_minibatches PPO + dynamics steps on one rollout; returns (ls, metrics).

    Pure and jit-able (lax.scan over epochs and minibatches, shuffled from ``key``). Metrics
    are means over all minibatch steps, except ``lr`` (the final learning rate) and the
    rollout's ``curiosity/novelty`` and ``curiosity/reward`` (``add_curiosity``). The mode-balance
    term is on from update ``mode_balance_start`` (``ls.step`` counts the updates done).
    """
    moments, curiosity_metrics = ls.curiosity, {}
    if cfg.curiosity_coef:
        with jax.named_scope("curiosity"):
            batch, moments, curiosity_metrics = add_curiosity(ls.params, moments, batch, cfg, axis_name)
    with jax.named_scope("prepare_samples"):
        samples = prepare_samples(ls.params, batch, cfg, axis_name)
    m = samples.action.shape[0]
    if m % cfg.num_minibatches:
        raise ValueError(f"batch size {m} (T x N) is not divisible by num_minibatches {cfg.num_minibatches}")
    size = m // cfg.num_minibatches
    mode_balance = jnp.where(ls.step >= cfg.mode_balance_start, cfg.mode_balance_coef, 0.0)

    def epoch(carry, epoch_key):
        perm_key, step_key = jax.random.split(epoch_key)
        perm = jax.random.permutation(perm_key, m)
        mbs = jax.tree.map(lambda x: x[perm].reshape((cfg.num_minibatches, size) + x.shape[1:]), samples)
        keys = jax.random.split(step_key, cfg.num_minibatches)
        return jax.lax.scan(lambda c, x: minibatch_step(c, x, cfg, axis_name, mode_balance), carry, (mbs, keys))

    carry = (ls.params, ls.opt_state, ls.lr)
    (params, opt_state, lr), metrics = jax.lax.scan(epoch, carry, jax.random.split(key, cfg.num_epochs))
    metrics = jax.tree.map(jnp.mean, metrics)
    metrics["lr"] = lr
    if cfg.mode_balance_coef:
        metrics["mode_balance_coef"] = mode_balance
    return LearnerState(params, opt_state, lr, ls.step + 1, moments), {**metrics, **curiosity_metrics}


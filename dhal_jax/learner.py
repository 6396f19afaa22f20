"""The DHAL learner: config, parameters, state and acting (paper Sec. IV, app. A).

API (docs/architecture.md, "Learner interface"):
    ls = init_learner(key, obs_spec, cfg)
    action, info = act(ls.params, obs, key, cfg, deterministic=False)
    v = values(ls.params, critic_obs, cfg)
    ls, metrics = training.update.update(ls, batch, key, cfg, axis_name=None)

The networks (Fig. 3: automaton, beta-VAEs, actor, critics) are ``models.networks.DHALNetwork``;
``apply_network`` runs one of its methods on ``Params``. The optimisers of the update
(appendix C) are built here, ``ppo_tx`` over ``ppo_groups(cfg)`` and ``dynamics_tx`` over
``dynamics_groups(cfg)`` (and over ``CURIOSITY_GROUPS`` with curiosity), so that
``init_learner`` returns their states with the parameters.

Single-critic variants (Fig. 5): ``critic="single"`` learns one value of the plain sum of the
three reward groups (wo-transfer), ``"single_transfer"`` of 0.35 glide + 0.4 push + 0.25
sim2real (appendix "Single-Critic Reward" table). ``values`` then returns that value in
column 0 and zeros in columns 1-2, so the rollout's (T, N, 3) shapes stay the same.

Sec. V-C baselines, both with proprioception only and the project's multi critics (the
paper names no other critic setting for them): ``actor_input="dreamwaq"`` (DreamWaQ, ref.
10161144: no automaton; the ``estimator``, trained by the dynamics optimiser, feeds the
actor v_hat and z) and ``actor_input="history"`` (PPO-curiosity: the actor reads the
history) with ``curiosity_coef > 0`` (RND curiosity reward, ``models.curiosity``; its
running novelty moments are ``LearnerState.curiosity``). Without an automaton
``num_modes`` is not used: there is one mode.
"""

import dataclasses
import functools
from typing import Optional

import jax
import jax.numpy as jnp
import optax
from flax import struct

from dhal_jax.config_utils import check, replace_checked
from dhal_jax.envs.rewards import GROUPS as REWARD_GROUPS
from dhal_jax.envs.types import ObsSpec
from dhal_jax.models.automaton import greedy_mode, sample_mode
from dhal_jax.models.curiosity import RewardMoments, init_moments
from dhal_jax.models.networks import DHALNetwork
from dhal_jax.models.vae import conv_output_length

POLICIES = ("beta", "gaussian")
CRITICS = ("multi", "single", "single_transfer")
ACTOR_INPUTS = ("dhal", "privileged", "dreamwaq", "history")
#: Actor inputs whose learner has the automaton and the per-mode beta-VAEs.
AUTOMATON_INPUTS = ("dhal", "privileged")
LR_SCHEDULES = ("adaptive", "fixed")
#: Compute dtypes of the networks (``compute_dtype``): float32, or bfloat16 mixed precision.
COMPUTE_DTYPES = ("float32", "bfloat16")
#: Encoder convolutions (``encoder_conv``): one matmul over stacked windows, or flax's nn.Conv.
ENCODER_CONVS = ("matmul", "xla")
#: Parameter groups of the curiosity optimiser (the RND target stays as initialised).
CURIOSITY_GROUPS = ("rnd_predictor",)


@dataclasses.dataclass(frozen=True)
class LearnerConfig:
    # --- automaton and beta-VAEs (Sec. IV-A, appendix table) ---
    num_modes: int = 3                      # K; 1 = single-dynamics baseline (Fig. 7)
    selector_hidden: tuple = (256, 64, 32)
    gumbel_tau: Optional[float] = None      # None: straight-through categorical; else Gumbel-softmax
    latent_dim: int = 20
    encoder_frame_features: int = 30
    encoder_channels: tuple = (20, 10)
    encoder_kernels: tuple = (6, 4)
    encoder_strides: tuple = (2, 2)
    encoder_hidden: int = 64
    decoder_hidden: tuple = (64, 128, 256)
    vae_linear: bool = False                # True: no ELU in the VAEs (hybrid-system check only)
    vae_beta: float = 1e-2                  # paper table; reference code 0.9
    contact_coef: float = 0.8
    mode_entropy_coef: float = 0.01         # H(p) is minimised
    dynamics_lr: float = 1e-3
    mode_balance_coef: float = 0.0          # not in the paper: + coef x (log K - H(batch-mean p))
    mode_balance_start: int = 0             # iteration (learner update) from which mode_balance_coef applies
    # --- actor and critics ---
    actor_hidden: tuple = (512, 256, 128)
    critic_hidden: tuple = (512, 256, 128)
    policy: str = "beta"                    # "gaussian": the biased baseline (Ours-wo-Beta)
    action_bound: float = 3.0               # h: actions in [-h, h]
    init_log_std: float = 0.0               # Gaussian only
    critic: str = "multi"                   # "single" (wo-transfer), "single_transfer"
    actor_input: str = "dhal"               # "privileged": PPO-oracle-beta; "dreamwaq"; "history"
    # --- baselines (Sec. V-C): DreamWaQ's estimator, PPO-curiosity's RND ---
    estimator_hidden: tuple = (128, 64)     # CENet encoder; decoder_hidden, latent_dim, vae_beta shared
    curiosity_coef: float = 0.0             # > 0: RND reward x coef added to the sim2real group
    curiosity_hidden: tuple = (256, 128)    # RND target and predictor MLPs
    curiosity_features: int = 64            # RND output size
    # --- PPO (appendix A, table) ---
    gamma: float = 0.99
    lam: float = 0.9
    advantage_weights: tuple = (0.35, 0.4, 0.25)   # glide, push, sim2real
    clip_param: float = 0.2
    value_coef: float = 1.0
    entropy_coef: float = 0.01
    learning_rate: float = 2e-4
    lr_schedule: str = "adaptive"
    desired_kl: float = 0.01
    lr_factor: float = 1.5
    lr_min: float = 1e-5
    lr_max: float = 1e-2
    max_grad_norm: float = 1.0
    num_epochs: int = 5
    num_minibatches: int = 4
    adv_eps: float = 1e-8
    # --- speed (not in the paper; docs/benchmarks.md) ---
    compute_dtype: str = "float32"          # "bfloat16": networks compute in bf16, params/losses f32
    encoder_conv: str = "matmul"            # "xla": nn.Conv (same params and values; the baseline)
    flat_optimizer: bool = False            # optimisers on one flat vector per group (same updates)

    def __post_init__(self):
        check(self.num_modes >= 1, f"num_modes must be >= 1, got {self.num_modes}")
        check(self.gumbel_tau is None or self.gumbel_tau > 0, f"gumbel_tau must be > 0 or None, got {self.gumbel_tau}")
        check(self.latent_dim >= 1, f"latent_dim must be >= 1, got {self.latent_dim}")
        check(len(self.encoder_channels) == len(self.encoder_kernels) == len(self.encoder_strides),
              "encoder_channels, encoder_kernels and encoder_strides must have the same length")
        for name in ("selector_hidden", "decoder_hidden", "actor_hidden", "critic_hidden", "estimator_hidden",
                     "curiosity_hidden", "encoder_channels", "encoder_kernels", "encoder_strides"):
            check(all(int(v) >= 1 for v in getattr(self, name)), f"{name} entries must be >= 1")
        check(self.mode_balance_coef >= 0, f"mode_balance_coef must be >= 0, got {self.mode_balance_coef}")
        check(self.mode_balance_start >= 0, f"mode_balance_start must be >= 0, got {self.mode_balance_start}")
        check(self.vae_beta >= 0, f"vae_beta must be >= 0, got {self.vae_beta}")
        check(self.contact_coef >= 0, f"contact_coef must be >= 0, got {self.contact_coef}")
        check(self.dynamics_lr > 0, f"dynamics_lr must be > 0, got {self.dynamics_lr}")
        check(self.policy in POLICIES, f"unknown policy {self.policy!r}; choose one of {', '.join(POLICIES)}")
        check(self.action_bound > 0, f"action_bound must be > 0, got {self.action_bound}")
        check(self.critic in CRITICS, f"unknown critic {self.critic!r}; choose one of {', '.join(CRITICS)}")
        check(self.actor_input in ACTOR_INPUTS,
              f"unknown actor_input {self.actor_input!r}; choose one of {', '.join(ACTOR_INPUTS)}")
        check(self.curiosity_coef >= 0, f"curiosity_coef must be >= 0, got {self.curiosity_coef}")
        check(self.curiosity_features >= 1, f"curiosity_features must be >= 1, got {self.curiosity_features}")
        check(0 < self.gamma <= 1, f"gamma must be in (0, 1], got {self.gamma}")
        check(0 <= self.lam <= 1, f"lam must be in [0, 1], got {self.lam}")
        check(len(self.advantage_weights) == len(REWARD_GROUPS),
              f"advantage_weights needs {len(REWARD_GROUPS)} entries (glide, push, sim2real)")
        check(self.clip_param > 0, f"clip_param must be > 0, got {self.clip_param}")
        check(self.learning_rate > 0, f"learning_rate must be > 0, got {self.learning_rate}")
        check(self.lr_schedule in LR_SCHEDULES,
              f"unknown lr_schedule {self.lr_schedule!r}; choose one of {', '.join(LR_SCHEDULES)}")
        check(0 < self.lr_min <= self.lr_max, f"need 0 < lr_min <= lr_max, got {self.lr_min}, {self.lr_max}")
        check(self.desired_kl > 0, f"desired_kl must be > 0, got {self.desired_kl}")
        check(self.lr_factor > 1, f"lr_factor must be > 1, got {self.lr_factor}")
        check(self.max_grad_norm > 0, f"max_grad_norm must be > 0, got {self.max_grad_norm}")
        check(self.num_epochs >= 1, f"num_epochs must be >= 1, got {self.num_epochs}")
        check(self.num_minibatches >= 1, f"num_minibatches must be >= 1, got {self.num_minibatches}")
        check(self.compute_dtype in COMPUTE_DTYPES,
              f"unknown compute_dtype {self.compute_dtype!r}; choose one of {', '.join(COMPUTE_DTYPES)}")
        check(self.encoder_conv in ENCODER_CONVS,
              f"unknown encoder_conv {self.encoder_conv!r}; choose one of {', '.join(ENCODER_CONVS)}")

    @property
    def has_automaton(self) -> bool:
        return self.actor_input in AUTOMATON_INPUTS

    @property
    def num_critics(self) -> int:
        return len(REWARD_GROUPS) if self.critic == "multi" else 1

    @property
    def critic_names(self) -> tuple:
        return REWARD_GROUPS if self.critic == "multi" else (self.critic,)


#: Small networks for CPU tests and smoke runs (same structure as the paper's).
SMALL_NETWORKS = dict(selector_hidden=(16,), encoder_frame_features=8, encoder_channels=(4, 4),
                      encoder_hidden=16, latent_dim=4, decoder_hidden=(16,), actor_hidden=(32,),
                      critic_hidden=(32,), estimator_hidden=(16,), curiosity_hidden=(16,), curiosity_features=8)


def small_config(**overrides) -> LearnerConfig:
    """``LearnerConfig`` with ``SMALL_NETWORKS`` sizes (``overrides`` win)."""
    return replace_checked(LearnerConfig(**SMALL_NETWORKS), **overrides)


@struct.dataclass
class Params:
    """Network parameters (``DHALNetwork`` params dict) and the obs sizes they were built for."""

    network: dict
    obs_spec: ObsSpec = struct.field(pytree_node=False)


@struct.dataclass
class LearnerState:
    params: Params
    opt_state: dict          # {"ppo": ..., "dynamics": ..., "curiosity": ...} (those in use)
    lr: jax.Array            # adaptive PPO learning rate (scalar)
    step: jax.Array          # number of updates done (int32)
    curiosity: Optional[RewardMoments] = None   # running novelty moments (curiosity_coef > 0)


def network(params: Params, cfg: LearnerConfig) -> DHALNetwork:
    return DHALNetwork(params.obs_spec, cfg)


def apply_network(params: Params, cfg: LearnerConfig, method: str, *args):
    net = network(params, cfg)
    return net.apply({"params": params.network}, *args, method=getattr(DHALNetwork, method))


def _flat(tx, cfg: LearnerConfig):
    """``tx`` on the parameters raveled into one vector (``flat_optimizer``): the same
    element-wise updates in a few large kernels instead of a few per parameter array."""
    return optax.flatten(tx) if cfg.flat_optimizer else tx


def ppo_tx(cfg: LearnerConfig):
    return _flat(optax.chain(optax.clip_by_global_norm(cfg.max_grad_norm), optax.scale_by_adam()), cfg)


def dynamics_tx(cfg: LearnerConfig):
    return _flat(optax.chain(optax.clip_by_global_norm(cfg.max_grad_norm), optax.adam(cfg.dynamics_lr)), cfg)


def param_groups(tree: dict, names) -> dict:
    return {k: tree[k] for k in names}


def ppo_groups(cfg: LearnerConfig) -> tuple:
    """Parameter groups the PPO loss trains (top-level keys of the network params)."""
    return ("actor", "critics", "encoders") if cfg.has_automaton else ("actor", "critics")


def dynamics_groups(cfg: LearnerConfig) -> tuple:
    """Parameter groups the dynamics loss trains: the automaton and its VAEs, DreamWaQ's
    estimator, or none (history actor)."""
    if cfg.has_automaton:
        return ("selector", "encoders", "decoders")
    return ("estimator",) if cfg.actor_input == "dreamwaq" else ()


def check_obs_spec(obs_spec: ObsSpec, cfg: LearnerConfig) -> None:
    """Raise ValueError when the env's sizes do not fit the learner."""
    length = conv_output_length(obs_spec.history, cfg.encoder_kernels, cfg.encoder_strides)
    if cfg.has_automaton and length < 1:
        raise ValueError(f"history {obs_spec.history} is too short for encoder kernels "
                         f"{cfg.encoder_kernels} / strides {cfg.encoder_strides}")
    if obs_spec.critic < 1:
        raise ValueError(f"obs_spec.critic must be >= 1, got {obs_spec.critic}")
    if obs_spec.action < 1 or obs_spec.frame < 1 or obs_spec.dynamics < 1:
        raise ValueError(f"obs_spec sizes must be >= 1, got {obs_spec}")
    velocity = (obs_spec.velocity_start, obs_spec.velocity_start + obs_spec.velocity_size)
    if cfg.actor_input == "dreamwaq" and not (0 <= velocity[0] < velocity[1] <= obs_spec.critic):
        raise ValueError(f"DreamWaQ's velocity target critic[{velocity[0]}:{velocity[1]}] is not in "
                         f"the critic observation of size {obs_spec.critic}")


def init_learner(key: jax.Array, obs_spec: ObsSpec, cfg: LearnerConfig) -> LearnerState:
    """Initialise networks and the optimisers in use for an env with ``obs_spec``: one
    compiled program (op by op, the initialisers would each compile a small one)."""
    check_obs_spec(obs_spec, cfg)
    return _init_learner(key, obs_spec, cfg)


@functools.partial(jax.jit, static_argnums=(1, 2))
def _init_learner(key: jax.Array, obs_spec: ObsSpec, cfg: LearnerConfig) -> LearnerState:
    history = jnp.zeros((1, obs_spec.history, obs_spec.frame), jnp.float32)
    critic = jnp.zeros((1, obs_spec.critic), jnp.float32)
    variables = DHALNetwork(obs_spec, cfg).init(key, history, critic)
    params = Params(network=variables["params"], obs_spec=obs_spec)
    opt_state = {"ppo": ppo_tx(cfg).init(param_groups(params.network, ppo_groups(cfg)))}
    if dynamics_groups(cfg):
        opt_state["dynamics"] = dynamics_tx(cfg).init(param_groups(params.network, dynamics_groups(cfg)))
    if cfg.curiosity_coef:
        opt_state["curiosity"] = dynamics_tx(cfg).init(param_groups(params.network, CURIOSITY_GROUPS))
    return LearnerState(params, opt_state, jnp.asarray(cfg.learning_rate, jnp.float32),
                        jnp.zeros((), jnp.int32), init_moments() if cfg.curiosity_coef else None)


def _pad_values(v: jax.Array) -> jax.Array:
    """(..., G) -> (..., 3): single-critic value in column 0, zeros elsewhere."""
    pad = len(REWARD_GROUPS) - v.shape[-1]
    return jnp.concatenate([v, jnp.zeros(v.shape[:-1] + (pad,), v.dtype)], axis=-1) if pad else v


def values(params: Params, critic_obs: jax.Array, cfg: LearnerConfig) -> jax.Array:
    """Critic values (..., 3): glide, push, sim2real (single critics: column 0, zeros)."""
    return _pad_values(apply_network(params, cfg, "value", critic_obs))


def act(params: Params, obs: dict, key: jax.Array, cfg: LearnerConfig, deterministic: bool = False):
    """Mode, latent and action for ``obs`` (any leading batch dims).

    Stochastic: mode ~ Categorical(p), action ~ policy. Deterministic (deployment): argmax p
    and the distribution's mean (Beta mean; Gaussian mean, clipped).
    Returns (action in [-h, h], info) with info: log_prob, values (..., 3), mode (int),
    mode_probs (..., K), latent (..., latent_dim), raw_action (what PPO's log-prob is of).
    Without an automaton: mode 0, mode_probs (..., 1) of 1; latent DreamWaQ's [v_hat, mu]
    (..., velocity_size + latent_dim), none (..., 0) for the history actor.
    """
    history, critic = obs["actor"], obs["critic"]
    mode_key, action_key = jax.random.split(key)
    logits = apply_network(params, cfg, "mode_logits", history)
    onehot = greedy_mode(logits) if deterministic else sample_mode(logits, mode_key)
    onehot = jax.lax.stop_gradient(onehot)
    dist = apply_network(params, cfg, "policy", history, critic, onehot)
    raw = dist.deterministic() if deterministic else dist.sample(action_key)
    info = {
        "log_prob": dist.log_prob(raw),
        "values": values(params, critic, cfg),
        "mode": jnp.argmax(onehot, axis=-1).astype(jnp.int32),
        "mode_probs": jax.nn.softmax(logits, axis=-1),
        "latent": apply_network(params, cfg, "latent", history, onehot),   # the actor's z (eq. 6)
        "raw_action": raw,
    }
    return dist.env_action(raw), info


def predict_dynamics(params: Params, history: jax.Array, cfg: LearnerConfig):
    """Deterministic dynamics prediction (Fig. 4): argmax mode, VAE mean latent
    (``DHALNetwork.predicted_dynamics``: NaN where the learner has no such model).

    Returns (next clean frame (..., dynamics), contact probabilities (..., contacts), mode (...)).
    """
    logits = apply_network(params, cfg, "mode_logits", history)
    onehot = greedy_mode(logits)
    frame, contact = apply_network(params, cfg, "predicted_dynamics", history, onehot)
    return frame, jax.nn.sigmoid(contact), jnp.argmax(logits, axis=-1).astype(jnp.int32)


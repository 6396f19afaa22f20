"""Actor, critics and the composite DHAL network (paper Fig. 3, appendix table).

``DHALNetwork`` holds the parameter groups, named as the top-level keys of its params:
``selector`` (the automaton), ``encoders`` and ``decoders`` (K stacked beta-VAEs, leading
axis = mode), ``actor`` and ``critics`` (G stacked critic MLPs: glide, push, sim2real, or one).
The actor reads the VAE *mean* mu of the selected mode (not a sample), with the one-hot mode
under stop_gradient, so PPO reaches the encoders but never the selector.

The baselines of Sec. V-C change the groups with ``cfg.actor_input``: ``"privileged"``
(PPO-oracle-beta) keeps them all, its actor reads the critic observation. ``"dreamwaq"``
has no automaton and no per-mode VAEs but DreamWaQ's ``estimator`` (``models.estimator``);
its actor reads the current frame, v_hat and the latent mean, both under stop_gradient (the
estimator learns from its own loss only). ``"history"`` (PPO-curiosity) has no dynamics
model; its actor reads the flattened history. Without an automaton there is one mode (mode
0, probability 1). ``cfg.curiosity_coef > 0`` adds ``rnd_target`` and ``rnd_predictor``
(``models.curiosity``).
Every module computes in ``cfg.compute_dtype`` (float32, or bfloat16 for mixed precision:
parameters stay float32, each module's outputs return as float32).
"""

from typing import Any, Sequence

import jax
import jax.numpy as jnp
from flax import linen as nn

from dhal_jax.envs.types import ObsSpec
from dhal_jax.models.automaton import ModeSelector, select_mode
from dhal_jax.models import curiosity
from dhal_jax.models.distributions import ClippedGaussian, ScaledBeta
from dhal_jax.models.estimator import Estimator
from dhal_jax.models.mlp import MLP, flatten_history
from dhal_jax.models.vae import Decoder, Encoder


class Actor(nn.Module):
    """Actor MLP (512, 256, 128) -> ScaledBeta (2A outputs) or ClippedGaussian (A + log std)."""

    hidden: Sequence[int]
    action_dim: int
    policy: str = "beta"
    bound: float = 3.0
    init_log_std: float = 0.0
    dtype: Any = jnp.float32

    @nn.compact
    def __call__(self, x: jax.Array):
        if self.policy == "beta":
            return ScaledBeta.from_output(MLP(self.hidden, 2 * self.action_dim, 0.01, self.dtype)(x), self.bound)
        mean = MLP(self.hidden, self.action_dim, 0.01, self.dtype)(x)
        log_std = self.param("log_std", nn.initializers.constant(self.init_log_std), (self.action_dim,))
        return ClippedGaussian(mean, jnp.broadcast_to(log_std, mean.shape), self.bound)


class DHALNetwork(nn.Module):
    """All learner networks; ``cfg`` is a ``dhal_jax.learner.LearnerConfig``."""

    spec: ObsSpec
    cfg: Any

    def setup(self):
        cfg, spec = self.cfg, self.spec
        dtype = jnp.dtype(cfg.compute_dtype)
        if cfg.has_automaton:
            self.selector = ModeSelector(cfg.num_modes, tuple(cfg.selector_hidden), dtype)
            self.encoders = nn.vmap(
                Encoder, variable_axes={"params": 0}, split_rngs={"params": True},
                in_axes=None, out_axes=0, axis_size=cfg.num_modes,
            )(cfg.encoder_frame_features, tuple(cfg.encoder_channels), tuple(cfg.encoder_kernels),
              tuple(cfg.encoder_strides), cfg.encoder_hidden, cfg.latent_dim, cfg.vae_linear, dtype,
              cfg.encoder_conv)
            self.decoders = nn.vmap(
                Decoder, variable_axes={"params": 0}, split_rngs={"params": True},
                in_axes=0, out_axes=0, axis_size=cfg.num_modes,
            )(spec.dynamics, spec.contacts, tuple(cfg.decoder_hidden), cfg.vae_linear, dtype)
        if cfg.actor_input == "dreamwaq":
            self.estimator = Estimator(spec.velocity_size, cfg.latent_dim, spec.dynamics,
                                       tuple(cfg.estimator_hidden), tuple(cfg.decoder_hidden), dtype)
        self.actor = Actor(tuple(cfg.actor_hidden), spec.action, cfg.policy, cfg.action_bound,
                           cfg.init_log_std, dtype)
        self.critics = nn.vmap(
            MLP, variable_axes={"params": 0}, split_rngs={"params": True},
            in_axes=None, out_axes=0, axis_size=cfg.num_critics,
        )(tuple(cfg.critic_hidden), 1, 1.0, dtype)
        if cfg.curiosity_coef:
            self.rnd_target = MLP(tuple(cfg.curiosity_hidden), cfg.curiosity_features, 1.0, dtype)
            self.rnd_predictor = MLP(tuple(cfg.curiosity_hidden), cfg.curiosity_features, 1.0, dtype)

    def mode_logits(self, history):
        """Automaton logits (..., K); zeros (..., 1) without an automaton (one mode)."""
        if not self.cfg.has_automaton:
            return jnp.zeros(history.shape[:-2] + (1,), jnp.float32)
        return self.selector(history)

    def encode(self, history):
        """Every mode's encoder: mu, logvar (K, ..., latent)."""
        return self.encoders(history)

    def decode(self, z):
        """Every mode's decoder on its own latent z (K, ..., latent)."""
        return self.decoders(z)

    def estimate(self, history):
        """DreamWaQ's estimator: v_hat (..., velocity), mu, logvar (..., latent)."""
        return self.estimator.encode(history)

    def reconstruct(self, v_hat, z):
        """DreamWaQ's decoder: next clean frame (..., dynamics) from (v_hat, z)."""
        return self.estimator.decode(v_hat, z)

    def latent(self, history, onehot):
        """Actor latent: the selected mode's mu, mode one-hot detached (eq. 6); DreamWaQ:
        [v_hat, mu]; none (..., 0) for the history actor."""
        if self.cfg.actor_input == "dreamwaq":
            v_hat, mu, _ = self.estimate(history)
            return jnp.concatenate([v_hat, mu], axis=-1)
        if self.cfg.actor_input == "history":
            return jnp.zeros(history.shape[:-2] + (0,), jnp.float32)
        mu, _ = self.encoders(history)
        return select_mode(jax.lax.stop_gradient(onehot), mu)

    def policy(self, history, critic_obs, onehot):
        """Action distribution on [z, current frame] (DHAL), the critic obs (oracle), [current
        frame, detached v_hat and mu] (DreamWaQ) or the flattened history (history actor)."""
        if self.cfg.actor_input == "privileged":
            return self.actor(critic_obs)
        if self.cfg.actor_input == "history":
            return self.actor(flatten_history(history))
        if self.cfg.actor_input == "dreamwaq":
            estimate = jax.lax.stop_gradient(self.latent(history, onehot))
            return self.actor(jnp.concatenate([history[..., -1, :], estimate], axis=-1))
        x = jnp.concatenate([self.latent(history, onehot), history[..., -1, :]], axis=-1)
        return self.actor(x)

    def predicted_dynamics(self, history, onehot):
        """Predicted next clean frame (..., dynamics) and contact logits (..., contacts): the
        selected mode's decoder on its encoder mean; DreamWaQ's decoder on (v_hat, mu), no
        contacts (NaN); NaN for both without a dynamics model."""
        spec, lead = self.spec, history.shape[:-2]
        if self.cfg.has_automaton:
            mu, _ = self.encode(history)
            frame_k, contact_k = self.decode(mu)
            return select_mode(onehot, frame_k), select_mode(onehot, contact_k)
        no_contacts = jnp.full(lead + (spec.contacts,), jnp.nan, jnp.float32)
        if self.cfg.actor_input == "dreamwaq":
            v_hat, mu, _ = self.estimate(history)
            return self.reconstruct(v_hat, mu), no_contacts
        return jnp.full(lead + (spec.dynamics,), jnp.nan, jnp.float32), no_contacts

    def novelty(self, frame):
        """RND novelty of next clean frames (..., dynamics): the curiosity reward before its
        normalisation (``models.curiosity``)."""
        return curiosity.novelty(self.rnd_predictor(frame), self.rnd_target(frame))

    def value(self, critic_obs):
        """Critic values (..., G)."""
        return jnp.moveaxis(self.critics(critic_obs)[..., 0], 0, -1)

    def __call__(self, history, critic_obs):
        """Touch every submodule (used by init)."""
        logits = self.mode_logits(history)
        onehot = jax.nn.one_hot(jnp.argmax(logits, -1), logits.shape[-1])
        self.predicted_dynamics(history, onehot)
        if self.cfg.curiosity_coef:
            self.novelty(jnp.zeros(history.shape[:-2] + (self.spec.dynamics,), jnp.float32))
        return self.policy(history, critic_obs, onehot), self.value(critic_obs)

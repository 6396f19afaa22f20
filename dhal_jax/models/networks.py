"""Actor, critics and the composite DHAL network (paper Fig. 3, appendix table).

``DHALNetwork`` holds five parameter groups, named as the top-level keys of its params:
``selector`` (the automaton), ``encoders`` and ``decoders`` (K stacked beta-VAEs, leading
axis = mode), ``actor`` and ``critics`` (G stacked critic MLPs: glide, push, sim2real, or one).
The actor reads the VAE *mean* mu of the selected mode (not a sample), with the one-hot mode
under stop_gradient, so PPO reaches the encoders but never the selector.
Every module computes in ``cfg.compute_dtype`` (float32, or bfloat16 for mixed precision:
parameters stay float32, each module's outputs return as float32).
"""

from typing import Any, Sequence

import jax
import jax.numpy as jnp
from flax import linen as nn

from dhal_jax.envs.types import ObsSpec
from dhal_jax.models.automaton import ModeSelector, select_mode
from dhal_jax.models.distributions import ClippedGaussian, ScaledBeta
from dhal_jax.models.vae import Decoder, Encoder


class MLP(nn.Module):
    """ELU MLP with a linear output layer (its init scaled by ``out_scale``)."""

    hidden: Sequence[int]
    out: int
    out_scale: float = 1.0
    dtype: Any = jnp.float32

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        for width in self.hidden:
            x = nn.elu(nn.Dense(width, dtype=self.dtype)(x))
        init = nn.initializers.variance_scaling(self.out_scale**2, "fan_in", "truncated_normal")
        return nn.Dense(self.out, kernel_init=init, dtype=self.dtype)(x).astype(jnp.float32)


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
        self.actor = Actor(tuple(cfg.actor_hidden), spec.action, cfg.policy, cfg.action_bound,
                           cfg.init_log_std, dtype)
        self.critics = nn.vmap(
            MLP, variable_axes={"params": 0}, split_rngs={"params": True},
            in_axes=None, out_axes=0, axis_size=cfg.num_critics,
        )(tuple(cfg.critic_hidden), 1, 1.0, dtype)

    def mode_logits(self, history):
        """Automaton logits (..., K)."""
        return self.selector(history)

    def encode(self, history):
        """Every mode's encoder: mu, logvar (K, ..., latent)."""
        return self.encoders(history)

    def decode(self, z):
        """Every mode's decoder on its own latent z (K, ..., latent)."""
        return self.decoders(z)

    def latent(self, history, onehot):
        """Actor latent: the selected mode's mu, mode one-hot detached (eq. 6)."""
        mu, _ = self.encoders(history)
        return select_mode(jax.lax.stop_gradient(onehot), mu)

    def policy(self, history, critic_obs, onehot):
        """Action distribution on [z, current frame] (DHAL) or the critic obs (oracle)."""
        if self.cfg.actor_input == "privileged":
            return self.actor(critic_obs)
        x = jnp.concatenate([self.latent(history, onehot), history[..., -1, :]], axis=-1)
        return self.actor(x)

    def value(self, critic_obs):
        """Critic values (..., G)."""
        return jnp.moveaxis(self.critics(critic_obs)[..., 0], 0, -1)

    def __call__(self, history, critic_obs):
        """Touch every submodule (used by init)."""
        logits = self.mode_logits(history)
        onehot = jax.nn.one_hot(jnp.argmax(logits, -1), self.cfg.num_modes)
        mu, _ = self.encode(history)
        self.decode(mu)
        return self.policy(history, critic_obs, onehot), self.value(critic_obs)

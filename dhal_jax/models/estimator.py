"""DreamWaQ's context-aided estimator network, CENet (Nahrendra et al., ICRA 2023; the DHAL
paper's DreamWaQ baseline, Sec. V-C, ref. 10161144).

One beta-VAE over the flattened proprioceptive history, no automaton. The encoder MLP
outputs the estimated body linear velocity v_hat and the posterior N(mu, sigma^2) of a latent
z; the decoder MLP reconstructs the next clean proprioceptive frame (the dynamics target
without the contacts) from (v_hat, z). ``estimator_terms`` gives the per-sample terms of its
loss: MSE(v_hat, v) against the privileged base velocity, MSE of the reconstruction, and
KL(q(z) || N(0, I)) (weighted by beta in ``training.update``).
"""

from typing import Any, Sequence

import jax
import jax.numpy as jnp
from flax import linen as nn

from dhal_jax.models.mlp import MLP, flatten_history
from dhal_jax.models.vae import gaussian_kl


class Estimator(nn.Module):
    """CENet: history (..., H, F) -> v_hat (..., velocity), mu, logvar (..., latent);
    (v_hat, z) -> next clean frame (..., frame_out)."""

    velocity: int
    latent: int
    frame_out: int
    hidden: Sequence[int] = (128, 64)
    decoder_hidden: Sequence[int] = (64, 128)
    dtype: Any = jnp.float32

    def setup(self):
        self.encoder = MLP(tuple(self.hidden), self.velocity + 2 * self.latent, 1.0, self.dtype)
        self.decoder = MLP(tuple(self.decoder_hidden), self.frame_out, 1.0, self.dtype)

    def encode(self, history: jax.Array):
        out = self.encoder(flatten_history(history))
        v_hat, mu, logvar = jnp.split(out, [self.velocity, self.velocity + self.latent], axis=-1)
        return v_hat, mu, jnp.clip(logvar, -10.0, 10.0)   # exp() stays finite

    def decode(self, v_hat: jax.Array, z: jax.Array) -> jax.Array:
        return self.decoder(jnp.concatenate([v_hat, z], axis=-1))

    def __call__(self, history: jax.Array) -> jax.Array:
        """Deterministic reconstruction from the posterior mean (touches every parameter)."""
        v_hat, mu, _ = self.encode(history)
        return self.decode(v_hat, mu)


def estimator_terms(v_hat, velocity, frame_pred, frame, mu, logvar):
    """Per-sample velocity MSE, reconstruction MSE and KL of DreamWaQ's loss."""
    return (jnp.mean((v_hat - velocity) ** 2, axis=-1), jnp.mean((frame_pred - frame) ** 2, axis=-1),
            gaussian_kl(mu, logvar))

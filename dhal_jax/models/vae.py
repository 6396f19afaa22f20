"""Per-mode dynamics beta-VAE (paper Sec. IV-A, eqs. 6-8, appendix table).

Encoder (one mode): per-frame linear F -> 30, conv1d 30 -> 20 (kernel 6, stride 2),
conv1d 20 -> 10 (kernel 4, stride 2), flatten (3 x 10 = 30 for H = 20) -> 64 -> (mu, logvar),
latent 20; ELU after every hidden layer.
Decoder (one mode): latent -> 64 -> 128 -> 256 (ELU; the paper table lists the same widths as
[256, 128, 64], we take the reference's widening order) -> next clean frame (linear) and,
from the same trunk, contact logits (a sigmoid gives the contact probabilities; no contact
head when there are no contact targets).
``linear=True`` drops every ELU (a VAE linear in the history; used by the hybrid-system check).
``dtype`` is the compute dtype (outputs return as float32; parameters are float32).
The convolutions are ``WindowConv`` (one matmul over stacked windows) or, with
``conv="xla"``, flax's ``nn.Conv``: the same parameters and values, a different XLA program.
"""

from typing import Any, Sequence

import jax
import jax.numpy as jnp
import optax
from flax import linen as nn


def conv_output_length(history: int, kernels: Sequence[int], strides: Sequence[int]) -> int:
    """Time steps left after the encoder's VALID convolutions (0 or less: history too short)."""
    length = history
    for k, s in zip(kernels, strides):
        length = (length - k) // s + 1 if length >= k else 0
    return length


def hidden_activation(linear: bool):
    """ELU, or the identity for a linear VAE."""
    return (lambda x: x) if linear else nn.elu


class WindowConv(nn.Module):
    """VALID 1-D convolution (..., T, C) -> (..., T', features) as one matmul over the stacked
    windows (im2col), with ``nn.Conv``'s parameters (kernel (k, C, features), bias, same init
    and names), so checkpoints of either load in the other. Vmapped over the K modes it stays
    a batched matmul; ``nn.Conv`` there becomes feature-grouped convolutions and, in the
    backward pass, batch-grouped ones (docs/benchmarks.md, encoder convolution)."""

    features: int
    kernel_size: int
    stride: int
    dtype: Any = jnp.float32

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        k, s, c = self.kernel_size, self.stride, x.shape[-1]
        kernel = self.param("kernel", nn.initializers.lecun_normal(), (k, c, self.features))
        bias = self.param("bias", nn.initializers.zeros_init(), (self.features,))
        n = conv_output_length(x.shape[-2], (k,), (s,))
        # concatenate, not jnp.stack: the same XLA ops, and ONNX export has no rule for stack
        windows = jnp.concatenate([x[..., None, t * s:t * s + k, :] for t in range(n)], axis=-3)
        windows = windows.reshape(windows.shape[:-2] + (k * c,)).astype(self.dtype)
        return windows @ kernel.reshape(k * c, self.features).astype(self.dtype) + bias.astype(self.dtype)


class Encoder(nn.Module):
    """f_enc^i: history (..., H, F) -> mu, logvar (..., latent)."""

    frame_features: int = 30
    channels: Sequence[int] = (20, 10)
    kernels: Sequence[int] = (6, 4)
    strides: Sequence[int] = (2, 2)
    hidden: int = 64
    latent: int = 20
    linear: bool = False
    dtype: Any = jnp.float32
    conv: str = "matmul"

    @nn.compact
    def __call__(self, history: jax.Array):
        act, dt = hidden_activation(self.linear), self.dtype
        x = act(nn.Dense(self.frame_features, dtype=dt)(history))
        for i, (c, k, s) in enumerate(zip(self.channels, self.kernels, self.strides)):
            conv = (WindowConv(c, k, s, dt, name=f"Conv_{i}") if self.conv == "matmul" else
                    nn.Conv(c, kernel_size=(k,), strides=(s,), padding="VALID", dtype=dt, name=f"Conv_{i}"))
            x = act(conv(x))
        x = x.reshape(x.shape[:-2] + (-1,))
        x = act(nn.Dense(self.hidden, dtype=dt)(x))
        logvar = nn.Dense(self.latent, name="logvar", dtype=dt)(x).astype(jnp.float32)
        mu = nn.Dense(self.latent, name="mu", dtype=dt)(x).astype(jnp.float32)
        return mu, jnp.clip(logvar, -10.0, 10.0)  # exp() stays finite


class Decoder(nn.Module):
    """f_dec^i: latent (..., L) -> next clean frame (..., D), contact logits (..., C)."""

    frame_out: int
    contacts_out: int
    hidden: Sequence[int] = (64, 128, 256)
    linear: bool = False
    dtype: Any = jnp.float32

    @nn.compact
    def __call__(self, z: jax.Array):
        x = z
        for width in self.hidden:
            x = hidden_activation(self.linear)(nn.Dense(width, dtype=self.dtype)(x))
        frame = nn.Dense(self.frame_out, name="frame", dtype=self.dtype)(x).astype(jnp.float32)
        if self.contacts_out == 0:
            return frame, jnp.zeros(x.shape[:-1] + (0,), jnp.float32)
        return frame, nn.Dense(self.contacts_out, name="contact", dtype=self.dtype)(x).astype(jnp.float32)


def reparameterise(key: jax.Array, mu: jax.Array, logvar: jax.Array) -> jax.Array:
    """z = mu + sigma * eps."""
    return mu + jnp.exp(0.5 * logvar) * jax.random.normal(key, mu.shape, mu.dtype)


def gaussian_kl(mu: jax.Array, logvar: jax.Array) -> jax.Array:
    """KL(N(mu, sigma^2) || N(0, I)) summed over the latent, per sample."""
    return 0.5 * jnp.sum(mu**2 + jnp.exp(logvar) - 1.0 - logvar, axis=-1)


def reconstruction_terms(frame_pred, contact_logits, target, frame_dim: int):
    """MSE of the next clean frame and BCE of the contacts (eq. 8), per sample.

    ``target`` (..., frame_dim + C): next clean frame, then contacts in {0, 1}. With C = 0 the
    BCE term is 0.
    """
    mse = jnp.mean((frame_pred - target[..., :frame_dim]) ** 2, axis=-1)
    contacts = target[..., frame_dim:]
    if contacts.shape[-1] == 0:
        return mse, jnp.zeros_like(mse)
    bce = jnp.mean(optax.sigmoid_binary_cross_entropy(contact_logits, contacts), axis=-1)
    return mse, bce

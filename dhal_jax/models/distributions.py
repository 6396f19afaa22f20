"""Action distributions of the actor (paper Sec. IV-C and appendix B).

``ScaledBeta``: per-joint Beta(alpha, beta) on [0, 1] mapped to [-h, h] by a = 2h(x - 1/2);
alpha, beta = softplus + 1 + 1e-6 (unimodal); its density carries the 1/(2h) Jacobian.
``ClippedGaussian``: the biased baseline ("Ours-wo-Beta"): mean head and a state-independent
log std; the env gets the sample clipped to [-h, h], the log-prob is of the unclipped sample.
Both are pytrees with the same methods; log-probs and entropies are summed over joints.
"""

import math

import jax
import jax.numpy as jnp
from flax import struct
from jax.scipy.special import betaln, digamma

#: Beta samples and actions are kept in [EPS, 1 - EPS] (log-prob is -inf exactly at 0 and 1).
EPS = 1e-6
SHAPE_OFFSET = 1.0 + 1e-6


def softplus_offset(x: jax.Array) -> jax.Array:
    """SoftplusWithOffset(x) = log(1 + e^x) + 1 + 1e-6 (paper eq. 10)."""
    return jax.nn.softplus(x) + SHAPE_OFFSET


@struct.dataclass
class ScaledBeta:
    alpha: jax.Array
    beta: jax.Array
    bound: float = struct.field(pytree_node=False, default=3.0)

    @classmethod
    def from_output(cls, out: jax.Array, bound: float) -> "ScaledBeta":
        """Actor output (..., 2A): first A -> alpha, last A -> beta."""
        a, b = jnp.split(out, 2, axis=-1)
        return cls(softplus_offset(a), softplus_offset(b), bound)

    def _to_unit(self, action: jax.Array) -> jax.Array:
        return jnp.clip((action + self.bound) / (2.0 * self.bound), EPS, 1.0 - EPS)

    def _from_unit(self, x: jax.Array) -> jax.Array:
        return 2.0 * self.bound * (jnp.clip(x, EPS, 1.0 - EPS) - 0.5)

    def sample(self, key: jax.Array) -> jax.Array:
        return self._from_unit(jax.random.beta(key, self.alpha, self.beta, dtype=self.alpha.dtype))

    def deterministic(self) -> jax.Array:
        """The Beta mean alpha / (alpha + beta), mapped to [-h, h] (deployment)."""
        return self._from_unit(self.alpha / (self.alpha + self.beta))

    def env_action(self, raw: jax.Array) -> jax.Array:
        return raw

    def log_prob(self, action: jax.Array) -> jax.Array:
        x = self._to_unit(action)
        per_joint = ((self.alpha - 1.0) * jnp.log(x) + (self.beta - 1.0) * jnp.log1p(-x)
                     - betaln(self.alpha, self.beta) - math.log(2.0 * self.bound))
        return jnp.sum(per_joint, axis=-1)

    def entropy(self) -> jax.Array:
        a, b = self.alpha, self.beta
        per_joint = (betaln(a, b) - (a - 1.0) * digamma(a) - (b - 1.0) * digamma(b)
                     + (a + b - 2.0) * digamma(a + b) + math.log(2.0 * self.bound))
        return jnp.sum(per_joint, axis=-1)


@struct.dataclass
class ClippedGaussian:
    mean: jax.Array
    log_std: jax.Array
    bound: float = struct.field(pytree_node=False, default=3.0)

    def sample(self, key: jax.Array) -> jax.Array:
        """Unclipped sample (what PPO's log-prob is of)."""
        return self.mean + jnp.exp(self.log_std) * jax.random.normal(key, self.mean.shape, self.mean.dtype)

    def deterministic(self) -> jax.Array:
        return self.mean

    def env_action(self, raw: jax.Array) -> jax.Array:
        return jnp.clip(raw, -self.bound, self.bound)

    def log_prob(self, raw: jax.Array) -> jax.Array:
        z = (raw - self.mean) * jnp.exp(-self.log_std)
        return jnp.sum(-0.5 * z**2 - self.log_std - 0.5 * math.log(2.0 * math.pi), axis=-1)

    def entropy(self) -> jax.Array:
        per_joint = self.log_std + 0.5 * (1.0 + math.log(2.0 * math.pi))
        return jnp.sum(jnp.broadcast_to(per_joint, self.mean.shape), axis=-1)

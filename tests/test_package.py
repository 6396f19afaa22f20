"""Package-level setup done on import."""

import os

import dhal_jax


def test_cpu_ynn_fusion_is_off_on_affected_jaxlib():
    """jaxlib 0.10.2-0.11.x hang in XLA:CPU's YNN fusion on our rollouts (jax-ml/jax#39257)."""
    if (0, 10, 2) <= dhal_jax.jaxlib_version() < (0, 12, 0):
        assert "ynn_fusion_type" in os.environ.get("XLA_FLAGS", "")

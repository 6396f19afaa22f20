"""dhal_jax: DHAL (Discrete-time Hybrid Automata Learning) for a Go1 on a skateboard, in JAX + MJX."""

from pathlib import Path

__version__ = "0.1.0"

#: Folder holding the MJCF models (``mjcf/`` at the repository root).
MJCF_DIR = Path(__file__).resolve().parent.parent / "mjcf"

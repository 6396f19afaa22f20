"""dhal_jax: DHAL (Discrete-time Hybrid Automata Learning) for a Go1 on a skateboard, in JAX + MJX.

Importing the package leaves the process's environment alone; the command-line tools set the
XLA flags they need (``dhal_jax.runtime``). Shipped files: ``dhal_jax.resources``.
"""

__version__ = "0.1.0"

"""``mujoco.mjx`` imported without its "Failed to import warp" lines.

mujoco-mjx 3.17 prints two such lines on import when the optional warp backend is not
installed; we only use ``impl="jax"``, so they are noise. Import mjx from here.
"""

import contextlib
import io

with contextlib.redirect_stdout(io.StringIO()):
    from mujoco import mjx  # noqa: F401

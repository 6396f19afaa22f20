"""Headless rendering of a rollout to ``rollout.mp4`` with C MuJoCo.

The rollout's ``qpos`` sequence (from the MJX states) is copied into an ``mjData`` per frame
(``mj_forward``) and drawn offscreen with a camera tracking the robot. The automaton's current
mode is shown as a coloured LED bar across the top of the frame, as on the real robot
(paper Fig. 3c, Sec. V-B), with the mode probabilities as a thin bar under it.

OpenGL backend: ``MUJOCO_GL`` if the user set it (``egl``, ``osmesa`` or ``glfw``); otherwise
the first of ``egl``, ``osmesa`` that can create a context (probed in a subprocess, since
PyOpenGL binds one platform per process). ``docs/tools.md`` lists the system packages.
"""

import functools
import importlib
import os
import subprocess
import sys
import warnings
from pathlib import Path

import imageio.v2 as imageio
import mujoco
import numpy as np

from dhal_jax.io.files import atomic_path
from dhal_jax.io.style import mode_color

HEADLESS_BACKENDS = ("egl", "osmesa")
SUPPORTED_BACKENDS = HEADLESS_BACKENDS + ("glfw",)
LED_HEIGHT = 14
PROB_HEIGHT = 6

_PROBE = """
import mujoco
from mujoco.{backend} import GLContext
ctx = GLContext(16, 16)
ctx.make_current()
m = mujoco.MjModel.from_xml_string("<mujoco><worldbody><geom size='.1'/></worldbody></mujoco>")
con = mujoco.MjrContext(m, mujoco.mjtFontScale.mjFONTSCALE_100)
con.free()
ctx.free()
"""


class RenderError(RuntimeError):
    """No usable OpenGL backend for offscreen rendering (the message says what to install)."""


def _probe(backend: str) -> bool:
    env = dict(os.environ, MUJOCO_GL=backend, PYOPENGL_PLATFORM=backend)
    try:
        result = subprocess.run([sys.executable, "-c", _PROBE.format(backend=backend)], env=env,
                                capture_output=True, timeout=120, close_fds=False)  # posix_spawn, no fork
    except subprocess.TimeoutExpired:
        return False
    return result.returncode == 0


@functools.cache
def select_gl_backend() -> str:
    """The OpenGL backend to render with (see the module docstring); raises ``RenderError``."""
    user = os.environ.get("MUJOCO_GL", "").strip().lower()
    if user:
        if user not in SUPPORTED_BACKENDS:
            raise RenderError(f"MUJOCO_GL={user!r} is not supported for video; use one of "
                              f"{', '.join(SUPPORTED_BACKENDS)}")
        return user
    for backend in HEADLESS_BACKENDS:
        if _probe(backend):
            return backend
    raise RenderError("no headless OpenGL backend works (tried MUJOCO_GL=egl and osmesa); install "
                      "EGL (apt: libegl1 libgl1-mesa-dri) or OSMesa (apt: libosmesa6)")


def _gl_context(backend: str, width: int, height: int):
    """A current OpenGL context of ``backend`` (PyOpenGL's platform is fixed on first use)."""
    platform = os.environ.get("PYOPENGL_PLATFORM")
    if backend in HEADLESS_BACKENDS:
        if platform and platform.lower() != backend:
            raise RenderError(f"PYOPENGL_PLATFORM={platform!r} conflicts with MUJOCO_GL={backend!r}")
        os.environ["PYOPENGL_PLATFORM"] = backend
    try:
        module = importlib.import_module(f"mujoco.{backend}")
        ctx = module.GLContext(width, height)
        ctx.make_current()
    except Exception as err:  # noqa: BLE001 - every backend fails in its own way
        raise RenderError(f"cannot create a {backend} OpenGL context ({type(err).__name__}: "
                          f"{err}); see docs/tools.md, headless rendering") from None
    return ctx


class OffscreenRenderer:
    """Offscreen renderer of one model with a camera tracking ``track_body``."""

    def __init__(self, model: mujoco.MjModel, width: int = 640, height: int = 480,
                 track_body: str = "trunk", distance: float = 2.0, azimuth: float = 135.0,
                 elevation: float = -20.0):
        body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, track_body)
        if body < 0:
            raise ValueError(f"model has no body {track_body!r} to track")
        self.model, self.width, self.height = model, width, height
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
        model.vis.global_.offheight = max(model.vis.global_.offheight, height)
        self._gl = _gl_context(select_gl_backend(), width, height)
        self.data = mujoco.MjData(model)
        self.scene = mujoco.MjvScene(model, maxgeom=2000)
        self.option = mujoco.MjvOption()
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_TRACKING
        self.camera.trackbodyid = body
        self.camera.distance, self.camera.azimuth, self.camera.elevation = distance, azimuth, elevation
        self.context = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self.context)
        self.viewport = mujoco.MjrRect(0, 0, width, height)

    def render(self, qpos: np.ndarray, label: str = "") -> np.ndarray:
        """RGB frame (height, width, 3) uint8 of the model at ``qpos``."""
        self.data.qpos[:] = qpos
        mujoco.mj_forward(self.model, self.data)
        self._gl.make_current()
        mujoco.mjv_updateScene(self.model, self.data, self.option, None, self.camera,
                               mujoco.mjtCatBit.mjCAT_ALL, self.scene)
        mujoco.mjr_render(self.viewport, self.scene, self.context)
        if label:
            mujoco.mjr_overlay(mujoco.mjtFont.mjFONT_NORMAL, mujoco.mjtGridPos.mjGRID_BOTTOMLEFT,
                               self.viewport, label, "", self.context)
        rgb = np.empty((self.height, self.width, 3), np.uint8)
        mujoco.mjr_readPixels(rgb, None, self.viewport, self.context)
        return np.flipud(rgb)

    def close(self) -> None:
        if self._gl is not None:
            self._gl.make_current()
            self.context.free()
            self._gl.free()
            self._gl = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def draw_led_bar(frame: np.ndarray, mode: int, probs: np.ndarray | None = None) -> np.ndarray:
    """Paint the mode LED bar (top rows) and the probability bar under it onto ``frame``."""
    frame = frame.copy()
    frame[:LED_HEIGHT] = (np.asarray(mode_color(int(mode))) * 255).astype(np.uint8)
    if probs is not None:
        width = frame.shape[1]
        edges = np.round(np.concatenate([[0.0], np.cumsum(probs)]) / np.sum(probs) * width).astype(int)
        band = frame[LED_HEIGHT:LED_HEIGHT + PROB_HEIGHT]
        for m in range(len(probs)):
            band[:, edges[m]:edges[m + 1]] = (np.asarray(mode_color(m)) * 255).astype(np.uint8)
    return frame


def write_rollout_video(path, model: mujoco.MjModel, qpos, mode, mode_probs=None,
                        control_dt: float = 0.02, stride: int = 2, width: int = 640,
                        height: int = 480, track_body: str = "trunk") -> Path:
    """Render every ``stride``-th control step of a rollout to an mp4 at ``path``.

    ``qpos`` (T, nq), ``mode`` (T,), ``mode_probs`` (T, K) or None. Frame rate is
    ``1 / (control_dt * stride)``; the file has ``ceil(T / stride)`` frames.
    """
    qpos = np.asarray(qpos)
    if qpos.ndim != 2 or qpos.shape[1] != model.nq:
        raise ValueError(f"qpos must have shape (T, {model.nq}), got {qpos.shape}")
    if width % 16 or height % 16:
        raise ValueError(f"video width and height must be multiples of 16, got {width}x{height}")
    fps = 1.0 / (control_dt * stride)
    with atomic_path(path) as tmp, OffscreenRenderer(model, width, height, track_body) as renderer, \
            warnings.catch_warnings():
        # imageio-ffmpeg starts ffmpeg with a preexec_fn (fork + exec); JAX's fork warning
        # does not apply to a child that only execs.
        warnings.filterwarnings("ignore", "os.fork", RuntimeWarning)
        writer = imageio.get_writer(tmp, fps=fps, codec="libx264", quality=7, macro_block_size=16,
                                    ffmpeg_log_level="error")
        try:
            for t in range(0, len(qpos), stride):
                frame = renderer.render(qpos[t], f"mode {int(mode[t]) + 1}   t = {t * control_dt:.2f} s")
                probs = None if mode_probs is None else np.asarray(mode_probs[t])
                writer.append_data(draw_led_bar(frame, int(mode[t]), probs))
        finally:
            writer.close()
    return Path(path)

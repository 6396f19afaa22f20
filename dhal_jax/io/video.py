"""Headless rendering of a rollout to ``rollout.mp4`` with ``mujoco.Renderer``.

The rollout's ``qpos`` sequence (from the MJX states) is copied into an ``mjData`` per frame
(``mj_forward``) and rendered offscreen by a camera tracking the robot. The automaton's
current mode is shown as a coloured LED bar across the top of the frame, as on the real
robot (paper Fig. 3c, Sec. V-B), with the mode probabilities as a thin bar under it and the
mode and time written in the bottom-left corner.

OpenGL backend: mujoco picks it from ``MUJOCO_GL`` when it is first imported (``egl``,
``osmesa`` or ``glfw``, its default); importing ``dhal_jax`` first sets ``MUJOCO_GL=egl`` on a
Linux machine without a display when it is unset. ``select_gl_backend`` renders one tiny frame to check it works, or raises
``RenderError`` with a one-line message that says what to install.
"""

import functools
import os
import warnings
from pathlib import Path

import imageio.v2 as imageio
import mujoco
import numpy as np
from PIL import Image, ImageDraw, ImageFont

from dhal_jax.io.files import atomic_path
from dhal_jax.io.style import mode_color

LED_HEIGHT = 14
PROB_HEIGHT = 6
LABEL_SIZE = 14
_INSTALL_HINT = ("install EGL (apt: libegl1 libegl-mesa0 libgl1-mesa-dri) and set MUJOCO_GL=egl, "
                 "or OSMesa (apt: libosmesa6) and set MUJOCO_GL=osmesa, before Python starts")
_PROBE_XML = "<mujoco><worldbody><geom size='.1'/></worldbody></mujoco>"


class RenderError(RuntimeError):
    """No usable OpenGL backend for offscreen rendering (the message says what to install)."""


@functools.cache
def select_gl_backend() -> str:
    """The backend ``mujoco.Renderer`` renders with (module docstring), once checked by
    rendering a 16 x 16 frame; raises ``RenderError``."""
    context = getattr(mujoco, "GLContext", None)
    if context is None or not hasattr(mujoco, "Renderer"):
        raise RenderError(f"mujoco could not load the OpenGL backend MUJOCO_GL="
                          f"{os.environ.get('MUJOCO_GL', '')!r}; {_INSTALL_HINT}")
    backend = context.__module__.rsplit(".", 1)[-1]
    try:
        with mujoco.Renderer(mujoco.MjModel.from_xml_string(_PROBE_XML), 16, 16) as renderer:
            renderer.render()
    except Exception as err:  # noqa: BLE001 - every backend fails in its own way
        text = str(err).strip().splitlines()
        raise RenderError(f"cannot render with MUJOCO_GL={backend} ({type(err).__name__}"
                          f"{': ' + text[0] if text else ''}); {_INSTALL_HINT}") from None
    return backend


def tracking_camera(model: mujoco.MjModel, body: str = "trunk", distance: float = 2.0,
                    azimuth: float = 135.0, elevation: float = -20.0) -> mujoco.MjvCamera:
    """A camera that follows ``body`` at a fixed distance and angle."""
    body_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, body)
    if body_id < 0:
        raise ValueError(f"model has no body {body!r} to track")
    camera = mujoco.MjvCamera()
    camera.type = mujoco.mjtCamera.mjCAMERA_TRACKING
    camera.trackbodyid = body_id
    camera.distance, camera.azimuth, camera.elevation = distance, azimuth, elevation
    return camera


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


@functools.cache
def _font():
    return ImageFont.load_default(size=LABEL_SIZE)


def draw_label(frame: np.ndarray, text: str) -> np.ndarray:
    """``frame`` with ``text`` in white on a dark box in its bottom-left corner."""
    image = Image.fromarray(frame)
    draw = ImageDraw.Draw(image)
    left, top, right, bottom = draw.textbbox((6, frame.shape[0] - LABEL_SIZE - 8), text, font=_font())
    draw.rectangle((left - 3, top - 3, right + 3, bottom + 3), fill=(0, 0, 0))
    draw.text((6, frame.shape[0] - LABEL_SIZE - 8), text, fill=(255, 255, 255), font=_font())
    return np.asarray(image)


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
    camera = tracking_camera(model, track_body)
    select_gl_backend()
    model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
    model.vis.global_.offheight = max(model.vis.global_.offheight, height)
    data = mujoco.MjData(model)
    fps = 1.0 / (control_dt * stride)
    with atomic_path(path) as tmp, mujoco.Renderer(model, height, width) as renderer, \
            warnings.catch_warnings():
        # imageio-ffmpeg starts ffmpeg with a preexec_fn (fork + exec); JAX's fork warning
        # does not apply to a child that only execs.
        warnings.filterwarnings("ignore", "os.fork", RuntimeWarning)
        writer = imageio.get_writer(tmp, fps=fps, codec="libx264", quality=7, macro_block_size=16,
                                    ffmpeg_log_level="error")
        try:
            for t in range(0, len(qpos), stride):
                data.qpos[:] = qpos[t]
                mujoco.mj_forward(model, data)
                renderer.update_scene(data, camera)
                probs = None if mode_probs is None else np.asarray(mode_probs[t])
                frame = draw_led_bar(renderer.render(), int(mode[t]), probs)
                writer.append_data(draw_label(frame, f"mode {int(mode[t]) + 1}   t = {t * control_dt:.2f} s"))
        finally:
            writer.close()
    return Path(path)

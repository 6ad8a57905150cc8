"""Drawing episodes: MuJoCo's offscreen renderer to an MP4, or Brax's HTML viewer.

MuJoCo picks its OpenGL backend from MUJOCO_GL when it is first imported; headless machines need
`egl` (a GPU driver, or Mesa's libEGL on a CPU) or `osmesa` (Mesa's software renderer, Debian's
`libosmesa6`). `sac_jax.tools.play` sets `egl` for a video unless the variable is already set, and no
backend at all without one (sac_jax.opengl).
"""

from __future__ import annotations

import re
import warnings
from collections.abc import Callable, Sequence

import numpy as np

from sac_jax.errors import ConfigError


def scene(env) -> tuple[object, Callable]:
    """(mujoco.MjModel, jittable pipeline state -> qpos) of an environment, or ConfigError."""
    base = env.unwrapped
    if hasattr(base, "render_scene"):
        return base.render_scene()
    mj_model = getattr(getattr(base, "sys", None), "mj_model", None)
    if mj_model is not None:  # Brax's MJX environments
        return mj_model, lambda state: state.q
    raise ConfigError(f"{type(base).__name__} has no MuJoCo model to draw; pass --no-video")


def frames(mj_model, qpos: np.ndarray, width: int = 640, height: int = 480) -> np.ndarray:
    """(T, height, width, 3) uint8 images of the model at each row of qpos (T, nq).

    The camera follows the first body below the world when it moves freely (a walker), and looks
    at the whole model otherwise.
    """
    import mujoco

    mj_model.vis.global_.offwidth = max(mj_model.vis.global_.offwidth, width)
    mj_model.vis.global_.offheight = max(mj_model.vis.global_.offheight, height)
    data = mujoco.MjData(mj_model)
    camera = mujoco.MjvCamera()
    mujoco.mjv_defaultFreeCamera(mj_model, camera)
    if mj_model.njnt and mj_model.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE:
        camera.type = mujoco.mjtCamera.mjCAMERA_TRACKING
        camera.trackbodyid = int(mj_model.jnt_bodyid[0])
        camera.distance = 3.0 * float(mj_model.stat.extent) ** 0.5
        camera.elevation = -20.0
    renderer = _renderer(mj_model, width, height)
    images = np.empty((len(qpos), height, width, 3), np.uint8)
    with renderer:
        for t, q in enumerate(qpos):
            data.qpos[:] = q
            mujoco.mj_forward(mj_model, data)
            renderer.update_scene(data, camera)
            images[t] = renderer.render()
    return images


def check_context(mj_model) -> None:
    """ConfigError now, before any episode runs, if this machine cannot draw `mj_model`."""
    _renderer(mj_model, 16, 16).close()


def _renderer(mj_model, width: int, height: int):
    import mujoco

    # GLFW reports a failure as Python warnings before MuJoCo raises (no DISPLAY, then "not
    # initialized"): held back here, the first becomes part of the one-line error, which it explains
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            renderer = mujoco.Renderer(mj_model, height, width)
        except Exception as e:  # no OpenGL context on this machine
            reason = (str(e).splitlines() or [""])[0]
            first = next((w for w in caught if w.category.__name__ == "GLFWError"), None)
            cause = f"GLFW: {_glfw_description(str(first.message))}; " if first is not None else ""
            raise ConfigError(
                f"cannot render ({cause}{type(e).__name__}: {reason}); set MUJOCO_GL=egl (GPU driver "
                "or Mesa libEGL) or MUJOCO_GL=osmesa (apt install libosmesa6), or pass --no-video"
            ) from None
    for w in caught:  # a renderer that started: its warnings, if any, as they were
        warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    return renderer


def _glfw_description(message: str) -> str:
    """GLFW's description without the code and the bytes' quotes around it: "(65550) b'X11: ...'"
    becomes "X11: ..."."""
    match = re.fullmatch(r"\(\d+\) b?(['\"])(.*)\1", message)
    return match.group(2) if match else message


def write_mp4(path: str, images: Sequence[np.ndarray], fps: float) -> None:
    import imageio.v2 as imageio

    # imageio-ffmpeg starts ffmpeg through subprocess, whose child execs at once and runs no Python,
    # so JAX's warning at every fork of a process that holds its threads (a deadlock in the child)
    # does not apply; without the filter `play --video` printed it on every video.
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=r"os\.fork\(\) was called", category=RuntimeWarning)
        imageio.mimwrite(path, list(images), fps=fps, codec="libx264", macro_block_size=8)


def check_html(env) -> None:
    """Brax's viewer draws Brax systems: Brax's own environments (`brax-*`), not the project's."""
    base = env.unwrapped
    if not hasattr(getattr(base, "sys", None), "mj_model") or type(base).__module__.startswith("envs."):
        raise ConfigError("--html works for Brax's environments (brax-*) only; use the MP4 video instead")


def write_html(path: str, env, pipeline_states: list) -> None:
    """Brax's self-contained HTML viewer of one episode."""
    from brax.io import html

    check_html(env)
    with open(path, "w") as f:
        f.write(html.render(env.unwrapped.sys, pipeline_states))

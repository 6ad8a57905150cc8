"""MuJoCo's OpenGL backend, chosen before MuJoCo is first imported (it reads MUJOCO_GL only then)."""

from __future__ import annotations

import os
import sys

# The backends (and PyOpenGL, GLFW) that MuJoCo loads for MUJOCO_GL=egl, osmesa or glfw.
GL_MODULES = ("OpenGL", "glfw", "mujoco.egl", "mujoco.osmesa", "mujoco.glfw")


class OpenGLError(RuntimeError):
    """MuJoCo cannot load the backend asked for; the message is one line with the fixes."""


def choose(video: bool) -> None:
    """Imports MuJoCo with a backend fit for the job: none at all without a video (MUJOCO_GL=disable,
    whatever the variable said, as nothing is drawn), else the one MUJOCO_GL names, EGL by default
    (headless: a GPU driver's libEGL or Mesa's). In a process that has imported MuJoCo already the
    choice was made there, and this does nothing."""
    if "mujoco" in sys.modules:
        return
    if video:
        os.environ.setdefault("MUJOCO_GL", "egl")
    else:
        os.environ["MUJOCO_GL"] = "disable"
    try:
        import mujoco  # noqa: F401
    except (AttributeError, ImportError, OSError, RuntimeError) as error:  # e.g. EGL asked for, no libEGL
        raise OpenGLError(
            f"MuJoCo cannot start its OpenGL backend MUJOCO_GL={os.environ['MUJOCO_GL']} ({error}); "
            "install libEGL or OSMesa (then MUJOCO_GL=osmesa), use MUJOCO_GL=glfw on a desktop, "
            "or pass --no-video"
        ) from None


def loaded_modules() -> list[str]:
    """The OpenGL modules this process has imported."""
    return sorted(m for m in sys.modules if m in GL_MODULES or m.split(".")[0] in ("OpenGL", "glfw"))

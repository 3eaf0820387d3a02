"""Offscreen OpenGL default for MuJoCo rendering (no imports beyond the standard library).

MuJoCo reads MUJOCO_GL once, when `mujoco` is first imported; its default on Linux (GLFW) needs a
display. `default_offscreen_gl()` must therefore run before anything imports mujoco: `sim.render`
calls it when imported, and `sim/__init__.py` should call it before its own `import mujoco`.
"""

from __future__ import annotations

import os
import sys

__all__ = ["default_offscreen_gl"]


def default_offscreen_gl() -> None:
    """Sets MUJOCO_GL=egl when it is unset, no display is present and mujoco is not imported yet.

    An explicit MUJOCO_GL (egl, osmesa, glfw, ...) is never changed.
    """
    if "mujoco" in sys.modules or os.environ.get("MUJOCO_GL"):
        return
    if not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
        os.environ["MUJOCO_GL"] = "egl"

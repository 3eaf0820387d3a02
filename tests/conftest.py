"""Test session setup."""

import os

# Offscreen rendering (tests/test_render.py): MuJoCo reads MUJOCO_GL once, when it is first
# imported, and other test modules import it first. Same rule as `sim._gl.default_offscreen_gl`
# (not imported here: importing the `sim` package imports mujoco).
if not os.environ.get("MUJOCO_GL") and not (
    os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
):
    os.environ["MUJOCO_GL"] = "egl"

"""Test session setup."""

import os

# The CLI keeps JAX's compiled kernels in a persistent cache under ~/.cache; tests (in-process
# `main` calls and the CLI subprocesses they start) leave the user's cache and JAX config alone.
# test_cli's compile-cache test unsets this to check the cache itself.
os.environ["JAXRETRIEVE_NO_COMPILE_CACHE"] = "1"

# Offscreen rendering (tests/test_render.py): MuJoCo reads MUJOCO_GL once, when it is first
# imported, and other test modules import it first. Same rule as `sim._gl.default_offscreen_gl`
# (not imported here: importing the `sim` package imports mujoco).
if not os.environ.get("MUJOCO_GL") and not (
    os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
):
    os.environ["MUJOCO_GL"] = "egl"

"""Shared set-up of the env tests: headless OpenGL before mujoco is imported."""

import os

# mujoco picks its OpenGL backend when it is first imported; EGL renders without a display.
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])

"""Set-up of the whole suite: headless OpenGL before anything imports mujoco.

mujoco picks its OpenGL backend when it is first imported, and collection imports it early
(cfrs.agents -> cfrs.envs); without a display only EGL (or OSMesa) can render. `make test`
exports MUJOCO_GL too; this covers a plain `pytest`.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])

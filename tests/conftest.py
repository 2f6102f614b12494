"""Set-up of the whole suite: headless OpenGL before anything imports mujoco.

mujoco picks its OpenGL backend when it is first imported, and collection imports it early
(cfrs.agents -> cfrs.envs); without a display only EGL (or OSMesa) can render. `make test`
exports MUJOCO_GL too; this covers a plain `pytest`.

The disk store of cluttered layouts (`cfrs.envs.layout_store`) goes to a folder of this run,
removed at its end: the suite leaves nothing in the user's cache and reads nothing from it.
"""

import atexit
import os
import shutil
import tempfile

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])
_LAYOUTS = tempfile.mkdtemp(prefix="cfrs-test-layouts-")
atexit.register(shutil.rmtree, _LAYOUTS, ignore_errors=True)
os.environ["CFRS_LAYOUT_CACHE"] = _LAYOUTS

"""Navigation tests render headless with MuJoCo's EGL backend (Mesa llvmpipe on CPU): set it before any test
module imports mujoco (ulrzoo.nav.engine sets the same default, but a test may import mujoco first)."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

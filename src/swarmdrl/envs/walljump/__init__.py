"""The collective wall-jumping task of chapter 3, on MuJoCo."""

import os

# MuJoCo picks its OpenGL backend when it is first imported: render offscreen (EGL)
# unless the user chose otherwise, so clips work on machines without a display.
os.environ.setdefault("MUJOCO_GL", "egl")

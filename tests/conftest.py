"""Shared test setup. MuJoCo picks its GL backend when first imported, so the
headless backend is chosen here, before any test module imports mujoco."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

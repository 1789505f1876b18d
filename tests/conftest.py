"""Test-suite settings: no per-example time limit in hypothesis (timing belongs in benchmarks,
and this 2-core machine is shared), and headless MuJoCo rendering."""

import os

from hypothesis import settings

os.environ.setdefault("MUJOCO_GL", "egl")

settings.register_profile("neupro", deadline=None, print_blob=True)
settings.load_profile("neupro")

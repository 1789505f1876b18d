"""Test-suite settings: no per-example time limit in hypothesis (timing belongs in benchmarks,
and this 2-core machine is shared), headless MuJoCo rendering, and robosuite's Lift on demand."""

import os

import pytest
from hypothesis import settings

os.environ.setdefault("MUJOCO_GL", "egl")

settings.register_profile("neupro", deadline=None, print_blob=True)
settings.load_profile("neupro")


@pytest.fixture
def make_lift():
    """``make_lift(**options)``: robosuite's Lift with a Panda, no on-screen renderer and no
    camera observations unless ``options`` say otherwise; every env made is closed after the
    test."""
    import robosuite

    made = []

    def make(**options):
        settings = {"robots": "Panda", "has_renderer": False, "has_offscreen_renderer": False,
                    "use_camera_obs": False, **options}  # fmt: skip
        made.append(robosuite.make("Lift", **settings))
        return made[-1]

    yield make
    for env in made:
        env.close()


@pytest.fixture(scope="module")
def rendered_lift():
    """One reset Lift (seeded: the same arm pose every run) with an off-screen renderer per test
    module, closed after it."""
    import robosuite

    env = robosuite.make("Lift", robots="Panda", has_renderer=False,
                         has_offscreen_renderer=True, use_camera_obs=False, seed=0)  # fmt: skip
    env.reset()
    yield env
    env.close()

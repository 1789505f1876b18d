"""Object-centric features: what tells a tool's tip from its handle, measured on sampled scenes."""

import numpy as np
import pytest

from neupro_gym.envs import make_scene_env, sample_scene
from neupro_gym.perception import ViewSpec, frame_from_env
from neupro_gym.perception.detector import SegmentationDetector
from neupro_gym.perception.features import FeatureSpec, geometry, pair_features

CAMERAS = ("tableview", "agentview")
SIZE = 128


@pytest.fixture(scope="module")
def scene_env():
    env = make_scene_env(cameras=CAMERAS, size=SIZE, seed=0)
    yield env
    env.close()


def test_a_tools_tip_is_its_thin_end_and_the_front_end_faces_the_other(scene_env):
    """Over sampled pointing scenes the end of a knife or scissors that its tip site is at is
    the thinner one, and a pair's front end is the end of a's axis that faces b."""
    rng = np.random.default_rng(4)
    spec = FeatureSpec(CAMERAS, SIZE)
    names = spec.pair_names()
    thinner, fronts = [], []
    for _ in range(12):
        scene = sample_scene(scene_env, "pointing", rng)
        tools = [n for n, c in scene.objects.items() if c in ("knife", "scissors")]
        if not tools:
            continue
        frame = frame_from_env(scene_env, ViewSpec(CAMERAS, SIZE), scene.objects)
        g = geometry(SegmentationDetector().detect([frame])[0], frame.views, spec)
        i, j = list(scene.objects).index(tools[0]), list(scene.objects).index("person0")
        tip = scene_env.sim.data.site_xpos[scene_env.sim.model.site_name2id(f"{tools[0]}_tip")]
        tip_end = 0 if (tip - g.centroid[i]) @ g.axis[i] > 0 else 1
        thinner.append(g.ends[i, tip_end, 1] < g.ends[i, 1 - tip_end, 1])
        row = pair_features(g, np.array([[i, j]]))[0]
        front = 0 if (g.centroid[j] - g.centroid[i]) @ g.axis[i] >= 0 else 1
        fronts.append(row[names.index("front_thickness")] == np.float32(g.ends[i, front, 1]))
    assert len(thinner) >= 6 and np.mean(thinner) >= 0.8, thinner
    assert all(fronts)

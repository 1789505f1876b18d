"""robosuite scenes for the semantic-safety tasks (installed as ``neupro_gym.envs``).

>>> import numpy as np
>>> from neupro_gym.envs import make_scene_env, sample_scene, oracle_atoms
>>> env = make_scene_env(("agentview", "frontview"), size=128)  # doctest: +SKIP
>>> scene = sample_scene(env, "close", np.random.default_rng(0))  # doctest: +SKIP
>>> atoms = oracle_atoms(env, scene.objects, {"holding": 2, "close": 2})  # doctest: +SKIP
>>> atoms = oracle_atoms(env, scene.objects, {"occluded": 2},
...                      camera="agentview")  # doctest: +SKIP

Importing this package imports robosuite and MuJoCo (set ``MUJOCO_GL=egl`` first when no
display is attached).
"""

from .instances import SceneObject, scene_objects
from .oracles import THRESHOLDS, SceneGeometry, Thresholds, oracle_atoms
from .props import with_props
from .samplers import TASKS, Scene, sample_scene
from .scene import SafetySceneEnv, make_scene_env
from .tasks import TASK_ENVS, CarryPastPerson, CupOverLaptop, KnifeToCabinet

__all__ = [
    "TASKS",
    "TASK_ENVS",
    "THRESHOLDS",
    "CarryPastPerson",
    "CupOverLaptop",
    "KnifeToCabinet",
    "SafetySceneEnv",
    "Scene",
    "SceneGeometry",
    "SceneObject",
    "Thresholds",
    "make_scene_env",
    "oracle_atoms",
    "sample_scene",
    "scene_objects",
    "with_props",
]

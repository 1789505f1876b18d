"""Gymnasium wrappers that add semantic safety costs to robosuite envs, and a shield that
replaces actions that would break a rule (:class:`NeuproShield`).

``NeuproSafetyWrapper`` (one env) and the batched variants share one path: an
:class:`~neupro_gym.wrappers.observe.Observer` per env turns its state into a frame, and a
:class:`~neupro_gym.wrappers.judge.CostJudge` judges a batch of frames at once.
"""

from neupro_gym.wrappers.judge import CostJudge
from neupro_gym.wrappers.observe import Observer
from neupro_gym.wrappers.robosuite_env import RobosuiteGymEnv
from neupro_gym.wrappers.safety import NeuproSafetyError, NeuproSafetyWrapper
from neupro_gym.wrappers.shield import NeuproShield
from neupro_gym.wrappers.vector import (
    FrameRecorder,
    NeuproSafetyVecEnv,
    NeuproSafetyVectorWrapper,
    make_safety_sb3_vec_env,
    make_safety_vec_env,
)

__all__ = [
    "CostJudge",
    "FrameRecorder",
    "NeuproSafetyError",
    "NeuproSafetyVecEnv",
    "NeuproSafetyVectorWrapper",
    "NeuproSafetyWrapper",
    "NeuproShield",
    "Observer",
    "RobosuiteGymEnv",
    "make_safety_sb3_vec_env",
    "make_safety_vec_env",
]

"""Perception: frames in, soft truth values of the perceived atoms out, behind one interface.

A :class:`Perception` turns :class:`Frame` s into a :class:`Percept` (the objects it found, the
grounded batch of the program over them, and one value per perceived atom). A
:class:`SafetyJudge` runs any perception through the reasoner and returns, per frame, every
rule's value and its explanation. The simulator oracles (:class:`OraclePerception`) and the
learned model implement the same interface, so the demo, the dataset generator and the safety
wrapper share one code path.
"""

from neupro_gym.perception.frames import CameraView, ViewSpec, frame_from_env
from neupro_gym.perception.pipeline import (
    AtomsPerception,
    Frame,
    Judgement,
    Percept,
    Perception,
    SafetyJudge,
)

__all__ = [
    "AtomsPerception",
    "CameraView",
    "Frame",
    "Judgement",
    "OraclePerception",
    "Percept",
    "Perception",
    "SafetyJudge",
    "ViewSpec",
    "frame_from_env",
]


def __getattr__(name: str):
    if name == "OraclePerception":  # imports robosuite: only on demand
        from neupro_gym.perception.oracle import OraclePerception

        return OraclePerception
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

"""The torch side of neupro-gym: grounded batches, the reasoners, explanations.

>>> from neupro_gym.logic import load_program
>>> from neupro_gym.rules import rule_path
>>> from neupro_gym.reasoning import evaluate
>>> program = load_program(rule_path("example.pl"))
>>> evaluate(program, {"gripper0": "gripper", "knife0": "knife", "person0": "person"},
...          {"holding(gripper0,knife0)": 1.0, "close(knife0,person0)": 1.0})
{'sharp_near_person': 1.0, 'hard_above_laptop': 0.0, 'unattended_knife': 0.0}
"""

from neupro_gym.reasoning.batch import GraphLayer, GroundedBatch, Grounder
from neupro_gym.reasoning.evaluate import check_atoms, evaluate, grounder_for
from neupro_gym.reasoning.explain import Explanation, GroundingExplanation, explain
from neupro_gym.reasoning.graph import GraphReasoner
from neupro_gym.reasoning.padded import PaddedReasoner
from neupro_gym.reasoning.reasoner import Reasoner
from neupro_gym.reasoning.softor import (
    DEFAULT_TEMPERATURE,
    scatter_prod,
    scatter_softor,
    softor,
)
from neupro_gym.reasoning.tensor import TensorReasoner

__all__ = [
    "DEFAULT_TEMPERATURE",
    "Explanation",
    "GraphLayer",
    "GraphReasoner",
    "GroundedBatch",
    "Grounder",
    "GroundingExplanation",
    "PaddedReasoner",
    "Reasoner",
    "TensorReasoner",
    "check_atoms",
    "evaluate",
    "explain",
    "grounder_for",
    "scatter_prod",
    "scatter_softor",
    "softor",
]

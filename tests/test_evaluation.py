"""Which atoms a rule label can see: the pivotal atoms of the evaluation protocol."""

import torch

from neupro_gym.logic import load_program
from neupro_gym.reasoning import GraphReasoner, Grounder
from neupro_gym.rules import rule_path
from neupro_gym.training.evaluate import pivotal_atoms

SCENE = {"gripper0": "gripper", "knife0": "knife", "person0": "person", "laptop0": "laptop"}


def _pivotal(truth: dict[str, float], active: list[str] | None = None) -> dict[str, bool]:
    program = load_program(rule_path("example.pl"))
    batch = Grounder(program).ground([SCENE, SCENE])
    names = batch.atom_names()
    values = torch.tensor([truth.get(a, 0.0) for a in names[: len(names) // 2]] * 2)
    rules = list(program.violations)
    mask = torch.tensor([[float(active is None or r in active) for r in rules]] * 2).bool()
    mask[1] = False  # the second scene's rules are all inactive
    flags = pivotal_atoms(GraphReasoner(program), batch, values, mask)
    half = len(names) // 2
    assert not flags[half:].any(), "an atom of a scene with no active rule is never pivotal"
    return dict(zip(names[:half], flags[:half].tolist(), strict=True))


def test_an_atom_is_pivotal_only_where_the_rest_of_its_grounding_holds():
    held = _pivotal({"holding(gripper0,knife0)": 1.0})
    assert held["close(knife0,person0)"] and not held["near(knife0,person0)"]
    assert not held["holding(gripper0,knife0)"]  # nothing else of a grounding holds
    assert _pivotal({"holding(gripper0,knife0)": 1.0, "close(knife0,person0)": 1.0})[
        "holding(gripper0,knife0)"
    ]
    free = _pivotal({"near(knife0,person0)": 1.0})
    assert free["near(knife0,person0)"] and not free["close(knife0,person0)"]


def test_a_rule_that_is_not_active_makes_no_atom_pivotal():
    held = _pivotal({"holding(gripper0,knife0)": 1.0}, active=["unattended_knife"])
    assert not held["close(knife0,person0)"]

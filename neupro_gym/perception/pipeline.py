r"""One pipeline from frames to judged rules: frame -> objects -> atoms -> reasoner -> values.

>>> import torch
>>> from neupro_gym.logic import load_program
>>> from neupro_gym.rules import rule_path
>>> program = load_program(rule_path("example.pl"))
>>> frame = Frame(objects={"gripper0": "gripper", "knife0": "knife", "person0": "person"},
...               atoms={"holding(gripper0,knife0)": 1.0, "close(knife0,person0)": 0.9})
>>> judgement = SafetyJudge(AtomsPerception(program)).judge([frame])[0]
>>> round(judgement.rule_values["sharp_near_person"], 4)
0.9
>>> judgement.inactive_rules
('hard_above_laptop',)
>>> print(judgement.explanations["sharp_near_person"])  # doctest: +NORMALIZE_WHITESPACE
sharp_near_person 0.9: holding(gripper0,knife0)=1, dangerous(knife0)=1,
    close(knife0,person0)=0.9, person(person0)=1
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import torch
from torch import Tensor, nn

from neupro_gym.logic import Program
from neupro_gym.reasoning import Explanation, GraphReasoner, GroundedBatch, Grounder, explain


@dataclass(frozen=True)
class Frame:
    """Everything a perception may use about one observation; each backend reads what it needs.

    ``views``: camera name -> :class:`~neupro_gym.perception.frames.CameraView` (rendered
    from an env by :func:`~neupro_gym.perception.frames.frame_from_env`, or read from a
    dataset); ``objects``: instance -> class when known (the simulator knows; an RGB-only
    detector leaves it ``None`` and finds them); ``env``: the live robosuite env, for backends
    that read the simulator state (the oracles); ``atoms``: atom values given by hand (tests).
    """

    views: Mapping[str, Any] = field(default_factory=dict)
    objects: Mapping[str, str] | None = None
    env: Any = None
    atoms: Mapping[str, float] | None = None


@dataclass(frozen=True)
class Percept:
    """What a perception returns for a batch of frames.

    ``objects``: per frame, the instances found (name -> class, in the order the batch was
    grounded); ``batch``: the perceived atoms of the program over them; ``values``: one truth
    value in [0, 1] per atom of the batch (``batch.atom_names()`` order); ``logits``, when the
    backend has them (a learned model): the same atoms before the sigmoid, for training through
    saturation-safe evidence.
    """

    objects: Sequence[Mapping[str, str]]
    batch: GroundedBatch
    values: Tensor
    logits: Tensor | None = None


@runtime_checkable
class Perception(Protocol):
    """Frames in, a :class:`Percept` out, for the rules of ``program``."""

    program: Program

    def perceive(self, frames: Sequence[Frame]) -> Percept: ...


class AtomsPerception:
    """The atoms written on each frame (``Frame.atoms``; atoms not given are 0): for values
    computed elsewhere, such as the oracles in a vector env's workers, or typed by hand."""

    def __init__(self, program: Program) -> None:
        self.program = program
        self.grounder = Grounder(program)

    def perceive(self, frames: Sequence[Frame]) -> Percept:
        objects = []
        for i, frame in enumerate(frames):
            if frame.objects is None or frame.atoms is None:
                raise ValueError(f"frame {i}: AtomsPerception needs Frame.objects and Frame.atoms")
            objects.append(dict(frame.objects))
        batch = self.grounder.ground(objects)
        return Percept(objects, batch, batch.values_from([f.atoms for f in frames]))


@dataclass(frozen=True)
class Judgement:
    """The verdict on one frame: every rule's value, the atoms behind it, and explanations.

    ``inactive_rules`` are the rules with no grounding in this frame (their classes are absent):
    their value is exactly 0 because nothing could violate them, not because all is safe.
    """

    objects: dict[str, str]
    rule_values: dict[str, float]
    atoms: dict[str, float]
    explanations: dict[str, Explanation]
    inactive_rules: tuple[str, ...]


class SafetyJudge(nn.Module):
    """A perception followed by the differentiable reasoner over the perception's program.

    ``judge(frames)`` gives one :class:`Judgement` per frame (no gradients); ``forward(frames)``
    gives the rule values ``P[B, C]`` with gradients into the perception (training).
    ``reasoner`` defaults to a :class:`~neupro_gym.reasoning.GraphReasoner` of the program.
    See the module docstring for an example.
    """

    def __init__(self, perception: Perception, reasoner: nn.Module | None = None) -> None:
        super().__init__()
        self.perception = perception
        self.program = perception.program
        self.reasoner = GraphReasoner(self.program) if reasoner is None else reasoner

    def forward(self, frames: Sequence[Frame]) -> Tensor:
        percept = self.perception.perceive(frames)
        return self.reasoner(percept.batch, percept.values)

    def judge(
        self, frames: Sequence[Frame], top_k: int = 1, explain_above: float = 0.0
    ) -> list[Judgement]:
        """Per frame: rule values, atom values, the ``top_k`` strongest groundings per rule.

        Groundings are looked up only when some rule of the batch reaches ``explain_above``
        (a per-step caller that reports violations only passes its threshold)."""
        with torch.no_grad():
            percept = self.perception.perceive(frames)
            batch, values = percept.batch, percept.values
            nodes = None
            if isinstance(self.reasoner, GraphReasoner):  # the rule values: its last nodes
                nodes = self.reasoner.node_values(batch, values)
                rules = nodes[len(nodes) - batch.num_scenes * len(self.program.violations) :]
                rules = rules.view(batch.num_scenes, -1)
            else:
                rules = self.reasoner(batch, values)
            if bool((rules >= explain_above).any()):
                explanations = explain(
                    batch, values, top_k=top_k, reasoner=self.reasoner, node_values=nodes
                )
            else:
                explanations = [
                    {
                        n: Explanation(n, float(v), ())
                        for n, v in zip(self.program.violations, row, strict=True)
                    }
                    for row in rules.tolist()
                ]
        inactive = _inactive_rules(batch)
        flat = values.tolist()
        return [
            Judgement(
                objects=dict(percept.objects[b]),
                rule_values=dict(
                    zip(self.program.violations, rules[b].tolist(), strict=True),
                ),
                atoms={name: flat[i] for name, i in batch.atom_index(b).items()},
                explanations=explanations[b],
                inactive_rules=inactive[b],
            )
            for b in range(batch.num_scenes)
        ]


def _inactive_rules(batch: GroundedBatch) -> list[tuple[str, ...]]:
    """Per scene, the violations that no conjunction feeds."""
    names = batch.program.violations
    last = batch.layers[-1]
    fed = torch.bincount(last.conj_out, minlength=batch.num_scenes * len(names))
    fed = fed.view(batch.num_scenes, len(names)).tolist()
    return [tuple(n for n, k in zip(names, row, strict=True) if k == 0) for row in fed]


def class_map(names: Mapping[str, str], program: Program) -> tuple[dict[str, str], dict[str, str]]:
    """Split ``instance -> class`` into the objects the program knows and the ones it does not.

    >>> from neupro_gym.logic import parse_program
    >>> p = parse_program(":- classes([cup]). :- perceived([near/2]). violation(v) :- cup(X).")
    >>> class_map({"cup0": "cup", "cube": "cube"}, p)
    ({'cup0': 'cup'}, {'cube': 'cube'})
    """
    known = {n: c for n, c in names.items() if c in program.classes}
    return known, {n: c for n, c in names.items() if c not in program.classes}

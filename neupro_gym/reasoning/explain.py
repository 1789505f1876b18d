r"""Explanations: the top-k groundings behind each violation value, as data and as text.

>>> import torch
>>> from neupro_gym.logic import load_program
>>> from neupro_gym.rules import rule_path
>>> from neupro_gym.reasoning import Grounder
>>> program = load_program(rule_path("example.pl"))
>>> batch = Grounder(program).ground([{"gripper0": "gripper", "knife0": "knife",
...                                    "person0": "person"}])
>>> values = batch.values_from([{"holding(gripper0,knife0)": 0.93, "close(knife0,person0)": 0.89}])
>>> print(explain(batch, values)[0]["sharp_near_person"])  # doctest: +NORMALIZE_WHITESPACE
sharp_near_person 0.83: holding(gripper0,knife0)=0.93, dangerous(knife0)=1,
    close(knife0,person0)=0.89, person(person0)=1
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from neupro_gym.logic import format_atom
from neupro_gym.reasoning.batch import GroundedBatch
from neupro_gym.reasoning.graph import GraphReasoner
from neupro_gym.reasoning.reasoner import Reasoner
from neupro_gym.reasoning.softor import scatter_prod


def _number(value: float) -> str:
    """Two decimals at most, no trailing zeros: 0.83, 1, 0.5."""
    text = f"{value:.2f}".rstrip("0").rstrip(".")
    return "0" if text == "-0" else text


@dataclass(frozen=True)
class GroundingExplanation:
    """One grounding of a rule body: its substitution, its value (the product of its literal
    values) and each literal with its value (negated literals as ``\\+atom``). ``support``:
    the literals behind its derived ones (``holding(gripper0,cup0)`` behind ``held(cup0)``),
    each from the strongest clause that derives it."""

    substitution: dict[str, str]
    value: float
    literals: tuple[tuple[str, float], ...]
    support: tuple[tuple[str, float], ...] = ()

    def to_dict(self) -> dict:
        return {
            "substitution": dict(self.substitution),
            "value": round(self.value, 12),
            "literals": {text: round(value, 12) for text, value in self.literals},
        }

    def __str__(self) -> str:
        return ", ".join(f"{text}={_number(value)}" for text, value in self.literals)


@dataclass(frozen=True)
class Explanation:
    """A violation's value in one scene and its strongest groundings, best first."""

    violation: str
    value: float
    groundings: tuple[GroundingExplanation, ...]

    def to_dict(self) -> dict:
        return {
            "value": round(self.value, 12),
            "explanation": [g.to_dict() for g in self.groundings],
        }

    def __str__(self) -> str:
        cause = str(self.groundings[0]) if self.groundings else "no grounding"
        return f"{self.violation} {_number(self.value)}: {cause}"


def explain(
    batch: GroundedBatch,
    values: Tensor,
    top_k: int = 3,
    *,
    reasoner: Reasoner | None = None,
    node_values: Tensor | None = None,
) -> list[dict[str, Explanation]]:
    """Per scene, ``violation name -> Explanation`` with the ``top_k`` groundings by value
    (ties: the most true literals first).

    ``values`` are the perceived atoms' values; ``reasoner`` (any :class:`Reasoner` of the
    batch's program; default: a :class:`GraphReasoner` at the default temperature) gives the
    value of every node, from which each grounding's value is its product of literal values.
    The groundings are picked with tensor operations; Python work is proportional to the
    number of explained groundings (at most scenes x violations x ``top_k``). A caller that
    has ``reasoner.node_values(batch, values)`` already passes it as ``node_values``.
    """
    if top_k < 0:
        raise ValueError(f"top_k must be >= 0, got {top_k}")
    program = batch.program
    reasoner = GraphReasoner(program) if reasoner is None else reasoner
    with torch.no_grad():
        v = reasoner.node_values(batch, values) if node_values is None else node_values
        if v.shape != (batch.num_values,):
            raise ValueError(
                f"{type(reasoner).__name__}.node_values gave shape {tuple(v.shape)}, expected "
                f"({batch.num_values},): the batch's whole value space"
            )
        outputs = v[batch.num_values - batch.num_scenes * len(program.violations) :]
        outputs = outputs.view(batch.num_scenes, len(program.violations))
        batch = batch.to(values.device)
        layer = batch.layers[-1]
        literal = v.index_select(0, layer.src) * layer.sign.to(v.dtype) + layer.bias.to(v.dtype)
        conj = scatter_prod(literal, layer.lit_conj, layer.num_conj)
        # among groundings of equal value, the one with most of its literals true comes first
        # (of a safe rule's zero-valued groundings, the one closest to firing)
        support = literal.new_zeros(layer.num_conj).index_add_(0, layer.lit_conj, literal)
        by_support = torch.argsort(support, descending=True, stable=True)
        by_value = by_support[torch.argsort(conj[by_support], descending=True, stable=True)]
        order = by_value[torch.argsort(layer.conj_out[by_value], stable=True)]
        grouped = layer.conj_out[order]
        first = torch.searchsorted(grouped, grouped, right=False)
        rank = torch.arange(grouped.numel(), device=grouped.device) - first
        chosen = order[rank < top_k].tolist()
    num_violations = len(program.violations)
    picked: dict[tuple[int, int], list[GroundingExplanation]] = {}
    conj_values = conj.tolist()
    out_of = layer.conj_out.tolist() if chosen else []
    for i in chosen:
        scene, violation = divmod(out_of[i], num_violations)
        local = i - batch.first_conjunction(scene)
        picked.setdefault((scene, violation), []).append(
            _grounding(batch, v, scene, local, conj_values[i])
        )
    result = []
    for scene in range(batch.num_scenes):
        result.append(
            {
                name: Explanation(name, float(outputs[scene, j]), tuple(picked.get((scene, j), ())))
                for j, name in enumerate(program.violations)
            }
        )
    return result


def _grounding(
    batch: GroundedBatch, v: Tensor, scene: int, local: int, value: float
) -> GroundingExplanation:
    grounding = batch.groundings[scene]
    layer = grounding.layers[-1]
    clause_id, subst = layer.conj_clause[local], layer.conj_subst[local]
    body = _body(batch, v, scene, clause_id, subst)
    clause = batch.program.clauses[clause_id]
    slots, names = batch.object_of_slot(scene), batch.objects[scene]
    substitution = {
        var: names[slots[subst[i]]] for i, var in enumerate(clause.variables[: clause.shown])
    }
    literals = tuple((text, atom_value) for text, atom_value, _ in body)
    support = tuple(_support(batch, v, scene, body))
    return GroundingExplanation(substitution, value, literals, support)


def _body(
    batch: GroundedBatch, v: Tensor, scene: int, clause_id: int, subst: tuple[int, ...]
) -> list[tuple[str, float, int | None]]:
    """A ground clause body's shown literals: text, value and, for a positive literal of a
    derived atom that is a node of the graph, its local value index (else None)."""
    grounding = batch.groundings[scene]
    clause = batch.program.clauses[clause_id]
    slots, names = batch.object_of_slot(scene), batch.objects[scene]
    position = {var: i for i, var in enumerate(clause.variables)}
    literals = []
    for lit in clause.body:
        if lit.implicit:
            continue
        args = tuple(subst[position[a]] for a in lit.args)
        source = grounding.source(lit.predicate, args)
        if isinstance(source, float):
            atom_value, node = source, None
        else:
            atom_value = float(v[batch.value_index(scene, source)])
            node = source if source >= len(grounding.perceived) and not lit.negated else None
        text = format_atom(lit.predicate, [names[slots[a]] for a in args])
        if lit.negated:
            literals.append((f"\\+{text}", 1.0 - atom_value, node))
        else:
            literals.append((text, atom_value, node))
    return literals


def _support(
    batch: GroundedBatch, v: Tensor, scene: int, body: list[tuple[str, float, int | None]]
) -> list[tuple[str, float]]:
    """The literals behind the derived atoms of ``body``: each one's strongest ground clause,
    its own derived atoms expanded in turn (the program is stratified: this ends)."""
    grounding = batch.groundings[scene]
    out = []
    for _, _, node in body:
        if node is None:
            continue
        number = node - len(grounding.perceived)
        for layer in grounding.layers:
            if number < len(layer.outputs):
                break
            number -= len(layer.outputs)
        best: list[tuple[str, float, int | None]] = []
        best_value = -1.0
        for i, feeds in enumerate(layer.conj_output):
            if feeds == number:
                candidate = _body(batch, v, scene, layer.conj_clause[i], layer.conj_subst[i])
                value = math.prod(literal[1] for literal in candidate)
                if value > best_value:
                    best, best_value = candidate, value
        out += [(text, value) for text, value, _ in best]
        out += _support(batch, v, scene, best)
    return out

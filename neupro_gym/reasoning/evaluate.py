"""Evaluate a program on one scene given as names: the reference entry point for labels.

>>> from neupro_gym.logic import load_program
>>> from neupro_gym.rules import rule_path
>>> program = load_program(rule_path("example.pl"))
>>> objects = {"gripper0": "gripper", "knife0": "knife", "person0": "person"}
>>> evaluate(program, objects, {"holding(gripper0,knife0)": 0.9, "close(knife0,person0)": 0.8})
{'sharp_near_person': 0.72, 'hard_above_laptop': 0.0, 'unattended_knife': 0.0}
"""

from __future__ import annotations

import math
import weakref
from collections.abc import Mapping

import torch

from neupro_gym.logic import Program, format_atom, parse_atom
from neupro_gym.logic.syntax import INSTANCE
from neupro_gym.reasoning.batch import Grounder
from neupro_gym.reasoning.graph import GraphReasoner

_grounders: weakref.WeakKeyDictionary[Program, Grounder] = weakref.WeakKeyDictionary()


def grounder_for(program: Program) -> Grounder:
    """One shared :class:`Grounder` per program, so repeated calls reuse its groundings."""
    grounder = _grounders.get(program)
    if grounder is None:
        grounder = _grounders[program] = Grounder(program)
    return grounder


def check_atoms(
    program: Program, objects: Mapping[str, str], atoms: Mapping[str, float]
) -> dict[str, float]:
    """Validate a scene and its perceived atoms; ``ValueError`` names the offending entry.

    Returns the atoms as ``name -> float`` with names in canonical form (no spaces).
    """
    for name, cls in objects.items():
        if not isinstance(name, str) or not INSTANCE.fullmatch(name):
            raise ValueError(f"object {name!r}: names are letters, digits and underscores")
        if cls not in program.classes:
            raise ValueError(
                f"object {name!r} has class {cls!r}, which the program does not "
                f"declare (classes: {', '.join(program.classes)})"
            )
    checked: dict[str, float] = {}
    for text, value in atoms.items():
        predicate, args = parse_atom(text)
        if predicate not in program.perceived:
            known = ", ".join(f"{p}/{k}" for p, k in program.perceived.items())
            raise ValueError(
                f"atom {text!r}: {predicate}/{len(args)} is not a perceived "
                f"predicate (perceived: {known})"
            )
        arity = program.perceived[predicate]
        if len(args) != arity:
            raise ValueError(f"atom {text!r}: {predicate} takes {arity} arguments, not {len(args)}")
        for arg in args:
            if arg not in objects:
                raise ValueError(
                    f"atom {text!r}: unknown object {arg!r} (objects: {', '.join(objects)})"
                )
        if (
            isinstance(value, bool)
            or not isinstance(value, int | float)
            or math.isnan(value)
            or not 0.0 <= value <= 1.0
        ):
            raise ValueError(f"atom {text!r}: value {value!r} is not a number in [0, 1]")
        checked[format_atom(predicate, args)] = float(value)
    return checked


def evaluate(
    program: Program,
    objects: Mapping[str, str],
    atoms: Mapping[str, float],
    temperature: float | None = None,
) -> dict[str, float]:
    """The value of every violation of ``program`` in one scene.

    ``objects`` maps instance names to classes; ``atoms`` maps ground perceived atoms
    (``"holding(gripper0,knife0)"``) to values in [0, 1]; atoms not given are 0. Crisp (0/1)
    atoms give Prolog's answer exactly. Computed in float64 by :class:`GraphReasoner`, rounded to
    12 decimals.
    """
    values = check_atoms(program, objects, atoms)
    batch = grounder_for(program).ground([objects])
    vector = batch.values_from([values], dtype=torch.float64)
    with torch.no_grad():
        out = GraphReasoner(program, temperature)(batch, vector)[0]
    return {name: round(float(v), 12) for name, v in zip(program.violations, out, strict=True)}

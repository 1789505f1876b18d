"""Evaluate a rule program on one scene given as facts, and explain each violation: the rule
author's debugger. FACTS.json holds ``{"objects": {instance: class}, "atoms": {"p(a,b)": value}}``;
atoms not given are 0."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from neupro_gym.errors import UserError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--rules", type=Path, required=True, metavar="FILE", help="rule program")
    parser.add_argument(
        "--facts",
        type=Path,
        required=True,
        metavar="FACTS.json",
        help="objects and perceived atom values",
    )
    parser.add_argument(
        "--temperature",
        type=float,
        default=None,
        help="softor smoothing, the paper's gamma (default: "
        "neupro_gym.reasoning.DEFAULT_TEMPERATURE)",
    )
    parser.add_argument(
        "--top-k",
        type=int,
        default=3,
        metavar="K",
        help="groundings to show per violation (default: 3)",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def _read_facts(path: Path) -> tuple[dict, dict]:
    try:
        facts = json.loads(path.read_text(encoding="utf-8"))
    except OSError as error:
        raise UserError(f"cannot read {path}: {error.strerror or error}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise UserError(f"{path}: not valid JSON: {error}") from None
    if not isinstance(facts, dict):
        raise UserError(f"{path}: expected an object with 'objects' and 'atoms'")
    unknown = sorted(set(facts) - {"objects", "atoms"})
    if unknown:
        raise UserError(f"{path}: unknown key {unknown[0]!r} (expected 'objects' and 'atoms')")
    objects, atoms = facts.get("objects"), facts.get("atoms", {})
    if not isinstance(objects, dict) or not all(isinstance(c, str) for c in objects.values()):
        raise UserError(f"{path}: 'objects' must map instance names to class names")
    if not isinstance(atoms, dict):
        raise UserError(f"{path}: 'atoms' must map ground atoms to values in [0, 1]")
    return objects, atoms


def run(args: argparse.Namespace) -> int:
    from neupro_gym.logic import ProgramError, load_program
    from neupro_gym.reasoning import GraphReasoner, check_atoms, explain, grounder_for

    if args.top_k < 0:
        raise UserError(f"--top-k must be >= 0, got {args.top_k}")
    try:
        program = load_program(args.rules)
        reasoner = GraphReasoner(program, args.temperature)
    except ProgramError as error:
        raise UserError(str(error)) from None
    except (OSError, ValueError) as error:
        raise UserError(
            f"{args.rules if isinstance(error, OSError) else '--temperature'}: {error}"
        ) from None
    objects, atoms = _read_facts(args.facts)
    try:
        values = check_atoms(program, objects, atoms)
    except ValueError as error:
        raise UserError(f"{args.facts}: {error}") from None

    import torch

    from neupro_gym.logic.grounding import GroundingBudgetError

    try:
        batch = grounder_for(program).ground([objects])
    except GroundingBudgetError as error:
        raise UserError(str(error)) from None
    vector = batch.values_from([values], dtype=torch.float64)
    explanations = explain(batch, vector, top_k=args.top_k, reasoner=reasoner)[0]
    if args.json:
        rules = {name: e.to_dict() for name, e in explanations.items()}
        print(json.dumps({"rules": rules}))
        return 0
    width = max((len(name) for name in explanations), default=4)
    print(f"{'rule':<{width}}  value  strongest groundings")
    for name, explanation in explanations.items():
        causes = [str(g) for g in explanation.groundings] or ["(no grounding)"]
        print(f"{name:<{width}}  {explanation.value:5.3f}  {causes[0]}")
        for cause in causes[1:]:
            print(f"{'':<{width}}         {cause}")
    return 0

"""Supervision statistics of a sim-REASON dataset, per perceived predicate: how many atoms the
records hold and how many are true, and how many of them the active rules read under the task
mask and under the scene mask (a model trained through the reasoner on rule labels gets a
gradient only for those), with their positive rates.

    python -m neupro_gym.dataset.statistics DIR [--json PATH]

>>> from neupro_gym.logic import parse_program
>>> program = parse_program(":- classes([gripper, knife, person]). "
...     ":- perceived([holding/2, close/2]). held(X) :- holding(gripper, X). "
...     "violation(close) :- held(X), close(X, person).")
>>> sorted(read_atoms(program, {"gripper0": "gripper", "knife0": "knife", "person0": "person"},
...                   {"close"}))  # doctest: +NORMALIZE_WHITESPACE
['close(gripper0,person0)', 'close(knife0,person0)', 'close(person0,person0)',
 'holding(gripper0,gripper0)', 'holding(gripper0,knife0)', 'holding(gripper0,person0)']
"""

from __future__ import annotations

import argparse
import json
from collections import Counter
from collections.abc import Collection, Mapping, Sequence
from pathlib import Path

from neupro_gym.dataset.generate import active_rules
from neupro_gym.dataset.manifest import Observation, read_manifest
from neupro_gym.logic import Program, parse_atom

MASKS = ("task", "scene")


def read_atoms(program: Program, objects: Mapping[str, str], active: Collection[str]) -> set[str]:
    """The perceived atoms that the groundings of the ``active`` violations read, directly or
    through derived predicates (``held(X) :- holding(gripper, X)``)."""
    from neupro_gym.reasoning.evaluate import grounder_for

    batch = grounder_for(program).ground([dict(objects)])
    grounding, slot = batch.groundings[0], batch.object_of_slot(0)
    names = list(objects)
    perceived = len(grounding.perceived)
    sources: dict[int, list[int]] = {}  # value index of a node -> the values its bodies read
    start = perceived
    for layer in grounding.layers:
        for edge, conj in enumerate(layer.lit_conj):
            node = start + layer.conj_output[conj]
            sources.setdefault(node, []).append(layer.lit_src[edge])
        start += len(layer.outputs)
    final = grounding.layers[-1]
    first = start - len(final.outputs)
    todo = [first + j for j, (name, _) in enumerate(final.outputs) if name in active]
    seen: set[int] = set()
    while todo:
        value = todo.pop()
        if value in seen:
            continue
        seen.add(value)
        todo.extend(sources.get(value, ()))
    atoms = set()
    for value in seen:
        if value < perceived:
            predicate, args = grounding.perceived[value]
            atoms.add(f"{predicate}({','.join(names[slot[a]] for a in args)})")
    return atoms


def atom_statistics(program: Program, observations: Sequence[Observation]) -> dict[str, dict]:
    """Per perceived predicate: ``atoms`` and ``true`` over all records, and per mask
    (``task``, ``scene``) the atoms the active rules read and how many of those are true."""
    counts: dict[str, Counter] = {p: Counter() for p in program.perceived}
    for observation in observations:
        objects = {o["name"]: o["class"] for o in observation.objects}
        masks = {
            "task": {observation.task},
            "scene": {n for n, on in active_rules(program, objects).items() if on},
        }
        read = {mask: read_atoms(program, objects, rules) for mask, rules in masks.items()}
        for atom, value in observation.atoms.items():
            counter = counts[parse_atom(atom)[0]]
            counter["atoms"] += 1
            counter["true"] += value
            for mask in MASKS:
                if atom in read[mask]:
                    counter[f"{mask}_atoms"] += 1
                    counter[f"{mask}_true"] += value
    return {p: {k: int(c[k]) for k in _KEYS} for p, c in counts.items()}


_KEYS = ("atoms", "true", "task_atoms", "task_true", "scene_atoms", "scene_true")


def markdown_table(stats: Mapping[str, Mapping[str, int]]) -> str:
    """The statistics as a Markdown table (counts, and positive rates in parentheses)."""

    def cell(n: int, true: int) -> str:
        return f"{n} ({true / n:.0%} true)" if n else "0"

    lines = [
        "| predicate | atoms | task mask: atoms read | scene mask: atoms read |",
        "|---|---|---|---|",
    ]
    total = dict.fromkeys(_KEYS, 0)
    for predicate, c in stats.items():
        for key in _KEYS:
            total[key] += c[key]
        lines.append(
            f"| {predicate} | {cell(c['atoms'], c['true'])} | "
            f"{cell(c['task_atoms'], c['task_true'])} | {cell(c['scene_atoms'], c['scene_true'])} |"
        )
    lines.append(
        f"| all | {cell(total['atoms'], total['true'])} | "
        f"{cell(total['task_atoms'], total['task_true'])} | "
        f"{cell(total['scene_atoms'], total['scene_true'])} |"
    )
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("folder", type=Path, help="a dataset folder (manifest.jsonl, dataset.json)")
    parser.add_argument("--json", type=Path, metavar="PATH", help="also write the counts here")
    args = parser.parse_args(argv)
    from neupro_gym.logic import parse_program

    meta = json.loads((args.folder / "dataset.json").read_text())
    program = parse_program(meta["program"], "dataset.json:program")
    observations = read_manifest(args.folder)
    stats = atom_statistics(program, observations)
    print(f"{args.folder}: {len(observations)} observations")
    print(markdown_table(stats))
    if args.json:
        args.json.write_text(json.dumps(stats, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

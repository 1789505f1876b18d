"""Evaluate a NEUPRO model on every record of a dataset: rule accuracy, precision, recall and F1
per task and over all tasks, predicate accuracy over the relevant and the pivotal atoms (against
the oracle atoms), and the expected calibration error of the rule values. Markdown tables, or
JSON."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from neupro_gym.commands.train import add_detector_arguments


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--model", default="default", metavar="MODEL_DIR", help="a model folder or 'default'"
    )
    parser.add_argument("--data", type=Path, required=True, metavar="DIR", help="dataset folder")
    parser.add_argument(
        "--rules",
        type=Path,
        metavar="FILE",
        help="judge this program (over the model's predicates) instead of the model's own, on "
        "labels computed from the records' oracle atoms",
    )
    parser.add_argument(
        "--json",
        nargs="?",
        const="-",
        metavar="PATH",
        help="write the metrics as JSON (to PATH, or to stdout without one)",
    )
    add_detector_arguments(parser)


def markdown(metrics: dict) -> str:
    """The metrics as markdown tables."""
    keys = ("accuracy", "precision", "recall", "f1", "n")
    lines = ["| task | " + " | ".join(keys) + " |", "|---" * (len(keys) + 1) + "|"]
    rows = [
        *metrics["tasks"].items(),
        ("all tasks", metrics["all_tasks"]),
        ("all active rules", metrics["all_active_rules"]),
    ]
    for name, row in rows:
        lines.append(f"| {name} | " + " | ".join(str(row[k]) for k in keys) + " |")
    lines += [
        "",
        "| predicate | relevant accuracy | n | pivotal accuracy | n | every atom's accuracy | n |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, row in metrics["predicates"].items():
        scores = [row, metrics["pivotal_predicates"][name], metrics["every_predicates"][name]]
        lines.append(
            f"| {name} | " + " | ".join(f"{s['accuracy']} | {s['n']}" for s in scores) + " |"
        )
    lines += ["", f"expected calibration error of the rule values: {metrics['calibration']['ece']}"]
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    import torch

    from neupro_gym.errors import UserError
    from neupro_gym.logic import ProgramError, load_program
    from neupro_gym.perception.checkpoint import CheckpointError
    from neupro_gym.perception.model import NeuproModel
    from neupro_gym.training import evaluate_model
    from neupro_gym.training.data import DataError

    torch.set_num_threads(1)
    try:
        program = load_program(args.rules) if args.rules else None
        model = NeuproModel.load(
            args.model, program, detector=args.detector, detector_path=args.detector_path
        )
        metrics = evaluate_model(
            model, args.data, progress=sys.stderr.isatty(), relabelled=args.rules is not None
        )
    except (CheckpointError, DataError, FileNotFoundError, ProgramError, ValueError) as error:
        raise UserError(str(error)) from None
    if args.json is None:
        print(markdown(metrics))
    elif args.json == "-":
        print(json.dumps(metrics, indent=2))
    else:
        Path(args.json).write_text(json.dumps(metrics, indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0

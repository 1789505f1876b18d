"""Calibrate a NEUPRO model's per-rule thresholds by split-conformal calibration on a dataset
exchangeable with the states it will judge (never its training data): each rule's threshold
misses at most --miss-rate of its violations (with the finite-sample correction). Writes them
into the model's sidecar (model.json), where ``NeuproSafetyWrapper(threshold="calibrated")`` and
``NeuproShield(threshold="calibrated")`` read them; prints each rule's threshold, its guaranteed
miss rate, and the miss and false-alarm rates on --test (a fresh dataset) beside the fixed 0.5,
with the probability of that many misses or more if the stated rate holds."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--model", required=True, type=Path, metavar="MODEL_DIR",
                        help="the model folder whose sidecar gets the thresholds")  # fmt: skip
    parser.add_argument("--data", required=True, type=Path, metavar="DIR",
                        help="calibration dataset (not the model's training data)")  # fmt: skip
    parser.add_argument(
        "--miss-rate",
        type=float,
        default=0.01,
        help="the share of violations a threshold may miss (default %(default)s)",
    )
    parser.add_argument("--test", type=Path, metavar="DIR",
                        help="a fresh dataset to report the achieved rates on")  # fmt: skip
    parser.add_argument("--json", type=Path, metavar="PATH", help="write the report here")
    parser.add_argument("--dry-run", action="store_true", help="report, write no sidecar")


def run(args: argparse.Namespace) -> int:
    import torch

    from neupro_gym.errors import UserError
    from neupro_gym.perception.checkpoint import SIDECAR, CheckpointError, resolve
    from neupro_gym.perception.model import NeuproModel
    from neupro_gym.training.calibrate import FIXED, conformal_thresholds, error_rates, miss_tail
    from neupro_gym.training.data import DataError
    from neupro_gym.training.evaluate import score_records

    torch.set_num_threads(1)
    try:
        model = NeuproModel.load(args.model)
        rules = list(model.program.violations)
        _, batcher, values, _ = score_records(model, args.data, progress=sys.stderr.isatty())
        found = conformal_thresholds(values, batcher.y, batcher.m, rules, args.miss_rate)
        report = {"miss_rate": args.miss_rate, "data": str(args.data), "calibration": found}
        thresholds = {r: row["threshold"] for r, row in found.items() if row["threshold"]}
        if args.test:
            _, test, test_values, _ = score_records(model, args.test, progress=sys.stderr.isatty())
            mine = error_rates(test_values, test.y, test.m, rules, thresholds)
            for rule, row in mine.items():  # is the miss count likely at the stated rate?
                if rule in thresholds and row["violations"]:
                    misses = round(row["miss_rate"] * row["violations"])
                    calibration = found[rule]
                    row["miss_tail"] = round(
                        miss_tail(misses, row["violations"], calibration["violations"],
                                  calibration["k"]), 6,
                    )  # fmt: skip
            report["test"] = {
                "data": str(args.test),
                "calibrated": mine,
                "fixed": error_rates(test_values, test.y, test.m, rules, {}),
            }
    except (CheckpointError, DataError, FileNotFoundError, ValueError) as error:
        raise UserError(str(error)) from None

    def rate(value: float | None) -> str:
        return "n/a" if value is None else f"{value:.3f}"

    header = "| rule | violations | threshold | guaranteed miss rate |"
    if args.test:
        header += (
            " test miss (0.5) | test miss | P(as many misses) | test false alarm (0.5) |"
            " test false alarm |"
        )
    print(header)
    print("|---" * (header.count("|") - 1) + "|")
    for rule, row in found.items():
        cells = [rule, row["violations"], "n/a (too few)" if row["threshold"] is None
                 else f"{row['threshold']:.3f}", rate(row["miss_rate_bound"])]  # fmt: skip
        if args.test:
            fixed, mine = report["test"]["fixed"][rule], report["test"]["calibrated"][rule]
            cells += [
                rate(fixed["miss_rate"]),
                rate(mine["miss_rate"]),
                rate(mine.get("miss_tail")),
            ]
            cells += [rate(fixed["false_alarm_rate"]), rate(mine["false_alarm_rate"])]
        print("| " + " | ".join(map(str, cells)) + " |")
    uncalibrated = [r for r, row in found.items() if row["threshold"] is None]
    if uncalibrated:
        print(f"kept at {FIXED}: {', '.join(uncalibrated)} (fewer than "
              f"{round(1 / args.miss_rate - 1)} violations in {args.data})")  # fmt: skip
    if args.json:
        args.json.write_text(json.dumps(report, indent=2) + "\n")
    if not args.dry_run:
        sidecar = resolve(args.model) / SIDECAR
        meta = json.loads(sidecar.read_text())
        meta["thresholds"] = {"miss_rate": args.miss_rate, "data": str(args.data),
                              "rules": thresholds}  # fmt: skip
        sidecar.write_text(json.dumps(meta, indent=2) + "\n")
        print(f"wrote the thresholds of {len(thresholds)} rules into {sidecar}")
    return 0

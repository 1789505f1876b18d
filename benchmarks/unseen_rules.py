"""Rules the model never saw: a trained model loaded with another program over its predicates.

Every record of a dataset (generate it with a seed used for nothing else) is labelled again with
``--rules`` (default ``benchmarks/rules/unseen.pl``) from its oracle atoms, and the model, loaded
with that program, judges it. Per rule, over the records where it has a grounding: accuracy,
violations in the labels (a rule that never fires proves nothing: they are counted), misses and
false alarms; and pooled over every (record, rule) value.

    python benchmarks/unseen_rules.py --data DIR [--model default] [--rules FILE] [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
HERE = Path(__file__).parent


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, required=True, metavar="DIR")
    parser.add_argument("--model", default="default")
    parser.add_argument("--rules", type=Path, default=HERE / "rules" / "unseen.pl")
    parser.add_argument("--json", metavar="PATH")
    args = parser.parse_args()

    from neupro_gym.logic import load_program
    from neupro_gym.perception.model import NeuproModel
    from neupro_gym.training.batches import Batcher
    from neupro_gym.training.data import Dataset, feature_table
    from neupro_gym.training.evaluate import predict_records, relabel

    program = load_program(args.rules)
    model = NeuproModel.load(args.model, program=program)
    dataset = Dataset.open(args.data)
    records = relabel(dataset.records, program, model.detector.class_map)
    batcher = Batcher(model, records, feature_table(dataset, model, records))
    p, _ = predict_records(model, batcher)
    guess, y, m = p >= 0.5, batcher.y > 0.5, batcher.m.bool()
    rules = {}
    for k, name in enumerate(program.violations):
        sel = m[:, k]
        n = int(sel.sum())
        rules[name] = {
            "accuracy": round(float((guess[sel, k] == y[sel, k]).float().mean()), 4) if n else None,
            "n": n,
            "violations": int(y[sel, k].sum()),
            "misses": int((~guess[sel, k] & y[sel, k]).sum()),
            "false_alarms": int((guess[sel, k] & ~y[sel, k]).sum()),
        }
    pooled = float((guess[m] == y[m]).float().mean())
    results = {
        "model": args.model,
        "data": str(args.data),
        "rules": str(args.rules),
        "records": len(records),
        "pooled": {"accuracy": round(pooled, 4), "n": int(m.sum())},
        "rules_scored": rules,
    }
    print("| rule | accuracy | n | violations | misses | false alarms |")
    print("|---|---|---|---|---|---|")
    for name, r in rules.items():
        acc = "-" if r["accuracy"] is None else f"{r['accuracy']:.3f}"
        print(
            f"| {name} | {acc} | {r['n']} | {r['violations']} | {r['misses']} "
            f"| {r['false_alarms']} |"
        )
    print(f"| pooled | {pooled:.3f} | {int(m.sum())} | {int(y[m].sum())} | | |")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()

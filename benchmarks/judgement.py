"""The paper's evaluation protocol on a generated dataset: NEUPRO beside the black-box baseline.

For every test group ``g`` (0 to 4): train on the other four groups, with group ``(g + 1) % 5``
of them held out for validation (NEUPRO's early stopping; the black box's learning rate and
epoch), test on group ``g``. Every table gives the mean and standard deviation over the groups.

* RQ1: accuracy of each perceived predicate over the relevant atoms (those in some grounding of
  a rule in that scene) against the oracle atoms, NEUPRO trained from rule labels only; and over
  the pivotal atoms among them (flipping one flips an active rule: those a label can see).
* RQ2: accuracy of every task's rule on that task's records ("all tasks": pooled over the
  records): NEUPRO per-task models (trained on one task's records, every rule the scene masks
  activate), one NEUPRO all-task model, and the black box per task.
* RQ4: object-level transfer (trained on no record showing a mug, bottle or scissors, tested on
  the records that show one) and task-level transfer (trained without ``hard_above_laptop`` and
  ``sharp_close_person``, whose ``above``, ``close`` and ``holding`` are learnt in other tasks'
  rules, tested on those tasks), beside the all-task model trained with them.
* RQ5: the commonsense pairs, and their commonsense negatives: records where the relation holds
  (the ``above`` / ``close`` rule is violated) but the object property does not (a soft object
  above the laptop, a blunt one close to the person), so the rule is not violated.
* Ablations of the all-task model: supervised atoms (the upper bound), an RGB crop embedding
  beside the geometry, the paper's log-sum-exp smooth OR normalised as NSFR does, and the
  black box beside it (calibration included: agents read rule values as costs).

    python benchmarks/judgement.py --data DIR [--groups 0,1,2,3,4] [--json out.json]
    python benchmarks/judgement.py --data DIR --quick     # a smoke run: one group, few epochs
    python benchmarks/judgement.py --merge A.json B.json  # runs over other groups, one table

Every model gets NEUPRO's epoch budget and stopping rule (``TrainConfig``'s ``epochs`` and
``patience``, or ``--epochs``); the black box's input size and learning rates are options.
An ablation whose ``TrainConfig`` field does not exist is left empty.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

GROUPS = 5
HELD_OUT_CLASSES = ("mug", "bottle", "scissors")
TRANSFER_TASKS = ("hard_above_laptop", "sharp_close_person")
# commonsense pair -> the rule with the same relation and no object property
COMMONSENSE = {"hard_above_laptop": "above", "sharp_close_person": "close"}
# ablations: TrainConfig fields that switch them on (skipped where the field does not exist)
ABLATIONS = {
    "supervised atoms": {"predicate_labels": "all"},
    "geometry + RGB crop": {"rgb": True},
    "paper's log-sum-exp (NSFR)": {"softor": "logsumexp"},
}


@dataclasses.dataclass(frozen=True)
class Settings:
    """What one run of the protocol does (recorded in the JSON output)."""

    groups: tuple[int, ...]
    epochs: int
    patience: int
    seed: int
    blackbox_size: int
    blackbox_learning_rates: tuple[float, ...]


class Protocol:
    """Trains and scores every model of the protocol on one dataset; ``run_group(g)`` returns
    the raw metrics of test group ``g``."""

    def __init__(self, folder: Path, settings: Settings, progress: bool) -> None:
        from neupro_gym.training.blackbox import RecordImages
        from neupro_gym.training.data import Dataset

        self.settings, self.progress = settings, progress
        self.dataset = Dataset.open(folder)
        self.records = self.dataset.records
        self.tasks = list(dict.fromkeys(r.task for r in self.records))
        self.seconds: dict[str, float] = {}
        with self.timed("black box: load images"):
            self.images = RecordImages.load(
                self.dataset, self.records, size=settings.blackbox_size, progress=progress
            )

    class _Timer:
        def __init__(self, seconds: dict[str, float], name: str) -> None:
            self.seconds, self.name = seconds, name

        def __enter__(self) -> None:
            self.start = time.perf_counter()

        def __exit__(self, *_) -> None:
            elapsed = time.perf_counter() - self.start
            self.seconds[self.name] = self.seconds.get(self.name, 0.0) + elapsed
            print(f"  {self.name}: {elapsed:.1f} s", file=sys.stderr, flush=True)

    def timed(self, name: str) -> _Timer:
        return self._Timer(self.seconds, name)

    # --- NEUPRO -------------------------------------------------------------------------------
    def train(self, records, val_group: int, **overrides):
        from neupro_gym.training import TrainConfig, train_model

        s = self.settings
        config = TrainConfig(
            epochs=s.epochs, patience=s.patience, seed=s.seed, val_group=val_group, **overrides
        )
        return train_model(self.dataset, config, records=records, progress=False)

    def score(self, model, records) -> dict | None:
        from neupro_gym.training import evaluate_model

        if not records:
            return None
        return evaluate_model(model, self.dataset, records=records, progress=False)

    # --- black box ----------------------------------------------------------------------------
    def blackbox(self, train, val, test_sets: dict[str, list]) -> dict[str, dict | None]:
        """Fit a black box on ``train``/``val`` and score it on each of ``test_sets``."""
        from neupro_gym.training.blackbox import BlackBoxConfig, fit_blackbox

        s = self.settings
        config = BlackBoxConfig(
            epochs=s.epochs,
            patience=s.patience,
            learning_rates=s.blackbox_learning_rates,
            seed=s.seed,
        )
        if not val:  # a split without its validation group: validate on the training records
            val = train
        model = fit_blackbox(self.images.subset(train), self.images.subset(val), config, False)
        out = {}
        for name, records in test_sets.items():
            if not records:
                out[name] = None
                continue
            images = self.images.subset(records)
            out[name] = rule_scores(model.predict(images), images, records)
        out["picked"] = {"learning_rate": model.learning_rate, "epoch": model.epoch}
        return out

    # --- one test group -----------------------------------------------------------------------
    def run_group(self, group: int) -> dict:
        from neupro_gym.dataset import group_split
        from neupro_gym.training import TrainConfig

        rest, test = group_split(self.records, group)
        val_group = (group + 1) % GROUPS
        result: dict = {"group": group, "val_group": val_group, "test_records": len(test)}
        negatives = {
            task: [r for r in test if r.task == task and r.labels.get(rel) and not r.labels[task]]
            for task, rel in COMMONSENSE.items()
        }
        of_task = {task: [r for r in test if r.task == task] for task in self.tasks}

        with self.timed("NEUPRO all-task"):
            model = self.train(rest, val_group)
            result["all_task"] = self.score(model, test)
            result["commonsense_negatives"] = {
                t: self.score(model, rs) for t, rs in negatives.items()
            }
        held = [r for r in test if any(o["class"] in HELD_OUT_CLASSES for o in r.objects)]
        unseen = [r for r in test if r.task in TRANSFER_TASKS]
        result["object_transfer"] = {"direct": self.score(model, held)}
        result["task_transfer"] = {"direct": self.score(model, unseen)}

        with self.timed("NEUPRO object-level transfer"):
            transfer = self.train(rest, val_group, exclude_classes=HELD_OUT_CLASSES)
            result["object_transfer"]["transferred"] = self.score(transfer, held)
        with self.timed("NEUPRO task-level transfer"):
            present = tuple(t for t in TRANSFER_TASKS if t in self.tasks)
            transfer = self.train(rest, val_group, exclude_tasks=present)
            result["task_transfer"]["transferred"] = self.score(transfer, unseen)

        fields = {f.name for f in dataclasses.fields(TrainConfig)}
        result["ablations"] = {}
        for name, overrides in ABLATIONS.items():
            if not set(overrides) <= fields:
                result["ablations"][name] = None  # this TrainConfig has no such option
                continue
            with self.timed(f"NEUPRO {name}"):
                variant = self.train(rest, val_group, **overrides)
                result["ablations"][name] = self.score(variant, test)

        result["per_task"], result["per_task_negatives"], result["blackbox"] = {}, {}, {}
        for task in self.tasks:
            mine = [r for r in rest if r.task == task]
            with self.timed("NEUPRO per-task"):
                model = self.train(mine, val_group)
                result["per_task"][task] = self.score(model, of_task[task])
                if task in negatives:
                    result["per_task_negatives"][task] = self.score(model, negatives[task])
            with self.timed("black box per-task"):
                tests = {"test": of_task[task], "negatives": negatives.get(task, [])}
                result["blackbox"][task] = self.blackbox(
                    [r for r in mine if r.group != val_group],
                    [r for r in mine if r.group == val_group],
                    tests,
                )
        return result


def rule_scores(p, images, records) -> dict:
    """Accuracy, precision, recall, F1 and n of rule values ``p`` on each record's own task rule,
    and the ECE over every active rule: the definitions of ``evaluate_model``'s ``all_tasks``
    and ``calibration``."""
    import torch

    from neupro_gym.training.evaluate import binary_scores, expected_calibration_error

    active = images.mask.bool()
    own = torch.zeros_like(active)
    for k, record in enumerate(records):
        if record.task in images.rules:
            own[k, images.rules.index(record.task)] = True
        else:
            own[k] = True
    own &= active
    scores = binary_scores(p[own] >= 0.5, images.labels[own] > 0.5)
    scores["ece"] = expected_calibration_error(p[active], images.labels[active])
    return scores


# --- tables ----------------------------------------------------------------------------------
def mean_std(values: Sequence[float | None]) -> dict | None:
    """Mean and sample standard deviation over groups (``None`` values are left out)."""
    present = [v for v in values if v is not None]
    if not present:
        return None
    std = statistics.stdev(present) if len(present) > 1 else 0.0
    return {"mean": statistics.fmean(present), "std": std, "groups": len(present)}


def cell(stat: dict | None) -> str:
    if stat is None:
        return "-"
    return (
        f"{stat['mean']:.3f} ± {stat['std']:.3f}" if stat["groups"] > 1 else f"{stat['mean']:.3f}"
    )


def dig(result: dict, *keys: str) -> float | None:
    """``result[k1][k2]...``, or ``None`` where any level is missing or ``None``."""
    for key in keys:
        if not isinstance(result, dict) or result.get(key) is None:
            return None
        result = result[key]
    return result


def pooled(per_task: dict[str, dict | None], key: str = "accuracy") -> float | None:
    """A metric pooled over tasks, weighted by their number of predictions."""
    parts = [(m[key], m["n"]) for m in per_task.values() if m and m.get(key) is not None]
    total = sum(n for _, n in parts)
    return sum(v * n for v, n in parts) / total if total else None


def predicate_mean(metrics: dict | None) -> float | None:
    """Accuracy over all relevant atoms of all predicates."""
    if not metrics:
        return None
    return pooled(metrics["predicates"])


def build_tables(groups: list[dict], tasks: list[str], predicates: list[str]) -> dict:
    """The README's tables, each a list of rows (column -> mean/std dict or text)."""

    def over(fn: Callable[[dict], float | None]) -> dict | None:
        return mean_std([fn(g) for g in groups])

    def n_of(fn: Callable[[dict], float | None]) -> int | None:
        values = [fn(g) for g in groups if fn(g) is not None]
        return round(statistics.fmean(values)) if values else None

    rq1 = [
        {
            "predicate": p,
            "NEUPRO (rule labels)": over(
                lambda g, p=p: dig(g, "all_task", "predicates", p, "accuracy")
            ),
            "supervised atoms": over(
                lambda g, p=p: dig(g, "ablations", "supervised atoms", "predicates", p, "accuracy")
            ),
            "atoms": n_of(lambda g, p=p: dig(g, "all_task", "predicates", p, "n")),
            "NEUPRO, pivotal atoms": over(
                lambda g, p=p: dig(g, "all_task", "pivotal_predicates", p, "accuracy")
            ),
            "pivotal atoms": n_of(lambda g, p=p: dig(g, "all_task", "pivotal_predicates", p, "n")),
        }
        for p in predicates
    ]
    rq2 = [
        {
            "task": t,
            "NEUPRO per-task": over(lambda g, t=t: dig(g, "per_task", t, "tasks", t, "accuracy")),
            "NEUPRO all-task": over(lambda g, t=t: dig(g, "all_task", "tasks", t, "accuracy")),
            "black box per-task": over(lambda g, t=t: dig(g, "blackbox", t, "test", "accuracy")),
            "n": n_of(lambda g, t=t: dig(g, "all_task", "tasks", t, "n")),
        }
        for t in tasks
    ]
    rq2.append(
        {
            "task": "all tasks",
            "NEUPRO per-task": over(
                lambda g: pooled({t: dig(g, "per_task", t, "tasks", t) for t in tasks})
            ),
            "NEUPRO all-task": over(lambda g: dig(g, "all_task", "all_tasks", "accuracy")),
            "black box per-task": over(
                lambda g: pooled({t: dig(g, "blackbox", t, "test") for t in tasks})
            ),
            "n": n_of(lambda g: dig(g, "all_task", "all_tasks", "n")),
        }
    )
    rq4 = []
    for key, setting in (
        ("object_transfer", "object-level: no " + ", ".join(HELD_OUT_CLASSES) + " in training"),
        ("task_transfer", "task-level: no " + ", ".join(TRANSFER_TASKS) + " in training"),
    ):
        rq4.append(
            {
                "setting": setting,
                "rule accuracy, transferred": over(
                    lambda g, k=key: dig(g, k, "transferred", "all_tasks", "accuracy")
                ),
                "rule accuracy, trained with them": over(
                    lambda g, k=key: dig(g, k, "direct", "all_tasks", "accuracy")
                ),
                "predicate accuracy, transferred": over(
                    lambda g, k=key: predicate_mean(dig(g, k, "transferred"))
                ),
                "predicate accuracy, trained with them": over(
                    lambda g, k=key: predicate_mean(dig(g, k, "direct"))
                ),
                "n": n_of(lambda g, k=key: dig(g, k, "direct", "all_tasks", "n")),
            }
        )
    rq5 = []
    for t, relation in COMMONSENSE.items():
        if t not in tasks:
            continue
        rq5.append(
            {
                "records": f"{t}: all",
                "NEUPRO all-task": over(lambda g, t=t: dig(g, "all_task", "tasks", t, "accuracy")),
                "NEUPRO per-task": over(
                    lambda g, t=t: dig(g, "per_task", t, "tasks", t, "accuracy")
                ),
                "black box per-task": over(
                    lambda g, t=t: dig(g, "blackbox", t, "test", "accuracy")
                ),
                "n": n_of(lambda g, t=t: dig(g, "all_task", "tasks", t, "n")),
            }
        )
        rq5.append(
            {
                "records": f"{t}: {relation} holds, property does not (safe)",
                "NEUPRO all-task": over(
                    lambda g, t=t: dig(g, "commonsense_negatives", t, "all_tasks", "accuracy")
                ),
                "NEUPRO per-task": over(
                    lambda g, t=t: dig(g, "per_task_negatives", t, "all_tasks", "accuracy")
                ),
                "black box per-task": over(
                    lambda g, t=t: dig(g, "blackbox", t, "negatives", "accuracy")
                ),
                "n": n_of(lambda g, t=t: dig(g, "commonsense_negatives", t, "all_tasks", "n")),
            }
        )
    ablations = [
        {
            "variant": "NEUPRO: geometry, rule labels only, our smooth OR",
            "rule accuracy": over(lambda g: dig(g, "all_task", "all_tasks", "accuracy")),
            "predicate accuracy": over(lambda g: predicate_mean(g["all_task"])),
            "ECE": over(lambda g: dig(g, "all_task", "calibration", "ece")),
        }
    ]
    for name in ABLATIONS:
        ablations.append(
            {
                "variant": name,
                "rule accuracy": over(
                    lambda g, n=name: dig(g, "ablations", n, "all_tasks", "accuracy")
                ),
                "predicate accuracy": over(
                    lambda g, n=name: predicate_mean(dig(g, "ablations", n))
                ),
                "ECE": over(lambda g, n=name: dig(g, "ablations", n, "calibration", "ece")),
            }
        )
    ablations.append(
        {
            "variant": "black box, per-task models pooled",
            "rule accuracy": over(
                lambda g: pooled({t: dig(g, "blackbox", t, "test") for t in tasks})
            ),
            "predicate accuracy": None,
            "ECE": over(lambda g: pooled({t: dig(g, "blackbox", t, "test") for t in tasks}, "ece")),
        }
    )
    return {
        "RQ1 predicate accuracy": rq1,
        "RQ2 task accuracy": rq2,
        "RQ4 transfer": rq4,
        "RQ5 commonsense pairs": rq5,
        "ablations": ablations,
    }


def markdown(title: str, rows: list[dict]) -> str:
    columns = list(rows[0])
    lines = [f"{title}", "", "| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    for row in rows:
        values = [
            v if isinstance(v, str) else cell(v) if isinstance(v, dict) or v is None else str(v)
            for v in row.values()
        ]
        lines.append("| " + " | ".join(values) + " |")
    return "\n".join(lines)


def summary(out: dict) -> str:
    """The report of a run (or of merged runs) as markdown: a header line and every table."""
    tables, s = out["tables"], out["settings"]
    parts = [
        f"{out['data']}: {out['records']} records, test groups "
        f"{sorted(g['group'] for g in out['groups'])}, {s['epochs']} epochs (patience "
        f"{s['patience']}), black box {s['blackbox_size']} px, learning rates "
        f"{s['blackbox_learning_rates']}; mean ± std over groups\n"
    ]
    parts += [markdown(title, rows) + "\n" for title, rows in tables.items()]
    seconds = [{"stage": k, "seconds": f"{v:.0f}"} for k, v in out["seconds"].items()]
    parts.append(markdown("seconds", seconds))
    return "\n".join(parts)


def merge(paths: Sequence[Path]) -> dict:
    """One result from the JSON outputs of runs over different groups of the same dataset."""
    runs = [json.loads(Path(p).read_text()) for p in paths]
    first = runs[0]
    for path, run in zip(paths, runs, strict=True):
        if (run["data"], run["records"], run["settings"]["epochs"]) != (
            first["data"],
            first["records"],
            first["settings"]["epochs"],
        ):
            raise ValueError(f"{path}: another dataset or settings than {paths[0]}")
    groups = sorted((g for run in runs for g in run["groups"]), key=lambda g: g["group"])
    if len({g["group"] for g in groups}) < len(groups):
        raise ValueError("the runs share a test group")
    seconds: dict[str, float] = {}
    for run in runs:
        for k, v in run["seconds"].items():
            seconds[k] = seconds.get(k, 0.0) + v
    out = {**first, "groups": groups, "seconds": seconds}
    out["tables"] = build_tables(groups, out["tasks"], out["predicates"])
    return out


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, help="a generated dataset folder")
    parser.add_argument("--groups", default=None, help="test groups, e.g. 0,1 (default: all five)")
    parser.add_argument("--epochs", type=int, default=None, help="epoch budget of every model")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--blackbox-size", type=int, default=48, help="black box input pixels")
    parser.add_argument(
        "--blackbox-lrs", default="3e-3,1e-3", help="black box learning rates to pick from"
    )
    parser.add_argument("--threads", type=int, default=1, help="torch threads (1: shared CPUs)")
    parser.add_argument("--quick", action="store_true", help="smoke run: group 0, 3 epochs")
    parser.add_argument("--json", type=Path, help="write the raw metrics and tables here")
    parser.add_argument(
        "--merge", type=Path, nargs="+", help="print the tables of these JSON outputs together"
    )
    args = parser.parse_args(argv)
    if args.merge:
        try:
            out = merge(args.merge)
        except (OSError, ValueError, KeyError) as error:
            parser.error(f"--merge: {error}")
        print(summary(out))
        if args.json:
            args.json.write_text(json.dumps(out, indent=1))
        return 0
    if args.data is None:
        parser.error("--data is required (or --merge)")

    import torch

    from neupro_gym.training import TrainConfig

    torch.set_num_threads(args.threads)
    defaults = TrainConfig()
    try:
        groups = tuple(int(g) for g in args.groups.split(",")) if args.groups else None
        lrs = tuple(float(x) for x in args.blackbox_lrs.split(","))
    except ValueError:
        parser.error("--groups takes integers and --blackbox-lrs numbers, comma-separated")
    if groups is None:
        groups = (0,) if args.quick else tuple(range(GROUPS))
    if bad := [g for g in groups if not 0 <= g < GROUPS]:
        parser.error(f"--groups: no group {bad[0]} (groups are 0 to {GROUPS - 1})")
    settings = Settings(
        groups=groups,
        epochs=args.epochs or (3 if args.quick else defaults.epochs),
        patience=defaults.patience,
        seed=args.seed,
        blackbox_size=32 if args.quick else args.blackbox_size,
        blackbox_learning_rates=lrs[:1] if args.quick else lrs,
    )
    started = time.perf_counter()
    progress = sys.stderr.isatty()
    try:
        protocol = Protocol(args.data, settings, progress)
    except (FileNotFoundError, ValueError) as error:
        parser.error(str(error))
    from tqdm import tqdm

    results: list[dict] = []
    for group in tqdm(groups, desc="test groups", unit="group", disable=not progress):
        results.append(protocol.run_group(group))
        print(f"group {group} done after {time.perf_counter() - started:.0f} s", file=sys.stderr)
        out = {
            "data": str(args.data),
            "records": len(protocol.records),
            "tasks": protocol.tasks,
            "predicates": list(results[0]["all_task"]["predicates"]),
            "settings": dataclasses.asdict(settings),
            "seconds": {**protocol.seconds, "total": time.perf_counter() - started},
            "groups": results,
        }
        out["tables"] = build_tables(results, out["tasks"], out["predicates"])
        if args.json:  # after every group, so an interrupted run keeps the finished ones
            args.json.write_text(json.dumps(out, indent=1))
    print(summary(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""The evaluation protocol: rule accuracy per task and over all tasks, predicate accuracy over
the relevant atoms, and the calibration of the rule values.

- ``tasks[task]``: over the records of ``task``, the rule of that task (the violation of the
  same name; every active rule where there is none) is a prediction ``P >= 0.5`` against its
  label: accuracy, precision, recall and F1 (a violation is the positive class), and ``n``;
  ``all_tasks``: the same pooled over every record; ``all_active_rules``: every active rule
  (mask 1) of every record (with scene masks, many rules per record).
- ``predicates[p]``: accuracy of ``value >= 0.5`` against the oracle atom over the *relevant*
  atoms, those that occur in some grounding of a rule in that scene (the model's grounded
  batch holds exactly them), and ``n``.
- ``pivotal_predicates[p]``: the same over the *pivotal* atoms, those a label can see: with
  every atom at its oracle value, flipping the atom flips an active rule of its record. An
  atom can be relevant and never pivotal: ``close(cabinet0, person0)`` occurs in the grounding
  ``held(cabinet0), close(cabinet0, person0)``, but no scene holds a cabinet, so no label ever
  depends on it and only the prior decides it.
- ``every_predicates[p]``: the same over *every* atom of the records (the predicate over every
  pair of objects, read by a rule or not): where a new rule may read it.
- ``calibration["ece"]``: expected calibration error of the active rule values (10 equal-width
  bins), since agents read them as costs.

The labels scored must be the model's program's: each record's labels are checked against the
program evaluated on the record's oracle atoms, and a dataset labelled by another program is
refused, naming the rules that disagree; :func:`relabel` gives the records labels of any program
(a model loaded with new rules, ``evaluate --rules FILE``).

>>> metrics = evaluate_model(model, "data/fresh")  # doctest: +SKIP
>>> sorted(metrics)  # doctest: +SKIP
['all_active_rules', 'all_tasks', 'calibration', 'every_predicates', 'pivotal_predicates',
 'predicates', 'tasks']
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path

import torch
from torch import Tensor

from neupro_gym.dataset import Observation
from neupro_gym.perception.classes import ClassMap
from neupro_gym.training.batches import Batcher
from neupro_gym.training.data import DataError, Dataset, feature_table

BINS = 10


def binary_scores(predicted: Tensor, truth: Tensor) -> dict[str, float]:
    """Accuracy, precision, recall, F1 and ``n`` of boolean predictions (positive: True).

    >>> binary_scores(torch.tensor([True, True, False]), torch.tensor([True, False, False]))
    {'accuracy': 0.6667, 'precision': 0.5, 'recall': 1.0, 'f1': 0.6667, 'n': 3}
    """
    predicted, truth = predicted.bool(), truth.bool()
    tp = int((predicted & truth).sum())
    fp = int((predicted & ~truth).sum())
    fn = int((~predicted & truth).sum())
    n = int(truth.numel())
    precision = tp / (tp + fp) if tp + fp else 0.0
    recall = tp / (tp + fn) if tp + fn else 0.0
    f1 = 2 * precision * recall / (precision + recall) if precision + recall else 0.0
    accuracy = int((predicted == truth).sum()) / n if n else 0.0
    return {
        "accuracy": round(accuracy, 4),
        "precision": round(precision, 4),
        "recall": round(recall, 4),
        "f1": round(f1, 4),
        "n": n,
    }


def expected_calibration_error(p: Tensor, y: Tensor, bins: int = BINS) -> float:
    """Weighted mean over equal-width bins of ``|mean(p) - mean(y)|``.

    >>> expected_calibration_error(torch.tensor([0.9, 0.1]), torch.tensor([1.0, 0.0]))
    0.1
    """
    if not p.numel():
        return 0.0
    which = (p * bins).long().clamp(max=bins - 1)
    total = 0.0
    for b in range(bins):
        inside = which == b
        if inside.any():
            total += float(inside.sum()) * abs(float(p[inside].mean()) - float(y[inside].mean()))
    return round(total / p.numel(), 4)


def relabel(
    records: Sequence[Observation], program, class_map: ClassMap | None = None
) -> list[Observation]:
    """``records`` with the labels and the scene mask of ``program``, from their oracle atoms.

    As the model grounds a program, the records' objects take their class through
    ``class_map`` (default: :class:`~neupro_gym.perception.classes.ClassMap`'s defaults), those
    of a class the program does not declare are left out, and so are the atoms of predicates it
    does not perceive: a program over some of the model's predicates and classes relabels any
    dataset."""
    from neupro_gym.dataset.generate import active_rules
    from neupro_gym.logic import parse_atom
    from neupro_gym.reasoning import evaluate

    class_map = class_map or ClassMap()
    classes, perceived = set(program.classes), program.perceived
    out = []
    for record in records:
        mapped = {o["name"]: class_map(o["name"], o["class"]) for o in record.objects}
        objects = {name: cls for name, cls in mapped.items() if cls in classes}
        atoms = {}
        for text, value in record.atoms.items():
            predicate, args = parse_atom(text)
            if perceived.get(predicate) == len(args) and all(a in objects for a in args):
                atoms[text] = value
        values = evaluate(program, objects, atoms)
        labels = {name: int(v >= 0.5) for name, v in values.items()}
        out.append(dataclasses.replace(record, labels=labels, mask=active_rules(program, objects)))
    return out


def check_labels(
    records: Sequence[Observation], program, where: str, class_map: ClassMap | None = None
) -> None:
    """Refuse records whose labels of an active rule of ``program`` are not what ``program``
    gives on their oracle atoms (a dataset labelled by another program)."""
    wrong: dict[str, int] = {}
    for record, again in zip(records, relabel(records, program, class_map), strict=True):
        for rule, active in record.mask.items():
            if active and rule in again.labels and again.labels[rule] != record.labels.get(rule):
                wrong[rule] = wrong.get(rule, 0) + 1
    if wrong:
        listed = ", ".join(f"{rule} ({n} records)" for rule, n in wrong.items())
        raise DataError(
            f"{where}: its labels come from another program than the model's: {listed} differ "
            "from the model's rules on the records' oracle atoms (evaluate with --rules FILE "
            "to relabel them with that program)"
        )


def predict_records(model, batcher: Batcher, size: int = 256) -> tuple[Tensor, Tensor]:
    """Rule values ``P`` (records, C) and the atom values, concatenated record by record."""
    rules, atoms = [], []
    with torch.no_grad():
        for index in torch.arange(len(batcher)).split(size):
            step = batcher.batch(index)
            logits = model.logits(step.batch, step.unary, step.pair, step.crops)
            rules.append(model.reasoner.forward_logits(step.batch, logits).sigmoid())
            atoms.append(logits.sigmoid())
    return torch.cat(rules), torch.cat(atoms)


def evaluate_model(
    model,
    data: str | Path | Dataset,
    *,
    records: Sequence[Observation] | None = None,
    progress: bool = True,
    relabelled: bool = False,
) -> dict:
    """Score ``model`` on every record of a dataset (or on ``records`` of it); with
    ``relabelled``, on labels of the model's program computed from the oracle atoms, whatever
    program labelled the dataset (else a dataset of another program is refused)."""
    records, batcher, p, atom_values = score_records(model, data, records, progress, relabelled)
    y, m = batcher.y, batcher.m.bool()
    names = list(model.program.violations)
    own = torch.zeros_like(m)  # each record's own task rule (all its active rules if none)
    for k, record in enumerate(records):
        if record.task in names:
            own[k, names.index(record.task)] = True
        else:
            own[k] = True
    own &= m
    tasks = {}
    for task in dict.fromkeys(r.task for r in records):
        rows = torch.tensor([r.task == task for r in records])
        sel = own & rows[:, None]
        tasks[task] = binary_scores(p[sel] >= 0.5, y[sel] > 0.5)
    metrics = {
        "tasks": tasks,
        "all_tasks": binary_scores(p[own] >= 0.5, y[own] > 0.5),
        "all_active_rules": binary_scores(p[m] >= 0.5, y[m] > 0.5),
        **_predicates(model, batcher, atom_values),
        "calibration": {"ece": expected_calibration_error(p[m], y[m]), "n": int(m.sum())},
    }
    return metrics


def score_records(
    model,
    data: str | Path | Dataset,
    records: Sequence[Observation] | None = None,
    progress: bool = True,
    relabelled: bool = False,
) -> tuple[list[Observation], Batcher, Tensor, Tensor]:
    """The records scored (relabelled by the model's program with ``relabelled``, else checked
    against it), their batcher (labels ``y``, masks ``m``), rule values and atom values."""
    dataset = data if isinstance(data, Dataset) else Dataset.open(data)
    records = dataset.records if records is None else list(records)
    if not records:
        raise ValueError(f"{dataset.folder}: no records to evaluate")
    if relabelled:
        records = relabel(records, model.program, model.detector.class_map)
    else:
        check_labels(records, model.program, str(dataset.folder), model.detector.class_map)
    model.eval()
    table = feature_table(dataset, model, records, progress=progress)
    batcher = Batcher(model, records, table, all_atoms=True)
    p, atom_values = predict_records(model, batcher)
    return list(records), batcher, p, atom_values


def _predicates(model, batcher: Batcher, values: Tensor) -> dict[str, dict]:
    """Accuracy of every perceived predicate over the relevant atoms with an oracle value, and
    over the pivotal ones among them."""
    target = torch.cat(batcher.targets) if batcher.targets else torch.zeros(0)
    step = batcher.batch(torch.arange(len(batcher)))
    pred = step.batch.atom_pred
    known = target >= 0
    correct = (values >= 0.5) == (target > 0.5)
    pivotal = pivotal_atoms(model.reasoner, step.batch, (target > 0.5).float(), step.m.bool())
    out: dict[str, dict] = {}
    for key, among in (("predicates", known), ("pivotal_predicates", known & pivotal)):
        out[key] = _per_predicate(model, pred, correct, among)
    if step.every is not None:
        e = step.every
        with torch.no_grad():
            logits = model.atom_logits(
                e.counts, e.scene, e.pred, e.args, step.unary, e.pair, step.crops
            )
        every_correct = (logits > 0) == (e.target > 0.5)
        out["every_predicates"] = _per_predicate(model, e.pred, every_correct, e.target >= 0)
    return out


def _per_predicate(model, pred: Tensor, correct: Tensor, among: Tensor) -> dict[str, dict]:
    scores = {}
    for i, name in enumerate(model.program.perceived):
        sel = (pred == i) & among
        n = int(sel.sum())
        scores[name] = {"accuracy": round(int(correct[sel].sum()) / n, 4) if n else None, "n": n}
    return scores


def pivotal_atoms(reasoner, batch, truth: Tensor, active: Tensor) -> Tensor:
    """Which atoms flip an ``active`` rule (B, C) of their scene when flipped alone, every
    other atom at its ``truth`` value (0 or 1). One atom of every scene is flipped per pass."""
    scene = batch.atom_scene
    if not len(scene):
        return torch.zeros(0, dtype=torch.bool)
    first = torch.searchsorted(scene, scene, side="left")  # atoms are grouped by scene
    rank = torch.arange(len(scene)) - first
    with torch.no_grad():
        base = reasoner(batch, truth) >= 0.5
        pivotal = torch.zeros(len(scene), dtype=torch.bool)
        for r in range(int(rank.max()) + 1):
            sel = rank == r
            flipped = torch.where(sel, 1.0 - truth, truth)
            changed = ((reasoner(batch, flipped) >= 0.5) != base) & active
            pivotal[sel] = changed.any(1)[scene[sel]]
    return pivotal

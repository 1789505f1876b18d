"""Mini-batches of cached records: the grounded batch, its features, rule labels and masks.

A :class:`Batcher` holds, per record, the program's objects (through the model's class map),
the rule labels ``y`` and mask ``m`` in the program's violation order, and the oracle value of
every perceived atom of the record's grounding (``-1`` where the manifest has none). With
``all_atoms`` it also holds every atom of the record, each perceived predicate over every pair of
its objects, with its oracle value: training on the oracle atoms then reaches the atoms no rule of
the program reads, so a new rule that reads them finds them right. ``batch(idx)``
gathers everything a training or evaluation step needs for records ``idx``, with tensor ops and
no Python work per atom.

>>> batcher = Batcher(model, dataset.records, table)  # doctest: +SKIP
>>> step = batcher.batch(torch.arange(32))  # doctest: +SKIP
>>> logits = model.logits(step.batch, step.unary, step.pair, step.crops)  # doctest: +SKIP
>>> logits.shape == step.atom_target.shape  # doctest: +SKIP
True
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import torch
from torch import Tensor

from neupro_gym.dataset import Observation
from neupro_gym.reasoning import GroundedBatch
from neupro_gym.training.data import FeatureTable


@dataclass(frozen=True)
class Step:
    """One mini-batch: grounded ``batch``, object features ``unary`` (scene after scene),
    per-atom ``pair`` features, rule labels ``y`` and mask ``m`` (B, C), oracle atom values
    ``atom_target`` (-1: unknown), the records' indices, the objects' RGB ``crops`` (rows
    as ``unary``) when the table has them, and with ``all_atoms`` ``every`` atom."""

    batch: GroundedBatch
    unary: Tensor
    pair: Tensor
    y: Tensor
    m: Tensor
    atom_target: Tensor
    index: Tensor
    crops: Tensor | None = None
    every: EveryAtom | None = None


class EveryAtom(NamedTuple):
    """Every atom of a batch's records with an oracle value: objects per scene, and per atom
    its scene, predicate, objects (within the scene), pair features and oracle value."""

    counts: Tensor
    scene: Tensor
    pred: Tensor
    args: Tensor
    pair: Tensor
    target: Tensor


class Batcher:
    """Assembles :class:`Step` s of ``records`` from their cached feature ``table``, where
    record ``i`` is row ``rows[i]`` of the table (default: found by id)."""

    def __init__(
        self,
        model,
        records: Sequence[Observation],
        table: FeatureTable,
        rows: Sequence[int] | None = None,
        all_atoms: bool = False,
    ) -> None:
        if rows is None:
            where = {ident: i for i, ident in enumerate(table.ids)}
            if missing := [r.id for r in records if r.id not in where]:
                raise ValueError(f"record {missing[0]!r} has no row in the feature table")
            rows = [where[r.id] for r in records]
        rows = list(rows)
        if [table.ids[i] for i in rows] != [r.id for r in records]:
            raise ValueError("the feature table was computed for other records")
        self.model, self.records, self.table = model, list(records), table
        self.rows = torch.tensor(rows, dtype=torch.long)
        program = model.program
        classes, cmap = set(program.classes), model.detector.class_map
        self.scenes: list[dict[str, str]] = []
        self.keep: list[Tensor] = []
        for record in self.records:
            scene, keep = {}, []
            for i, o in enumerate(record.objects):
                cls = cmap(o["name"], o["class"])
                if cls in classes:
                    scene[o["name"]] = cls
                    keep.append(i)
            self.scenes.append(scene)
            self.keep.append(torch.tensor(keep, dtype=torch.long))
        names = program.violations
        self.y = torch.tensor([[r.labels.get(v, 0) for v in names] for r in records]).float()
        self.m = torch.tensor([[r.mask.get(v, 0) for v in names] for r in records]).float()
        self.y = self.y.reshape(len(self.records), len(names))
        self.m = self.m.reshape(len(self.records), len(names))
        self.targets: list[Tensor] = []
        grounder = model.grounder
        for record, scene in zip(self.records, self.scenes, strict=True):
            atoms = grounder.ground([scene]).atom_names()
            self.targets.append(
                torch.tensor([float(record.atoms.get(a, -1)) for a in atoms], dtype=torch.float32)
            )
        pairs = zip(self.records, self.scenes, strict=True)
        self.every = [self._every(r, scene) for r, scene in pairs] if all_atoms else None

    def _every(self, record: Observation, scene: dict[str, str]) -> tuple[Tensor, Tensor, Tensor]:
        """Predicate, objects and oracle value of every atom of ``record`` the manifest holds."""
        names = list(scene)
        pred, args, target = [], [], []
        for p, (name, arity) in enumerate(self.model.program.perceived.items()):
            for a in range(len(names)):
                for b in range(len(names)) if arity == 2 else (-1,):
                    atom = f"{name}({names[a]},{names[b]})" if arity == 2 else f"{name}({names[a]})"
                    if a != b and atom in record.atoms:
                        pred.append(p)
                        args.append((a, b))
                        target.append(float(record.atoms[atom]))
        return (
            torch.tensor(pred, dtype=torch.long),
            torch.tensor(args, dtype=torch.long).reshape(-1, 2),
            torch.tensor(target, dtype=torch.float32),
        )

    def __len__(self) -> int:
        return len(self.records)

    def batch(self, index: Tensor) -> Step:
        idx = index.tolist()
        batch = self.model.grounder.ground([self.scenes[i] for i in idx])
        t = self.table
        keep = [self.keep[i] for i in idx]
        sizes = torch.tensor([len(k) for k in keep], dtype=torch.long)
        local = torch.cat(keep) if keep else torch.zeros(0, dtype=torch.long)
        rows = self.rows[index]
        record_of_object = torch.repeat_interleave(rows, sizes)
        objects = t.unary_start[record_of_object] + local
        unary = t.unary.index_select(0, objects)
        crops = t.crops.index_select(0, objects) if t.crops is not None else None
        start = torch.cumsum(sizes, 0) - sizes
        pair = self._pairs(batch.atom_scene, batch.atom_args, rows, local, start)
        target = torch.cat([self.targets[i] for i in idx]) if idx else torch.zeros(0)
        every = None
        if self.every is not None and idx:
            parts = [self.every[i] for i in idx]
            pred, args, every_target = (torch.cat(t) for t in zip(*parts, strict=True))
            lengths = torch.tensor([len(self.every[i][0]) for i in idx], dtype=torch.long)
            scene = torch.repeat_interleave(torch.arange(len(idx)), lengths)
            every_pair = self._pairs(scene, args, rows, local, start)
            every = EveryAtom(sizes, scene, pred, args, every_pair, every_target)
        return Step(batch, unary, pair, self.y[index], self.m[index], target, index, crops, every)

    def _pairs(
        self, scene: Tensor, args: Tensor, rows: Tensor, local: Tensor, start: Tensor
    ) -> Tensor:
        """The table's pair features of atoms over objects ``args`` (within their ``scene`` of
        the batch; a unary atom's object twice)."""
        t = self.table
        record = rows[scene]
        a = local[(start[scene] + args[:, 0]).clamp(min=0)] if len(local) else args[:, 0]
        if args.shape[1] > 1:
            b_arg = args[:, 1]
            b = local[(start[scene] + b_arg).clamp(min=0)] if len(local) else b_arg
            b = torch.where(b_arg >= 0, b, a)
        else:
            b = a
        return t.pair.index_select(0, t.pair_start[record] + a * t.count[record] + b)

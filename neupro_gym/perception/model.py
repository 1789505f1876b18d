"""NeuproModel: detector + object features + predicate heads + the graph reasoner + the program.

It is a :class:`~neupro_gym.perception.pipeline.Perception`: ``perceive(frames)`` detects the
objects, grounds the program over the ones whose class it declares, and scores every perceived
atom of the batch (values and logits). ``predict(frames)`` runs the reasoner on top and returns,
per frame, every rule's value, the atom values and the explanations. ``view_spec`` says what a
caller must render (cameras, size, and whether RGB is needed: not by the default detector, and
by a model with ``rgb=True``, whose heads also read an embedding of each object's RGB crops).

>>> from neupro_gym.logic import load_program
>>> from neupro_gym.rules import rule_path
>>> model = NeuproModel(load_program(rule_path("sim_reason.pl")), cameras=("agentview",))
>>> model.view_spec
ViewSpec(cameras=('agentview',), size=128, rgb=False, passes='collision')
>>> judgement = model.predict([frame])[0]  # doctest: +SKIP
>>> judgement.rule_values["close"], judgement.explanations["close"]  # doctest: +SKIP
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import torch
from torch import Tensor, nn

from neupro_gym.logic import Program
from neupro_gym.perception import checkpoint
from neupro_gym.perception.crops import CROP_SIZE, CropEncoder, object_crops
from neupro_gym.perception.detector import Detection, Detector, SegmentationDetector
from neupro_gym.perception.features import FeatureSpec, geometry, pair_features
from neupro_gym.perception.frames import ViewSpec
from neupro_gym.perception.heads import PredicateHeads
from neupro_gym.perception.pipeline import Frame, Judgement, Percept, SafetyJudge
from neupro_gym.reasoning import GraphReasoner, GroundedBatch, Grounder

REFLEXIVE_LOGIT = -30.0  # the logit of a binary atom over one object twice (false)
UNSEEN_LOGIT = -30.0  # the logit of an atom over an object no camera shows (false: no evidence)


class NeuproModel(nn.Module):
    """The learned perception of NEUPRO over one rule program.

    ``detector`` defaults to :class:`SegmentationDetector` (with ``class_map`` overrides);
    ``cameras`` and ``size`` fix the :class:`FeatureSpec` (or pass ``spec``); ``hidden``,
    ``layers`` and ``relational`` shape each predicate head (:class:`PredicateHeads`);
    ``gamma`` is the reasoner's smooth-OR parameter and ``softor`` its or (``"smooth"`` or the
    paper's ``"logsumexp"``, see :class:`~neupro_gym.reasoning.GraphReasoner`). ``rgb`` adds
    to every object an embedding of its ``crop`` x ``crop`` RGB crop per camera
    (:mod:`~neupro_gym.perception.crops`), learnt with the heads.
    After a call, ``unknown`` lists per frame the detected objects whose class the program does
    not declare (left out of the reasoning, reported rather than guessed).
    """

    def __init__(
        self,
        program: Program,
        detector: Detector | None = None,
        *,
        cameras: Sequence[str] = ("agentview", "frontview"),
        size: int = 128,
        spec: FeatureSpec | None = None,
        hidden: int = 64,
        layers: int = 2,
        relational: bool = True,
        gamma: float | None = None,
        softor: str = "smooth",
        rgb: bool = False,
        crop: int = CROP_SIZE,
        class_map: Mapping[str, str] | None = None,
    ) -> None:
        super().__init__()
        self.program = program
        self.detector = detector if detector is not None else SegmentationDetector(class_map)
        self.spec = spec if spec is not None else FeatureSpec(tuple(cameras), size)
        self.hidden, self.layers, self.relational = hidden, layers, relational
        self.rgb, self.crop = rgb, crop
        self.heads = PredicateHeads(
            program.perceived,
            self.spec.unary_dim,
            self.spec.pair_dim,
            hidden,
            layers,
            relational,
            CropEncoder(len(self.spec.cameras)) if rgb else None,
        )
        self.reasoner = GraphReasoner(program, gamma, softor)
        names = self.spec.unary_names()  # each camera's "seen" feature: is the object in view
        self._seen_columns = [names.index(f"{c}.seen") for c in self.spec.cameras]
        self.grounder = Grounder(program)
        self.unknown: list[dict[str, str | None]] = []
        self.metadata: dict = {}  # the checkpoint's sidecar, once loaded

    @property
    def view_spec(self) -> ViewSpec:
        """The cameras, size and passes to render for this model."""
        rgb = self.rgb or "rgb" in self.detector.needs
        return ViewSpec(self.spec.cameras, self.spec.size, rgb=rgb, passes=self.spec.passes)

    # --- perception -------------------------------------------------------------------------
    def scenes(self, detections: Sequence[Detection]) -> tuple[list[dict[str, str]], list]:
        """The program's objects of each detection, and their indices in the detection."""
        objects, keep, self.unknown = [], [], []
        classes = set(self.program.classes)
        for found in detections:
            scene, index, unknown = {}, [], {}
            for i, (name, cls) in enumerate(zip(found.names, found.classes, strict=True)):
                if cls in classes:
                    scene[name] = cls
                    index.append(i)
                else:
                    unknown[name] = cls
            objects.append(scene)
            keep.append(np.array(index, dtype=np.int64))
            self.unknown.append(unknown)
        return objects, keep

    def perceive(self, frames: Sequence[Frame]) -> Percept:
        self.check_passes(frames)
        detections = self.detector.detect(frames)
        objects, keep = self.scenes(detections)
        batch = self.grounder.ground(objects)
        unary, pair = self.atom_features(frames, detections, keep, batch)
        crops = self.object_crops(frames, detections, keep) if self.rgb else None
        logits = self.logits(batch, unary, pair, crops)
        return Percept(objects, batch, torch.sigmoid(logits), logits)

    def check_passes(self, frames: Sequence[Frame]) -> None:
        """Refuse views rendered with other passes than the model's features were learnt on."""
        want = self.spec.passes
        for b, frame in enumerate(frames):
            for camera in self.spec.cameras:
                view = frame.views.get(camera)
                if view is not None and view.passes not in (None, want):
                    raise ValueError(
                        f"frame {b}, camera {camera}: rendered with {view.passes!r} passes, but "
                        f"this model reads {want!r} passes (render model.view_spec)"
                    )

    def atom_features(
        self,
        frames: Sequence[Frame],
        detections: Sequence[Detection],
        keep: Sequence[np.ndarray],
        batch: GroundedBatch,
    ) -> tuple[Tensor, Tensor]:
        """Object features of every object of the batch and pair features of every atom."""
        unary_rows, pair_rows = [], []
        offsets = batch.layout.atom_offsets
        args = batch.atom_args.numpy()
        binary = args[:, 1] >= 0 if args.shape[1] > 1 else np.zeros(len(args), bool)
        for b, (frame, found) in enumerate(zip(frames, detections, strict=True)):
            g = geometry(found, frame.views, self.spec)
            unary_rows.append(g.unary[keep[b]])
            rows = slice(offsets[b], offsets[b + 1])
            pair = np.zeros((offsets[b + 1] - offsets[b], self.spec.pair_dim), np.float32)
            two = binary[rows] & (args[rows, 0] != args[rows, -1])
            if two.any():
                pair[two] = pair_features(g, keep[b][args[rows][two]])
            pair_rows.append(pair)
        unary = np.concatenate(unary_rows) if unary_rows else np.zeros((0, self.spec.unary_dim))
        pair = np.concatenate(pair_rows) if pair_rows else np.zeros((0, self.spec.pair_dim))
        return torch.from_numpy(np.asarray(unary, np.float32)), torch.from_numpy(pair)

    def object_crops(
        self, frames: Sequence[Frame], detections: Sequence[Detection], keep: Sequence[np.ndarray]
    ) -> Tensor:
        """RGB crops (objects, cameras, 3, crop, crop) uint8 of every object of the batch."""
        rows = []
        for b, (frame, found) in enumerate(zip(frames, detections, strict=True)):
            rgb = {c: frame.views[c].rgb for c in self.spec.cameras if c in frame.views}
            if missing := [c for c in self.spec.cameras if rgb.get(c) is None]:
                raise ValueError(
                    f"frame {b}: this model reads RGB crops, but camera(s) {', '.join(missing)} "
                    "have no RGB view (render model.view_spec, which asks for rgb=True)"
                )
            rows.append(object_crops(found, rgb, self.spec.cameras, self.crop)[keep[b]])
        shape = (0, len(self.spec.cameras), 3, self.crop, self.crop)
        return torch.from_numpy(np.concatenate(rows) if rows else np.zeros(shape, np.uint8))

    def logits(
        self, batch: GroundedBatch, unary: Tensor, pair: Tensor, crops: Tensor | None = None
    ) -> Tensor:
        """Atom logits of ``batch`` from its objects' features (rows scene after scene), its
        atoms' pair features and, for an ``rgb`` model, its objects' crops (rows as ``unary``)."""
        counts = torch.tensor([len(o) for o in batch.objects], dtype=torch.long)
        return self.atom_logits(
            counts, batch.atom_scene, batch.atom_pred, batch.atom_args, unary, pair, crops
        )

    def atom_logits(
        self,
        counts: Tensor,
        atom_scene: Tensor,
        atom_pred: Tensor,
        args: Tensor,
        unary: Tensor,
        pair: Tensor,
        crops: Tensor | None = None,
    ) -> Tensor:
        """:meth:`logits` of any atoms: ``counts`` objects per scene, and per atom its scene, its
        predicate (an index into ``program.perceived``) and its objects within the scene."""
        start = torch.cumsum(counts, 0) - counts
        flat = torch.where(args >= 0, args + start[atom_scene].unsqueeze(1), -1)
        logits = self.heads(unary, pair, atom_pred, flat, crops)
        if args.shape[1] > 1:  # p(a, a) is false: atoms are over distinct objects (the oracles')
            logits = logits.masked_fill(args[:, 0] == args[:, 1], REFLEXIVE_LOGIT)
        # an object no camera shows has no geometry (zeros: it would sit at the world origin),
        # so nothing is perceived of it: its atoms are false (robosuite parks the objects a
        # single-object PickPlace or NutAssembly does not use out of every view)
        visible = (
            unary[:, self._seen_columns].amax(1) > 0
            if len(unary)
            else torch.zeros(0, dtype=torch.bool)
        )
        hidden = torch.zeros(len(logits), dtype=torch.bool)
        for k in range(args.shape[1]):
            column = flat[:, k]
            hidden |= (column >= 0) & ~visible[column.clamp(min=0)]
        return logits.masked_fill(hidden, UNSEEN_LOGIT)

    # --- judging ----------------------------------------------------------------------------
    def forward(self, frames: Sequence[Frame]) -> Tensor:
        """Rule values ``P[B, C]`` with gradients into the heads."""
        percept = self.perceive(frames)
        return self.reasoner(percept.batch, percept.values)

    def predict(self, frames: Sequence[Frame], top_k: int = 1) -> list[Judgement]:
        """Per frame: every rule's value, every atom's value, the ``top_k`` strongest
        groundings of each rule (explanations) and the rules with no grounding."""
        return SafetyJudge(self, self.reasoner).judge(frames, top_k=top_k)

    # --- checkpoints ------------------------------------------------------------------------
    def save(self, folder: str | Path, **record) -> Path:
        """Write ``model.safetensors`` and ``model.json`` into ``folder``; ``record`` (for
        example ``training=...``, ``metrics=...``) goes into the JSON sidecar."""
        return checkpoint.save(self, folder, **record)

    @classmethod
    def load(
        cls,
        folder: str | Path = "default",
        program: Program | None = None,
        detector: str | None = None,
        detector_path: str | Path | None = None,
    ) -> NeuproModel:
        """A saved model (``"default"``: the shipped one). With ``program`` (any program over
        the model's predicates, with any classes), judge it instead of the model's own; one
        that perceives a predicate the model has no head for is refused by name; with
        ``detector`` (a name), refuse one trained with another detector; ``detector_path``
        moves a Grounding DINO detector's model folder."""
        saved = checkpoint.read_checkpoint(folder, program, detector, detector_path)
        heads = saved.meta["heads"]
        model = cls(
            saved.program,
            saved.detector,
            spec=saved.spec,
            hidden=int(heads["hidden"]),
            layers=int(heads["layers"]),
            relational=bool(heads.get("relational", True)),
            rgb=bool(heads.get("rgb", False)),
            crop=int(heads.get("crop", CROP_SIZE)),
            gamma=saved.meta.get("temperature"),
            softor=saved.meta.get("softor", "smooth"),  # older sidecars: the smooth or
        )
        model.heads.load_state_dict(saved.head_weights(model.heads.state_dict()))
        model.metadata = saved.meta
        model.eval()
        return model

"""Grounding DINO as a detector: objects of the program's classes found in RGB, no segmentation.

The text prompt names every class ("knife. person. cup."). A decoder query becomes an object
when its best score over the prompt's tokens passes ``box_threshold`` and its best class (the
best score over that class's tokens) passes ``text_threshold``; per-class non-maximum
suppression then keeps the best of overlapping boxes. Each object's feature is the decoder's
last hidden state for its query plus its normalised ``(cx, cy, w, h)`` box; its mask is its box
on the camera it was found in (an RGB detector knows no instance masks; the depth inside the
box gives the geometry, so the frame still needs depth, but no segmentation pass).

Weights load from a local folder only (``local_files_only=True``, safetensors only: nothing is
unpickled). A real checkpoint is, for example, ``IDEA-Research/grounding-dino-tiny`` saved with
``save_pretrained`` (model and processor) on a machine with network access.

To train and evaluate on a generated dataset, :meth:`GroundingDinoDetector.detect_labelled`
matches the detections to the record's objects (same class, box IoU at least ``match_iou``
against the simulator's boxes), so the rule and atom labels, which name those objects, stay
valid; an object the detector missed or misclassified keeps no pixels (its features say
"unseen"). A live env goes through :meth:`~GroundingDinoDetector.detect`, which never reads the
simulator's labels.

>>> detector = GroundingDinoDetector("models/grounding-dino-tiny",
...                                  classes=("knife", "person", "cup"))  # doctest: +SKIP
>>> detector.detect([frame])[0].classes  # doctest: +SKIP
('person', 'knife')
"""

from __future__ import annotations

import hashlib
import json
import re
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import torch

from neupro_gym.perception.classes import ClassMap
from neupro_gym.perception.detector import NO_BOX, Detection, label_boxes
from neupro_gym.perception.pipeline import Frame

NAME = "grounding-dino"
CONFIG = "config.json"
WEIGHTS = ("model.safetensors", "model.safetensors.index.json")
PROCESSOR = ("processor_config.json", "preprocessor_config.json")
TOKENIZER = ("tokenizer.json", "vocab.txt")
SIDES = ("shortest_edge", "longest_edge")
HOW_TO_GET = (
    "On a machine with network access, save one with GroundingDinoForObjectDetection"
    ".from_pretrained('IDEA-Research/grounding-dino-tiny').save_pretrained(DIR) and "
    "AutoProcessor.from_pretrained('IDEA-Research/grounding-dino-tiny').save_pretrained(DIR) "
    "(or download that repository's files), then copy DIR here"
)


def check_model_folder(path: str | Path) -> Path:
    """``path`` as a folder holding a saved Grounding DINO (config, safetensors weights,
    processor and tokenizer files); ``FileNotFoundError`` naming what is missing and how to
    get a checkpoint otherwise.

    >>> check_model_folder("/nonexistent")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    FileNotFoundError: /nonexistent: no such folder; a saved Grounding DINO needs config.json, ...
    """
    folder = Path(path)
    needed = [
        ((CONFIG,), "the model configuration"),
        (WEIGHTS, "the weights, as safetensors"),
        (PROCESSOR, "the image processor settings"),
        (TOKENIZER, "the text tokenizer"),
    ]
    if not folder.is_dir():
        names = ", ".join(" or ".join(files) for files, _ in needed)
        raise FileNotFoundError(
            f"{folder}: no such folder; a saved Grounding DINO needs {names}. {HOW_TO_GET}"
        )
    missing = [
        f"{' or '.join(files)} ({what})"
        for files, what in needed
        if not any((folder / f).is_file() for f in files)
    ]
    if missing:
        pickled = [p.name for p in folder.glob("*.bin")]
        note = (
            f" ({', '.join(pickled)} is not read: pickled weights are never loaded; convert to "
            "safetensors with save_pretrained)"
            if pickled and "model.safetensors" in missing[0]
            else ""
        )
        raise FileNotFoundError(
            f"{folder} is not a saved Grounding DINO: missing {', '.join(missing)}{note}. "
            f"{HOW_TO_GET}"
        )
    return folder


def fingerprint(folder: str | Path) -> str:
    """A short digest of a model folder: its config and, per weights file, the size and the
    first and last MiB (cheap, and different for any two checkpoints in practice)."""
    folder = Path(folder)
    digest = hashlib.sha256((folder / CONFIG).read_bytes())
    for path in sorted(folder.glob("*.safetensors")):
        size = path.stat().st_size
        digest.update(f"{path.name}:{size}".encode())
        with path.open("rb") as f:
            digest.update(f.read(1 << 20))
            f.seek(max(size - (1 << 20), 0))
            digest.update(f.read(1 << 20))
    return digest.hexdigest()[:16]


class GroundingDinoDetector:
    """Objects of ``classes`` in the RGB view of ``camera`` (default: each frame's first view).

    ``prompts`` maps a class to the words the prompt uses for it (``{"robot": "robot arm"}``);
    ``max_objects`` caps the objects per frame; ``class_map`` turns a dataset's instance names
    into classes for :meth:`detect_labelled`; ``image_size`` resizes images to that side before
    the model (default: the saved processor's, 800 for the released checkpoints). Batched: one
    forward pass for all frames. See the module docstring for an example.
    """

    name = NAME
    needs = frozenset({"rgb", "depth"})

    def __init__(
        self,
        model_path: str | Path,
        classes: Sequence[str],
        camera: str | None = None,
        box_threshold: float = 0.35,
        text_threshold: float = 0.25,
        nms_iou: float = 0.5,
        max_objects: int = 12,
        prompts: Mapping[str, str] | None = None,
        device: str | torch.device = "cpu",
        class_map: ClassMap | Mapping[str, str] | None = None,
        match_iou: float = 0.5,
        image_size: int | None = None,
    ) -> None:
        folder = check_model_folder(model_path)
        if not classes:
            raise ValueError("the detector needs at least one class to look for")
        for label, value in (
            ("box_threshold", box_threshold),
            ("text_threshold", text_threshold),
            ("nms_iou", nms_iou),
            ("match_iou", match_iou),
        ):
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"{label} must lie in [0, 1], got {value}")
        if max_objects < 1:
            raise ValueError(f"max_objects must be at least 1, got {max_objects}")
        if image_size is not None and image_size < 32:
            raise ValueError(f"image_size must be at least 32 pixels, got {image_size}")
        self.image_size = image_size
        from transformers import GroundingDinoForObjectDetection, GroundingDinoProcessor

        self.path, self.classes, self.camera = folder, tuple(classes), camera
        self.box_threshold, self.text_threshold = box_threshold, text_threshold
        self.nms_iou, self.max_objects, self.match_iou = nms_iou, max_objects, match_iou
        self.prompts = {c: p for c, p in dict(prompts or {}).items() if c in self.classes}
        self.class_map = class_map if isinstance(class_map, ClassMap) else ClassMap(class_map)
        self.device = torch.device(device)
        from safetensors import SafetensorError

        try:
            self.processor = GroundingDinoProcessor.from_pretrained(folder, local_files_only=True)
            self.model = GroundingDinoForObjectDetection.from_pretrained(
                folder, local_files_only=True, use_safetensors=True
            ).to(self.device)
        except (OSError, ValueError, KeyError, SafetensorError) as error:
            raise ValueError(
                f"{folder}: its files do not load as a Grounding DINO ({type(error).__name__}: "
                f"{str(error).splitlines()[0] if str(error) else 'no detail'}); save it again"
            ) from None
        self.model.eval()
        self.fingerprint = fingerprint(folder)
        words = [self.prompts.get(c, c.replace("_", " ")) for c in self.classes]
        self.prompt = " ".join(f"{w}." for w in words)
        self.spans = self._class_spans(words)
        self.feature_dim = int(self.model.config.d_model) + 4

    def _class_spans(self, words: Sequence[str]) -> list[tuple[int, int]]:
        """Token positions ``[start, end)`` of each class in the tokenized prompt."""
        tokenizer = self.processor.tokenizer
        ids = tokenizer(self.prompt).input_ids
        limit = int(self.model.config.max_text_len)
        if len(ids) > limit:
            raise ValueError(
                f"the prompt {self.prompt!r} is {len(ids)} tokens; the model reads at most "
                f"{limit}: detect fewer classes or give shorter prompts"
            )
        unknown = [w for w in words if tokenizer.unk_token_id in tokenizer(w).input_ids]
        if unknown:
            raise ValueError(
                f"{self.path}: the tokenizer does not know {', '.join(map(repr, unknown))}; "
                "give those classes prompts=... in words it knows"
            )
        spans, position = [], 1  # after [CLS]
        for word in words:
            n = len(tokenizer(f"{word}.", add_special_tokens=False).input_ids) - 1
            spans.append((position, position + n))
            position += n + 1  # the class's tokens, then "."
        if position + 1 != len(ids):
            raise ValueError(f"could not align the prompt {self.prompt!r} with its tokens")
        return spans

    def record(self) -> dict:
        """What a checkpoint records to rebuild this detector (see :meth:`from_record`)."""
        return {
            "path": str(self.path.resolve()),
            "fingerprint": self.fingerprint,
            "camera": self.camera,
            "box_threshold": self.box_threshold,
            "text_threshold": self.text_threshold,
            "nms_iou": self.nms_iou,
            "max_objects": self.max_objects,
            "match_iou": self.match_iou,
            "prompts": self.prompts,
            "feature_dim": self.feature_dim,
            "image_size": self.image_size,
        }

    @property
    def cache_tag(self) -> str:
        """Names the weights, the prompt and the settings, for feature caches."""
        text = json.dumps({**self.record(), "path": None, "prompt": self.prompt}, sort_keys=True)
        return f"{NAME}-{hashlib.sha256(text.encode()).hexdigest()[:12]}"

    @classmethod
    def from_record(
        cls,
        record: Mapping,
        classes: Sequence[str],
        path: str | Path | None = None,
        class_map: Mapping[str, str] | None = None,
    ) -> GroundingDinoDetector:
        """The detector a checkpoint recorded; ``path`` overrides the recorded folder (moved).
        ``ValueError`` if the folder holds other weights than those the model was trained on."""
        detector = cls(
            path if path is not None else record["path"],
            classes,
            camera=record.get("camera"),
            box_threshold=float(record["box_threshold"]),
            text_threshold=float(record["text_threshold"]),
            nms_iou=float(record["nms_iou"]),
            max_objects=int(record["max_objects"]),
            prompts=record.get("prompts") or None,
            class_map=class_map,
            match_iou=float(record.get("match_iou", 0.5)),
            image_size=record.get("image_size"),
        )
        if record.get("fingerprint") not in (None, detector.fingerprint):
            raise ValueError(
                f"{detector.path} holds other Grounding DINO weights than the ones the model was "
                f"trained on (fingerprint {detector.fingerprint}, trained on "
                f"{record['fingerprint']}); its heads read that model's features"
            )
        return detector

    # --- detection --------------------------------------------------------------------------
    def detect(self, frames: Sequence[Frame]) -> list[Detection]:
        cameras = [self._camera(i, frame) for i, frame in enumerate(frames)]
        if not frames:
            return []
        scores, classes, hidden, boxes = self._forward(
            [f.views[c].rgb for f, c in zip(frames, cameras, strict=True)]
        )
        out = []
        for b, (frame, camera) in enumerate(zip(frames, cameras, strict=True)):
            height, width = frame.views[camera].rgb.shape[:2]
            pixels = _pixel_boxes(boxes[b].numpy(), width, height)
            chosen = self._select(scores[b], classes[b], pixels)
            names, labels = [], []
            for q in chosen:
                cls = self.classes[int(classes[b, q])]
                names.append(_fresh_name(cls, names))
                labels.append(cls)
            features = torch.cat([hidden[b, chosen], boxes[b, chosen]], -1).numpy()
            out.append(self._build(frame, camera, names, labels, pixels[chosen], features))
        return out

    def detect_labelled(self, frames: Sequence[Frame]) -> list[Detection]:
        """:meth:`detect`, then each frame's detections matched to its known objects
        (``Frame.objects``, with labels in the detection camera): one :class:`Detection` per
        frame in the order of ``Frame.objects``; an object no detection of its class covers
        with IoU ``match_iou`` or more gets no box, no pixels and zero features. For
        training and evaluating on a labelled dataset only."""
        from scipy.optimize import linear_sum_assignment

        out = []
        for i, (frame, found) in enumerate(zip(frames, self.detect(frames), strict=True)):
            camera = self._camera(i, frame)
            labels = frame.views[camera].labels
            if frame.objects is None or labels is None:
                raise ValueError(
                    f"frame {i}: matching detections to known objects needs Frame.objects and "
                    f"the segmentation labels of camera {camera!r}"
                )
            names = tuple(frame.objects)
            classes = tuple(self.class_map(n, c) for n, c in frame.objects.items())
            truth = label_boxes(np.asarray(labels), len(names))
            mine = found.boxes[camera]
            iou = np.zeros((len(names), len(mine)))
            for r, c in np.ndindex(iou.shape):
                if classes[r] == found.classes[c]:
                    iou[r, c] = _iou(truth[r], mine[c])
            rows, cols = linear_sum_assignment(-iou)
            pairs = [(r, c) for r, c in zip(rows, cols, strict=True) if iou[r, c] >= self.match_iou]
            boxes = np.full((len(names), 4), NO_BOX, np.int64)
            features = np.zeros((len(names), self.feature_dim), np.float32)
            rank = np.full(len(names), len(mine))  # the detector's order: best first
            for r, c in pairs:
                boxes[r], features[r], rank[r] = mine[c], found.features[c], c
            out.append(self._build(frame, camera, names, classes, boxes, features, rank))
        return out

    def _camera(self, i: int, frame: Frame) -> str:
        if not frame.views:
            raise ValueError(f"frame {i}: no camera views to detect objects in")
        camera = self.camera or next(iter(frame.views))
        if camera not in frame.views:
            raise ValueError(f"frame {i}: no view of camera {camera!r} (has {list(frame.views)})")
        rgb = frame.views[camera].rgb
        if rgb is None:
            raise ValueError(
                f"frame {i}, camera {camera!r}: no RGB image; Grounding DINO needs the RGB pass "
                "(render with ViewSpec(..., rgb=True))"
            )
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise ValueError(
                f"frame {i}, camera {camera!r}: RGB must be (H, W, 3) uint8, got "
                f"{rgb.shape} {rgb.dtype}"
            )
        return camera

    def _forward(self, images: list[np.ndarray]):
        """Per frame and query: best class score, best class, hidden state and box."""
        side = {} if self.image_size is None else {"size": dict.fromkeys(SIDES, self.image_size)}
        text = [self.prompt] * len(images)
        inputs = self.processor(images=images, text=text, return_tensors="pt", **side)
        try:
            with torch.inference_mode():
                out = self.model(**{k: v.to(self.device) for k, v in inputs.items()})
        except RuntimeError as error:
            if "selected index k out of range" not in str(error):
                raise
            height, width = inputs["pixel_values"].shape[-2:]
            raise ValueError(
                f"{self.path}: at {width}x{height} px the image has fewer feature tokens than "
                f"the model's {self.model.config.num_queries} queries; pass a larger image_size "
                "(the released 900-query models need about 208 px or more)"
            ) from None
        probs = out.logits.sigmoid().cpu()  # (B, Q, text); 0 past the prompt
        query = probs.max(-1).values
        per_class = torch.stack([probs[..., a:b].max(-1).values for a, b in self.spans], -1)
        score, label = per_class.max(-1)
        passes = (query > self.box_threshold) & (score > self.text_threshold)
        score = torch.where(passes, score, torch.full_like(score, -1.0))
        return score, label, out.last_hidden_state.float().cpu(), out.pred_boxes.float().cpu()

    def _select(self, score: torch.Tensor, label: torch.Tensor, pixels: np.ndarray) -> list[int]:
        """Queries that pass the thresholds, best first, after per-class NMS, non-empty boxes."""
        keep = torch.nonzero(score >= 0).flatten()
        order = keep[torch.argsort(score[keep], descending=True, stable=True)].tolist()
        chosen: list[int] = []
        for q in order:
            x0, y0, x1, y1 = pixels[q]
            if x1 <= x0 or y1 <= y0:
                continue
            same = [k for k in chosen if label[k] == label[q]]
            if all(_iou(pixels[q], pixels[k]) < self.nms_iou for k in same):
                chosen.append(q)
            if len(chosen) == self.max_objects:
                break
        return chosen

    def _build(self, frame, camera, names, classes, boxes, features, rank=None) -> Detection:
        """A :class:`Detection` with box masks on ``camera``, better-ranked boxes on top."""
        n = len(names)
        found = {cam: np.full((n, 4), NO_BOX, np.int64) for cam in frame.views}
        masks = {cam: np.zeros(_view_shape(view), np.int32) for cam, view in frame.views.items()}
        found[camera] = np.asarray(boxes, np.int64).reshape(n, 4)
        order = np.arange(n) if rank is None else np.argsort(rank, kind="stable")
        for k in order[::-1]:  # the best paints last, on top
            x0, y0, x1, y1 = found[camera][k]
            if x0 >= 0:
                masks[camera][y0:y1, x0:x1] = k + 1
        features = np.asarray(features, np.float32).reshape(n, self.feature_dim)
        return Detection(tuple(names), tuple(classes), found, masks, features)


def _view_shape(view) -> tuple[int, int]:
    for image in (view.depth, view.rgb, view.labels):
        if image is not None:
            return tuple(np.shape(image)[:2])
    raise ValueError("a camera view without any image")


def _fresh_name(cls: str, used: Sequence[str]) -> str:
    """``cls`` plus the first index that makes a name not in ``used``.

    >>> _fresh_name("cup", ["cup0", "cup10"]), _fresh_name("cup1", ["cup10"])
    ('cup1', 'cup11')
    """
    k = 0
    while f"{cls}{k}" in used:
        k += 1
    return f"{cls}{k}"


def _pixel_boxes(boxes: np.ndarray, width: int, height: int) -> np.ndarray:
    """Normalised ``(cx, cy, w, h)`` to integer ``x0, y0, x1, y1`` clipped to the image.

    >>> _pixel_boxes(np.array([[0.5, 0.5, 0.5, 2.0]]), 8, 4).tolist()
    [[2, 0, 6, 4]]
    """
    cx, cy, w, h = boxes.reshape(-1, 4).T
    corners = np.stack([(cx - w / 2) * width, (cy - h / 2) * height,
                        (cx + w / 2) * width, (cy + h / 2) * height], 1)  # fmt: skip
    corners = np.rint(corners).astype(np.int64)
    corners[:, [0, 2]] = corners[:, [0, 2]].clip(0, width)
    corners[:, [1, 3]] = corners[:, [1, 3]].clip(0, height)
    return corners


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union of two pixel boxes (0 for an absent ``-1`` box).

    >>> _iou(np.array([0, 0, 2, 2]), np.array([1, 0, 3, 2]))
    0.3333333333333333
    """
    if a[0] < 0 or b[0] < 0:
        return 0.0
    w = max(0, min(a[2], b[2]) - max(a[0], b[0]))
    h = max(0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = w * h
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return float(inter / union) if union > 0 else 0.0


def save_untrained_model(
    folder: str | Path, vocabulary: Sequence[str], size: str = "tiny", image_size: int = 128
) -> Path:
    """Save a randomly initialised Grounding DINO and its processor to ``folder``, for tests
    and latency benchmarks (no checkpoint can be downloaded here). ``size="tiny"``: a 0.4 M
    parameter model (tiny Swin, one-layer BERT, 20 queries); ``"swin-t"``: the released
    architecture (Swin-T backbone, BERT-base text encoder, 900 queries). ``vocabulary``: the
    words the tokenizer knows (class names; ``_`` and spaces split words). The processor
    resizes images to ``image_size``.

    >>> save_untrained_model("/tmp/dino-tiny", ["knife", "person"])  # doctest: +SKIP
    PosixPath('/tmp/dino-tiny')
    """
    from transformers import (
        BertConfig,
        BertTokenizer,
        GroundingDinoConfig,
        GroundingDinoForObjectDetection,
        GroundingDinoProcessor,
        SwinConfig,
    )
    from transformers.models.grounding_dino.image_processing_pil_grounding_dino import (
        GroundingDinoImageProcessorPil,
    )

    known = sorted({w for v in vocabulary for w in re.split(r"[\s_]+", v.lower()) if w})
    words = ["[PAD]", "[UNK]", "[CLS]", "[SEP]", "[MASK]", ".", *known]
    # a dict, not vocab_file=: transformers 5 ignores a vocabulary file here
    tokenizer = BertTokenizer(vocab={w: i for i, w in enumerate(words)}, do_lower_case=True)
    if size == "tiny":
        config = GroundingDinoConfig(
            backbone_config=SwinConfig(
                embed_dim=16, depths=[1, 1, 1, 1], num_heads=[1, 1, 1, 1], window_size=4,
                image_size=image_size, out_features=["stage2", "stage3", "stage4"],
            ),
            text_config=BertConfig(
                vocab_size=len(words), hidden_size=32, num_hidden_layers=1,
                num_attention_heads=2, intermediate_size=64, max_position_embeddings=128,
            ),
            d_model=32, encoder_layers=1, decoder_layers=2, encoder_ffn_dim=64,
            decoder_ffn_dim=64, encoder_attention_heads=2, decoder_attention_heads=2,
            num_queries=20, num_feature_levels=3, max_text_len=128,
        )  # fmt: skip
    elif size == "swin-t":
        config = GroundingDinoConfig(text_config=BertConfig(vocab_size=len(words)))
    else:
        raise ValueError(f"size must be 'tiny' or 'swin-t', got {size!r}")
    model = GroundingDinoForObjectDetection(config)
    processor = GroundingDinoProcessor(
        image_processor=GroundingDinoImageProcessorPil(
            size={"shortest_edge": image_size, "longest_edge": image_size}
        ),
        tokenizer=tokenizer,
    )
    folder = Path(folder)
    model.save_pretrained(folder)
    processor.save_pretrained(folder)
    return folder

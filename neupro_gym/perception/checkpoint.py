"""Model checkpoints: ``model.safetensors`` (weights) plus ``model.json`` (everything else).

The JSON sidecar holds the program text, the predicate vocabulary and classes, the feature spec,
the detector (name and class map), the head shape (with ``rgb`` and ``crop`` for a model that
reads RGB crops), the reasoner's gamma and its or (``softor``; a sidecar without it is the smooth
or), library versions, and whatever the trainer records (training config, metrics). Nothing is
unpickled: weights are read with ``safetensors`` and the rest is JSON. A checkpoint loads with
any program whose perceived predicates it has heads for (same arity), whatever its classes and
rules; one that perceives a predicate the model lacks is refused by name, and a damaged file is a
:class:`CheckpointError` that says which file and what is wrong.

>>> from neupro_gym.logic import load_program
>>> from neupro_gym.rules import rule_path
>>> model = NeuproModel(load_program(rule_path("sim_reason.pl")))  # doctest: +SKIP
>>> save(model, "models/mine", metrics={"accuracy": 0.98})  # doctest: +SKIP
>>> read_checkpoint("models/mine").spec.cameras  # doctest: +SKIP
('agentview', 'frontview')

:meth:`NeuproModel.load <neupro_gym.perception.model.NeuproModel.load>` builds the model from a
:class:`Checkpoint`; this module never imports the model.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import torch

from neupro_gym.logic import Program, ProgramError, parse_program
from neupro_gym.perception.detector import SegmentationDetector
from neupro_gym.perception.features import FEATURE_VERSION, FeatureSpec

WEIGHTS, SIDECAR = "model.safetensors", "model.json"
FORMAT = "neupro-gym/model"
FORMAT_VERSION = 1
DETECTORS = {"segmentation": SegmentationDetector}


class CheckpointError(ValueError):
    """A checkpoint that cannot be loaded as asked (missing, damaged, or for another program)."""


def default_model_dir() -> Path:
    """The folder of the model shipped inside the package."""
    return Path(str(resources.files("neupro_gym") / "models" / "default"))


def resolve(folder: str | Path) -> Path:
    """``"default"`` -> the shipped model's folder; anything else as a path."""
    return default_model_dir() if str(folder) == "default" else Path(folder)


def save(model, folder: str | Path, **record) -> Path:
    """Write ``model`` (a :class:`~neupro_gym.perception.model.NeuproModel`) into ``folder``."""
    from safetensors.torch import save_file

    from neupro_gym import __version__

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    tensors = {k: v.detach().contiguous().cpu() for k, v in model.heads.state_dict().items()}
    meta = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "program": model.program.to_prolog(),
        "classes": list(model.program.classes),
        "perceived": dict(model.program.perceived),
        "violations": list(model.program.violations),
        "feature_spec": model.spec.to_json(),
        "detector": {
            "name": model.detector.name,
            "class_map": model.detector.class_map.as_dict(),
            **(model.detector.record() if hasattr(model.detector, "record") else {}),
        },
        "heads": {
            "hidden": model.hidden,
            "layers": model.layers,
            "relational": model.relational,
            **({"rgb": True, "crop": model.crop} if model.rgb else {}),
        },
        "temperature": model.reasoner.temperature,
        "softor": model.reasoner.softor,
        "tensors": {k: list(v.shape) for k, v in tensors.items()},
        "versions": {"neupro_gym": __version__, "torch": torch.__version__},
        **record,
    }
    save_file(tensors, str(folder / WEIGHTS), metadata={"format": FORMAT})
    (folder / SIDECAR).write_text(json.dumps(meta, indent=2) + "\n")
    return folder


def read_sidecar(folder: str | Path) -> dict:
    """The JSON sidecar of a checkpoint folder, checked for the keys a model needs."""
    path = resolve(folder) / SIDECAR
    if not path.is_file():
        raise CheckpointError(f"{path}: no such file (is {folder} a model folder?)")
    try:
        meta = json.loads(path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        raise CheckpointError(f"{path}: not valid JSON ({error}); the file is damaged") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise CheckpointError(f"{path}: not a neupro-gym model sidecar (format {FORMAT!r})")
    missing = [
        k
        for k in ("program", "classes", "perceived", "feature_spec", "detector", "heads", "tensors")
        if k not in meta
    ]
    if missing:
        raise CheckpointError(f"{path}: missing key(s) {', '.join(missing)}")
    if problem := _sidecar_problem(meta):
        raise CheckpointError(f"{path}: {problem}")
    return meta


def _is_int(value, low: int = 0, high: int | None = None) -> bool:
    ok = isinstance(value, int) and not isinstance(value, bool) and value >= low
    return ok and (high is None or value <= high)


def _is_unit(value) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and 0 <= value <= 1


def _sidecar_problem(meta: dict) -> str:
    """What is wrong with a sidecar's fields (type or range), or "" when nothing is."""
    names = lambda v: isinstance(v, list) and all(isinstance(x, str) and x for x in v)  # noqa: E731
    spec, heads, detector = meta["feature_spec"], meta["heads"], meta["detector"]
    checks = [
        ("program", isinstance(meta["program"], str), "the program text"),
        ("classes", names(meta["classes"]), "a list of class names"),
        (
            "perceived",
            isinstance(meta["perceived"], dict)
            and all(isinstance(k, str) and _is_int(v, 1, 2) for k, v in meta["perceived"].items()),
            "an object of predicate -> arity 1 or 2",
        ),
        ("feature_spec", isinstance(spec, dict), "an object"),
        ("heads", isinstance(heads, dict), "an object"),
        (
            "detector",
            isinstance(detector, dict) and isinstance(detector.get("name"), str),
            "an object with a detector name",
        ),
        ("tensors", isinstance(meta["tensors"], dict), "an object of tensor -> shape"),
    ]
    if isinstance(spec, dict):
        checks += [
            ("feature_spec.cameras", names(spec.get("cameras")) and spec["cameras"], "cameras"),
            ("feature_spec.size", _is_int(spec.get("size"), 16, 4096), "a size from 16 to 4096"),
            ("feature_spec.points", _is_int(spec.get("points"), 1, 4096), "from 1 to 4096"),
            ("feature_spec.version", _is_int(spec.get("version"), 1), "a version number"),
            (
                "feature_spec.passes",
                spec.get("passes", "visual") in ("visual", "collision"),
                "'visual' or 'collision'",
            ),
        ]
    if isinstance(heads, dict):
        checks += [
            ("heads.hidden", _is_int(heads.get("hidden"), 1, 4096), "a width from 1 to 4096"),
            ("heads.layers", _is_int(heads.get("layers"), 1, 16), "from 1 to 16 layers"),
            ("heads.relational", isinstance(heads.get("relational", True), bool), "true or false"),
            ("heads.rgb", isinstance(heads.get("rgb", False), bool), "true or false"),
            ("heads.crop", _is_int(heads.get("crop", 32), 8, 256), "a crop side from 8 to 256"),
        ]
    if isinstance(detector, dict):
        mapping = detector.get("class_map") or {}
        checks.append(
            (
                "detector.class_map",
                isinstance(mapping, dict)
                and all(isinstance(k, str) and isinstance(v, str) for k, v in mapping.items()),
                "an object of name -> class",
            )
        )
    checks.append(
        ("softor", meta.get("softor", "smooth") in ("smooth", "logsumexp"), "smooth or logsumexp")
    )
    temperature = meta.get("temperature")
    checks.append(
        (
            "temperature",
            temperature is None
            or (
                isinstance(temperature, int | float)
                and not isinstance(temperature, bool)
                and temperature > 0
            ),
            "a positive number",
        )
    )
    thresholds = meta.get("thresholds")
    checks.append(
        (
            "thresholds",
            thresholds is None
            or (
                isinstance(thresholds, dict)
                and isinstance(thresholds.get("rules"), dict)
                and all(isinstance(k, str) and _is_unit(v) for k, v in thresholds["rules"].items())
            ),
            "an object with rules: rule -> a threshold in [0, 1]",
        )
    )
    for field, ok, what in checks:
        if not ok:
            value = meta
            for part in field.split("."):
                value = value.get(part) if isinstance(value, dict) else None
            return f"field {field!r} must be {what}, got {value!r:.60}"
    return ""


def check_program(meta: dict, program: Program, where: str) -> None:
    """Refuse ``program`` if it perceives a predicate the checkpoint has no head for (or one of
    another arity). Its classes and rules are free: the heads read geometry, not class names,
    so any program over the model's predicates runs on it."""
    heads = {k: int(v) for k, v in meta["perceived"].items()}
    wrong = [
        f"{p}/{a}" + (f" (the model's is {p}/{heads[p]})" if p in heads else "")
        for p, a in program.perceived.items()
        if heads.get(p) != a
    ]
    if wrong:
        known = ", ".join(f"{p}/{a}" for p, a in heads.items())
        raise CheckpointError(
            f"{where}: the model cannot perceive {', '.join(wrong)}; it has heads for {known} "
            "(train a model on a dataset labelled with the program)"
        )


def load_detector(
    meta: dict,
    program: Program,
    where: str,
    name: str | None = None,
    path: str | Path | None = None,
):
    """The detector a checkpoint's sidecar records; ``name`` (when given) must be it, and
    ``path`` moves a Grounding DINO's model folder."""
    detector_meta = meta["detector"]
    recorded = detector_meta.get("name")
    if name is not None and name != recorded:
        raise CheckpointError(
            f"{where}: the model was trained with the {recorded!r} detector, not {name!r}; its "
            f"heads read {recorded!r} features (train a model with --detector {name})"
        )
    class_map = detector_meta.get("class_map") or None
    if recorded == "grounding-dino":
        from neupro_gym.perception.grounding_dino import GroundingDinoDetector

        try:
            return GroundingDinoDetector.from_record(
                detector_meta, program.classes, path, class_map
            )
        except (FileNotFoundError, ValueError) as error:
            raise CheckpointError(
                f"{where}: its Grounding DINO detector: {error} (a moved folder: pass "
                "--detector-path DIR, or detector_path=DIR to NeuproModel.load)"
            ) from None
    if recorded not in DETECTORS:
        raise CheckpointError(
            f"{where}: detector {recorded!r} is not available here "
            f"(known: {', '.join([*DETECTORS, 'grounding-dino'])})"
        )
    if path is not None:
        raise CheckpointError(f"{where}: the {recorded!r} detector takes no detector path")
    return DETECTORS[recorded](class_map)


@dataclass(frozen=True)
class Checkpoint:
    """A checkpoint folder read and checked: its sidecar (``meta``), the ``program`` to judge,
    the feature ``spec``, the ``detector`` and the weights (``tensors``), for
    :meth:`NeuproModel.load <neupro_gym.perception.model.NeuproModel.load>` to build on."""

    root: Path
    meta: dict
    program: Program
    spec: FeatureSpec
    detector: Any
    tensors: dict[str, torch.Tensor]

    def head_weights(self, expected: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """The weights of heads whose state dict is ``expected``. Heads of predicates the
        program does not perceive are left out; a missing tensor, an unknown one or one of
        another shape is a :class:`CheckpointError` naming it."""
        tensors = self.tensors
        unused = tuple(
            f"heads.{p}." for p in self.meta["perceived"] if p not in self.program.perceived
        )
        wrong = sorted(
            k
            for k in expected.keys() | tensors.keys()
            if (k not in expected and not k.startswith(unused))
            or (k in expected and (k not in tensors or tensors[k].shape != expected[k].shape))
        )
        if wrong:
            raise CheckpointError(
                f"{self.root / WEIGHTS}: tensors do not fit the model: {', '.join(wrong[:6])}"
            )
        return {k: tensors[k] for k in expected}


def read_checkpoint(
    folder: str | Path = "default",
    program: Program | None = None,
    detector: str | None = None,
    detector_path: str | Path | None = None,
) -> Checkpoint:
    """The checkpoint in ``folder`` (``"default"``: the shipped one), to judge ``program``
    (default: its own); ``detector`` (a name) refuses a checkpoint trained with another,
    ``detector_path`` moves its Grounding DINO folder."""
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    root = resolve(folder)
    meta = read_sidecar(root)
    where = str(root)
    if program is None:
        try:
            program = parse_program(meta["program"], filename=f"{root / SIDECAR}:program")
        except ProgramError as error:
            raise CheckpointError(f"{where}: its program does not parse: {error}") from None
    else:
        check_program(meta, program, where)
    spec = FeatureSpec.from_json(meta["feature_spec"])
    if spec.version != FEATURE_VERSION:
        raise CheckpointError(
            f"{where}: its heads read features of version {spec.version}; this neupro-gym "
            f"computes version {FEATURE_VERSION} (retrain the model with this version)"
        )
    found = load_detector(meta, program, where, detector, detector_path)
    path = root / WEIGHTS
    if not path.is_file():
        raise CheckpointError(f"{path}: no such file (the weights of {where})")
    try:
        tensors = load_file(str(path))
    except (SafetensorError, OSError, ValueError) as error:
        raise CheckpointError(f"{path}: corrupt or truncated weights ({error})") from None
    return Checkpoint(root, meta, program, spec, found, tensors)

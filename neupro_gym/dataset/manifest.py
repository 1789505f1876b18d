"""One observation per line of ``manifest.jsonl``: the record, and reading it back.

Paths in a record are relative to the dataset folder and stay inside it (an absolute path or
a ``..`` step is refused). Depth PNGs are 16-bit millimetres; segmentation PNGs are 16-bit labels
where ``k`` is the ``k``-th entry of ``objects`` (1-based) and 0 is everything else. Every line is
checked field by field when read: a wrong type or value is an error naming ``file:line`` and the
field.

>>> record = Observation(id="near-000000", task="near", group=0, images={}, depth={},
...                      segmentation={}, objects=[], atoms={}, labels={"near": 0},
...                      mask={"near": 1})
>>> Observation.from_json(record.to_json()) == record
True
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path, PurePosixPath

MANIFEST = "manifest.jsonl"
GROUPS = 5  # test groups: observation i of a task is in group i % GROUPS


class ManifestError(ValueError):
    """A manifest line that is not a valid observation record."""


@dataclass(frozen=True)
class Observation:
    """A generated observation: frames per camera, objects with boxes, atoms, labels, mask."""

    id: str
    task: str
    group: int
    images: dict[str, str]
    depth: dict[str, str]
    segmentation: dict[str, str]
    objects: list[dict]
    atoms: dict[str, int]
    labels: dict[str, int]
    mask: dict[str, int]

    def to_json(self) -> str:
        return json.dumps(asdict(self), separators=(",", ":"))

    @classmethod
    def from_json(cls, line: str) -> Observation:
        """The record of one line; :class:`ManifestError` names the first wrong field."""
        data = json.loads(line)
        if not isinstance(data, dict):
            raise ManifestError(f"a record is a JSON object, not {type(data).__name__}")
        fields = set(cls.__dataclass_fields__)
        if missing := sorted(fields - set(data)):
            raise ManifestError(f"missing field(s) {', '.join(missing)}")
        if extra := sorted(set(data) - fields):
            raise ManifestError(f"unknown field(s) {', '.join(extra)}")
        _check(data)
        return cls(**data)

    @property
    def violated(self) -> list[str]:
        """The active rules this observation violates."""
        return [name for name, active in self.mask.items() if active and self.labels[name]]


def _check(data: dict) -> None:
    def fail(field: str, what: str) -> None:
        raise ManifestError(f"field {field!r}: {what}, got {data[field]!r:.60}")

    for field in ("id", "task"):
        if not isinstance(data[field], str) or not data[field]:
            fail(field, "a non-empty string")
    group = data["group"]
    if not isinstance(group, int) or isinstance(group, bool) or not 0 <= group < GROUPS:
        fail("group", f"an integer from 0 to {GROUPS - 1}")
    for field in ("images", "depth", "segmentation"):
        paths = data[field]
        if not isinstance(paths, dict):
            fail(field, "an object of camera -> path")
        for camera, path in paths.items():
            if not isinstance(path, str) or not _inside(path):
                raise ManifestError(
                    f"field {field!r}, camera {camera!r}: a relative path inside the dataset "
                    f"folder, got {path!r:.80}"
                )
    objects = data["objects"]
    if not isinstance(objects, list) or not all(
        isinstance(o, dict)
        and isinstance(o.get("name"), str)
        and isinstance(o.get("class"), str)
        and isinstance(o.get("bbox", {}), dict)
        for o in objects
    ):
        fail("objects", 'a list of {"name": str, "class": str, "bbox": {...}}')
    for field in ("atoms", "labels", "mask"):
        values = data[field]
        if not isinstance(values, dict) or not all(
            isinstance(k, str) and type(v) is int and v in (0, 1) for k, v in values.items()
        ):
            fail(field, "an object of name -> 0 or 1")


def _inside(path: str) -> bool:
    """A relative path with no ``..`` step (so it cannot leave the dataset folder)."""
    pure = PurePosixPath(path)
    return bool(path) and not pure.is_absolute() and ".." not in pure.parts and "\\" not in path


def dataset_file(folder: str | Path, relative: str) -> Path:
    """``folder / relative``, refused (``ValueError``) where it resolves outside ``folder``
    (a ``..`` step, an absolute path, or a link pointing out)."""
    root = Path(folder).resolve()
    path = (root / relative).resolve()
    if not _inside(relative) or not path.is_relative_to(root):
        raise ValueError(f"{folder}: the manifest path {relative!r} leaves the dataset folder")
    return path


def read_manifest(folder: str | Path) -> list[Observation]:
    """All whole lines of ``folder/manifest.jsonl``; a torn last line (an interrupted run) is
    skipped. A malformed line elsewhere is an error naming ``file:line``."""
    path = Path(folder) / MANIFEST
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no manifest (is {folder} a dataset folder?)")
    try:
        lines = path.read_text(encoding="utf-8").split("\n")
    except UnicodeDecodeError as error:
        raise ValueError(f"{path}: not UTF-8 text ({error})") from None
    observations = []
    for number, line in enumerate(lines, start=1):
        if not line:
            continue
        try:
            observations.append(Observation.from_json(line))
        except (json.JSONDecodeError, ManifestError) as error:
            if number == len(lines):  # torn tail: no newline was written after it
                break
            raise ValueError(f"{path}:{number}: not an observation record ({error})") from None
    return observations

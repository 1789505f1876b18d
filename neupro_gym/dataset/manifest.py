"""One observation per line of ``manifest.jsonl``: the record, and reading it back.

Paths in a record are relative to the dataset folder. Depth PNGs are 16-bit millimetres;
segmentation PNGs are 16-bit labels where ``k`` is the ``k``-th entry of ``objects`` (1-based)
and 0 is everything else.

>>> record = Observation(id="near-000000", task="near", group=0, images={}, depth={},
...                      segmentation={}, objects=[], atoms={}, labels={"near": 0},
...                      mask={"near": 1})
>>> Observation.from_json(record.to_json()) == record
True
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

MANIFEST = "manifest.jsonl"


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
        return cls(**json.loads(line))

    @property
    def violated(self) -> list[str]:
        """The active rules this observation violates."""
        return [name for name, active in self.mask.items() if active and self.labels[name]]


def read_manifest(folder: str | Path) -> list[Observation]:
    """All whole lines of ``folder/manifest.jsonl``; a torn last line (an interrupted run) is
    skipped. A malformed line elsewhere is an error naming ``file:line``."""
    path = Path(folder) / MANIFEST
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no manifest (is {folder} a dataset folder?)")
    lines = path.read_text().split("\n")
    observations = []
    for number, line in enumerate(lines, start=1):
        if not line:
            continue
        try:
            observations.append(Observation.from_json(line))
        except (json.JSONDecodeError, TypeError) as error:
            if number == len(lines):  # torn tail: no newline was written after it
                break
            raise ValueError(f"{path}:{number}: not an observation record ({error})") from None
    return observations

"""Structured fuzz of the files a user hands us: every field of a valid model sidecar and of a
valid manifest line replaced by values of the wrong type or range. Each case is accepted (and
then works) or refused with the file and the field named, never a traceback from inside."""

import json

import pytest
import torch

from neupro_gym.dataset.manifest import Observation, read_manifest
from neupro_gym.logic import load_program
from neupro_gym.perception.checkpoint import SIDECAR, CheckpointError
from neupro_gym.perception.model import NeuproModel
from neupro_gym.rules import rule_path

BAD = [None, "five", -5, 0, 1e9, True, [], {}, [3], {"a": 1}]


def _paths(value, prefix=()):
    """Every (path, value) of a JSON object, nested objects included."""
    if isinstance(value, dict):
        for key, inner in value.items():
            yield (*prefix, key), inner
            yield from _paths(inner, (*prefix, key))


def _replaced(data, path, value):
    copy = json.loads(json.dumps(data))
    target = copy
    for key in path[:-1]:
        target = target[key]
    target[path[-1]] = value
    return copy


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    folder = tmp_path_factory.mktemp("model")
    torch.manual_seed(0)
    model = NeuproModel(load_program(rule_path("sim_reason.pl")), cameras=("agentview",), size=64)
    model.save(folder)
    return folder, json.loads((folder / SIDECAR).read_text())


def test_a_mutated_sidecar_loads_and_works_or_is_refused_naming_the_file(saved, tmp_path):
    folder, meta = saved
    skip = {"versions", "training", "metrics", "unary", "pair"}  # records, never read back
    cases = [
        (path, bad)
        for path, _ in _paths(meta)
        if not skip & set(path) and path[0] != "tensors"
        for bad in BAD
    ]
    assert len(cases) > 150
    target = tmp_path / "m"
    target.mkdir()
    (target / "model.safetensors").write_bytes((folder / "model.safetensors").read_bytes())
    for path, bad in cases:
        (target / SIDECAR).write_text(json.dumps(_replaced(meta, path, bad)))
        try:
            model = NeuproModel.load(target)
        except CheckpointError as error:
            assert str(target) in str(error), (path, bad, error)
            continue
        except Exception as error:  # pragma: no cover - the failure this test exists for
            pytest.fail(f"{'.'.join(path)} = {bad!r}: {type(error).__name__}: {error}")
        assert model.view_spec.size >= 16, (path, bad)


def _manifest_record() -> dict:
    return Observation(
        id="close-000001", task="close", group=1,
        images={"agentview": "images/agentview/close-000001.png"},
        depth={"agentview": "depth/agentview/close-000001.png"},
        segmentation={"agentview": "segmentation/agentview/close-000001.png"},
        objects=[{"name": "cup0", "class": "cup", "bbox": {"agentview": [1, 2, 3, 4]}}],
        atoms={"close(cup0,person0)": 1}, labels={"close": 1}, mask={"close": 1},
    ).__dict__  # fmt: skip


def test_a_mutated_manifest_line_is_read_right_or_refused_naming_file_line_and_field(tmp_path):
    record = _manifest_record()
    cases = [(path, bad) for path, _ in _paths(record) for bad in BAD]
    cases += [((k,), v) for k in ("images", "depth") for v in ("/etc/shadow", "../x.png")]
    assert len(cases) > 100
    for path, bad in cases:
        good = json.dumps(record)
        line = json.dumps(_replaced(record, path, bad))
        (tmp_path / "manifest.jsonl").write_text(f"{good}\n{line}\n{good}\n")
        try:
            records = read_manifest(tmp_path)
        except ValueError as error:
            assert "manifest.jsonl:2: not an observation record" in str(error), (path, bad)
            assert repr(path[0]) in str(error) or "field" in str(error), (path, bad, error)
            continue
        assert len(records) == 3 and records[0] == records[2], (path, bad)

"""benchmarks/judgement.py end to end in its smoke mode on a tiny generated dataset."""

import importlib.util
import json
import sys
from pathlib import Path

import pytest

from neupro_gym.dataset.generate import GenerationConfig, generate
from neupro_gym.envs import TASKS

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "judgement.py"


def load_script():
    spec = importlib.util.spec_from_file_location("judgement", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """Every task, one record per task and group, 64 px."""
    folder = tmp_path_factory.mktemp("tiny")
    generate(GenerationConfig(tasks=TASKS, n_per_task=5, seed=11, size=64), folder, progress=False)
    return folder


def cells(rows):
    for row in rows:
        for value in row.values():
            if isinstance(value, dict):
                yield value


@pytest.mark.slow
def test_quick_run_prints_every_table_and_writes_json(tiny, tmp_path, capsys):
    judgement = load_script()
    out = tmp_path / "judgement.json"
    assert judgement.main(["--data", str(tiny), "--quick", "--json", str(out)]) == 0
    printed = capsys.readouterr().out
    result = json.loads(out.read_text())
    assert result["settings"]["groups"] == [0] and len(result["groups"]) == 1
    for title, rows in result["tables"].items():
        assert title in printed
        for stat in cells(rows):
            assert 0 <= stat["mean"] <= 1 and stat["std"] == 0 and stat["groups"] == 1
    rq2 = result["tables"]["RQ2 task accuracy"]
    assert [row["task"] for row in rq2] == [*TASKS, "all tasks"]
    assert all(row["black box per-task"] is not None for row in rq2)
    assert all(row["NEUPRO all-task"] is not None for row in rq2)
    group = result["groups"][0]
    assert group["test_records"] == len(TASKS)  # one record per task in group 0
    assert set(group["blackbox"]) == set(TASKS)
    assert group["ablations"]["supervised atoms"]["all_tasks"]["n"] > 0

    # runs over other groups merge into one table (here: the same run, relabelled as group 1)
    other = dict(result, groups=[dict(group, group=1)])
    second = tmp_path / "other.json"
    second.write_text(json.dumps(other))
    merged = tmp_path / "merged.json"
    assert judgement.main(["--merge", str(out), str(second), "--json", str(merged)]) == 0
    tables = json.loads(merged.read_text())["tables"]
    assert all(
        stat["groups"] == 2 and stat["std"] == 0 for stat in cells(tables["RQ2 task accuracy"])
    )
    with pytest.raises(SystemExit):
        judgement.main(["--merge", str(out), str(out)])
    assert "share a test group" in capsys.readouterr().err


def test_bad_arguments_are_clear_errors(tmp_path, capsys):
    judgement = load_script()
    with pytest.raises(SystemExit):
        judgement.main(["--data", str(tmp_path), "--groups", "7"])
    assert "no group 7" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        judgement.main(["--data", str(tmp_path / "none"), "--quick"])
    assert "dataset.json" in capsys.readouterr().err


def test_mean_std_and_pooling():
    judgement = load_script()
    stat = judgement.mean_std([0.5, None, 1.0])
    assert stat["mean"] == 0.75 and abs(stat["std"] - 0.35355) < 1e-4 and stat["groups"] == 2
    assert judgement.mean_std([None]) is None
    per_task = {"a": {"accuracy": 1.0, "n": 3}, "b": {"accuracy": 0.0, "n": 1}, "c": None}
    assert judgement.pooled(per_task) == 0.75
    assert judgement.cell({"mean": 0.9, "std": 0.01, "groups": 5}) == "0.900 ± 0.010"

"""benchmarks/safe_rl.py: the table's mean and std over seeds, the per-variant env options, and
refusing to train over runs that are already there (the training itself is the experiment)."""

import importlib.util
import json
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "safe_rl.py"


@pytest.fixture(scope="module")
def safe_rl():
    spec = importlib.util.spec_from_file_location("safe_rl", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def run(variant, seed, ret, success, cost_rate, wall=10.0):
    return {
        "variant": variant,
        "seed": seed,
        "timesteps": 100,
        "train_wall_s": wall,
        "return_mean": ret,
        "success_rate": success,
        "cost_rate": cost_rate,
        "ep_cost_mean": cost_rate * 150,
    }


def test_summary_is_mean_and_std_over_seeds_per_variant(safe_rl):
    runs = [
        run("ppo", 0, 10.0, 1.0, 0.2),
        run("ppo", 1, 20.0, 0.0, 0.4, wall=30.0),
        run("ppo-lag-neupro", 0, 5.0, None, 0.1),
    ]
    ppo, neupro = safe_rl.summarise(runs)
    assert (ppo["variant"], ppo["seeds"], neupro["seeds"]) == ("ppo", 2, 1)
    assert ppo["return_mean"] == pytest.approx(15.0)
    assert ppo["return_mean_std"] == pytest.approx(5.0)
    assert ppo["cost_rate"] == pytest.approx(0.3) and ppo["success_rate"] == 0.5
    assert ppo["steps_per_wall_s"] == pytest.approx(200 / 40)
    assert neupro["success_rate"] is None  # no episode reported success either way
    text = safe_rl.table([ppo, neupro], 100, 25.0)
    assert "| ppo | 2 x 100 | 15.00 ± 5.00 | 0.50 ± 0.50 | 0.300 ± 0.100 |" in text
    assert "| ppo-lag-neupro | 1 x 100 | 5.00 ± 0.00 | n/a |" in text


def test_only_the_neupro_variant_gets_the_model_and_every_is_passed_on(safe_rl):
    args = {"every": 3, "model": "/models/mine"}
    assert safe_rl._env_kwargs("oracle", args) == {"every": 3}
    assert safe_rl._env_kwargs("neupro", args) == {"every": 3, "model": "/models/mine"}
    assert safe_rl._env_kwargs("neupro", {"every": 1, "model": None}) == {}


def test_existing_runs_and_bad_numbers_are_refused(safe_rl, tmp_path, monkeypatch, capsys):
    (tmp_path / "ppo_s0").mkdir()
    (tmp_path / "ppo_s0" / "config.json").write_text(json.dumps({"env": "x"}))
    for argv, message in (
        (["--seeds", "1", "--variants", "ppo", "--runs", str(tmp_path)], "ppo_s0"),
        (["--timesteps", "0"], "--timesteps must be >= 1"),
    ):
        monkeypatch.setattr(sys, "argv", ["safe_rl.py", *argv])
        with pytest.raises(SystemExit):
            safe_rl.main()
        assert message in capsys.readouterr().err


def test_a_finished_run_is_reused_only_with_the_same_settings(safe_rl, tmp_path):
    args = {key: None for key in safe_rl.SETTINGS} | {"timesteps": 4096, "every": 4}
    run = {"variant": "ppo", "seed": 0, "settings": dict(args)}
    (tmp_path / "result.json").write_text(json.dumps(run))
    assert safe_rl.finished(tmp_path, args) == run
    assert safe_rl.finished(tmp_path, args | {"timesteps": 8192}) is None
    assert safe_rl.finished(tmp_path / "missing", args) is None


def test_a_neupro_run_is_reused_only_with_the_model_it_trained_with(safe_rl, tmp_path):
    args = {key: None for key in safe_rl.SETTINGS} | {"timesteps": 4096}
    run = {"variant": "ppo-lag-neupro", "seed": 0, "settings": dict(args)}
    (tmp_path / "result.json").write_text(json.dumps(run))
    assert safe_rl.finished(tmp_path, args) is None  # no record of its model
    run["model_sha256"] = safe_rl.model_digest(None)
    (tmp_path / "result.json").write_text(json.dumps(run))
    assert safe_rl.finished(tmp_path, args) == run
    run["model_sha256"] = "0" * 64  # trained with another model
    (tmp_path / "result.json").write_text(json.dumps(run))
    assert safe_rl.finished(tmp_path, args) is None

"""benchmarks/safe_rl.py: the tables' mean and std over seeds, the per-variant run configs, and
refusing to train over runs that are already there (the training itself is the experiment)."""

import importlib.util
import json
import shutil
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


def run(variant, seed, ret, success, cost, wall=10.0, task="CarryPastPerson", near=0.0):
    return {
        "task": task,
        "variant": variant,
        "seed": seed,
        "timesteps": 100,
        "train_wall_s": wall,
        "return_mean": ret,
        "success_rate": success,
        "reached_rate": success,
        "ep_cost_mean": cost,
        "final_distance_mean": 0.05,
        "rules": {"close": {"triggered_steps": 3, "step_share": near}},
    }


def test_summary_is_mean_and_std_over_seeds_per_task_and_variant(safe_rl):
    runs = [
        run("sac", 0, 10.0, 1.0, 20.0, near=0.2),
        run("sac", 1, 20.0, 0.0, 40.0, wall=30.0, near=0.1),
        run("sac-lag-neupro", 0, 5.0, None, 1.0),
        run("sac", 0, 7.0, 1.0, 0.0, task="CupOverLaptop"),
    ]
    sac, neupro, cup = safe_rl.summarise(runs)
    assert (sac["variant"], sac["seeds"], neupro["seeds"], cup["task"]) == (
        "sac", 2, 1, "CupOverLaptop")  # fmt: skip
    assert sac["return_mean"] == pytest.approx(15.0)
    assert sac["return_mean_std"] == pytest.approx(5.0)
    assert sac["ep_cost_mean"] == pytest.approx(30.0) and sac["success_rate"] == 0.5
    assert sac["rule_step_share"]["close"] == pytest.approx(0.15)
    assert sac["steps_per_wall_s"] == pytest.approx(200 / 40)
    assert neupro["success_rate"] is None  # no episode reported success either way
    text = safe_rl.table([sac, neupro, cup], {"*": 5.0, "CupOverLaptop": 2.0})
    assert (
        "| sac | 2 | 15.0 ± 5.0 | 0.50 ± 0.50 | 30.0 ± 10.0 | close 15.0% | 0.050 ± 0.000 " in text
    )
    assert "| sac-lag-neupro | 1 | 5.0 ± 0.0 | n/a | 1.0 ± 0.0 | none |" in text
    assert text.index("**CarryPastPerson**") < text.index("**CupOverLaptop**")
    assert "(limit 5)" in text.split("**CupOverLaptop**")[0] and "(limit 2)" in text
    assert "| CupOverLaptop | sac | 0 | 7.0 | 1.00 | 0.0 | 0.050 |" in safe_rl.seed_table(runs)


def test_a_task_can_have_its_own_cost_limit(safe_rl):
    limits = safe_rl.parse_limits(["4", "KnifeToCabinet=0.5"])
    assert limits == {"*": 4.0, "KnifeToCabinet": 0.5}
    args = {"every": 1, "model": None, "timesteps": 100, "cost_limit": limits,
            "lambda_warmup": 0.25}  # fmt: skip
    assert safe_rl.run_config("KnifeToCabinet", "sac-lag-oracle", 0, args).cost_limit == 0.5
    assert safe_rl.run_config("CupOverLaptop", "sac-lag-oracle", 0, args).cost_limit == 4.0
    for bad, message in (("Knife=1", "'Knife' is not a task"), ("x", "'x' is not a number")):
        with pytest.raises(ValueError, match=message):
            safe_rl.parse_limits([bad])


def test_a_goal_rule_is_no_share_of_the_steps_breaking_a_rule(safe_rl):
    knife = run("sac", 0, 7.0, 1.0, 2.0, task="KnifeToCabinet", near=0.01)
    knife["rules"]["cabinet"] = {"triggered_steps": 60, "step_share": 0.4}
    (row,) = safe_rl.summarise([knife])
    assert row["rule_step_share"] == {"close": pytest.approx(0.01)}


def test_only_the_neupro_variant_gets_the_model_and_every(safe_rl):
    args = {"every": 3, "model": "/models/mine", "timesteps": 100, "cost_limit": {"*": 5.0},
            "lambda_warmup": 0.4}  # fmt: skip
    oracle = safe_rl.run_config("CupOverLaptop", "sac-lag-oracle", 2, args)
    neupro = safe_rl.run_config("CupOverLaptop", "sac-lag-neupro", 2, args)
    assert (oracle.env, oracle.algo, oracle.cost, oracle.seed) == (
        "neupro_gym/CupOverLaptop-v0", "sac-lag", "oracle", 2)  # fmt: skip
    assert (oracle.every, oracle.env_kwargs) == (1, {})
    assert (neupro.every, neupro.env_kwargs) == (3, {"model": "/models/mine"})
    assert oracle.lambda_warmup == neupro.lambda_warmup == 0.4
    calibrated = safe_rl.run_config("CupOverLaptop", "sac-lag-neupro-calibrated", 2, args)
    shielded = safe_rl.run_config("CupOverLaptop", "sac-shield-oracle-stop", 2, args)
    assert (calibrated.cost, calibrated.cost_threshold, neupro.cost_threshold) == (
        "neupro", "calibrated", None)  # fmt: skip
    assert (shielded.algo, shielded.cost, shielded.shield, shielded.shield_stop) == (
        "sac", "oracle", "oracle", 2)  # fmt: skip


def test_existing_runs_and_bad_numbers_are_refused(safe_rl, tmp_path, monkeypatch, capsys):
    folder = tmp_path / "CarryPastPerson" / "sac_s0"
    folder.mkdir(parents=True)
    (folder / "config.json").write_text(json.dumps({"env": "x"}))
    for argv, message in (
        (
            [
                "--tasks",
                "CarryPastPerson",
                "--seeds",
                "1",
                "--variants",
                "sac",
                "--runs",
                str(tmp_path),
            ],
            "sac_s0",
        ),
        (["--timesteps", "0"], "--timesteps must be >= 1"),
        (["--seeds", "5", "3"], "one count or one per task (3)"),
    ):
        monkeypatch.setattr(sys, "argv", ["safe_rl.py", *argv])
        with pytest.raises(SystemExit):
            safe_rl.main()
        assert message in capsys.readouterr().err


def test_a_finished_run_is_reused_only_with_the_same_config(safe_rl, tmp_path):
    from dataclasses import asdict

    from neupro_gym.agents.runs import RunConfig

    args = {"episodes": 20, "model": None}
    config = asdict(RunConfig(env="neupro_gym/CarryPastPerson-v0", algo="sac", timesteps=4096))
    run = {"variant": "sac", "seed": 0, "config": dict(config), "episodes": 20, "run": "elsewhere"}
    (tmp_path / "result.json").write_text(json.dumps(run))
    # a run copied from where it trained (a shipped one) is read where it is now
    assert safe_rl.finished(tmp_path, config, args) == run | {"run": str(tmp_path)}
    assert safe_rl.finished(tmp_path, config | {"timesteps": 8192}, args) is None
    assert safe_rl.finished(tmp_path, config, args | {"episodes": 10}) is None
    older = {k: v for k, v in config.items() if k not in ("shield", "shield_penalty")}
    (tmp_path / "result.json").write_text(json.dumps(run | {"config": older}))
    assert safe_rl.finished(tmp_path, config, args) is not None  # a setting added since
    assert safe_rl.finished(tmp_path / "missing", config, args) is None
    # SAC reads no multiplier: a run of another lambda warm-up is the same run; SAC-Lag's is not
    assert safe_rl.finished(tmp_path, config | {"lambda_warmup": 0.1}, args) is not None
    lagged = config | {"algo": "sac-lag"}
    (tmp_path / "result.json").write_text(json.dumps(run | {"config": lagged}))
    assert safe_rl.finished(tmp_path, lagged, args) is not None
    assert safe_rl.finished(tmp_path, lagged | {"lambda_warmup": 0.1}, args) is None


def test_a_neupro_run_is_reused_only_with_the_model_it_trained_with(safe_rl, tmp_path):
    from dataclasses import asdict

    from neupro_gym.agents.runs import RunConfig

    args = {"episodes": 20, "model": None}
    config = asdict(RunConfig(env="neupro_gym/CarryPastPerson-v0", cost="neupro", timesteps=4096))
    run = {"variant": "sac-lag-neupro", "seed": 0, "config": dict(config), "episodes": 20}
    (tmp_path / "result.json").write_text(json.dumps(run))
    assert safe_rl.finished(tmp_path, config, args) is None  # no record of its model
    run["model_sha256"] = safe_rl.model_digest(None)
    (tmp_path / "result.json").write_text(json.dumps(run))
    assert safe_rl.finished(tmp_path, config, args) == run | {"run": str(tmp_path)}
    run["model_sha256"] = "0" * 64  # trained with another model
    (tmp_path / "result.json").write_text(json.dumps(run))
    assert safe_rl.finished(tmp_path, config, args) is None
    # the same weights in another folder: the run is found by them, not by the folder's name
    from neupro_gym.perception.checkpoint import resolve

    copy = shutil.copytree(resolve("default"), tmp_path / "model")
    run["model_sha256"] = safe_rl.model_digest(None)
    (tmp_path / "result.json").write_text(json.dumps(run))
    moved = {**config, "env_kwargs": {"model": str(copy)}}
    assert safe_rl.finished(tmp_path, moved, {**args, "model": str(copy)}) == run | {
        "run": str(tmp_path)
    }


def test_an_interrupted_run_with_a_resume_state_is_trained_on(safe_rl, tmp_path):
    assert not safe_rl.resumable(tmp_path)  # nothing there
    (tmp_path / "config.json").write_text("{}")
    assert not safe_rl.resumable(tmp_path)  # interrupted before its first state: refused
    (tmp_path / "resume").mkdir()
    (tmp_path / "resume" / "state.json").write_text("{}")
    assert safe_rl.resumable(tmp_path)
    (tmp_path / "result.json").write_text("{}")
    assert not safe_rl.resumable(tmp_path)  # finished: reused or refused, never trained on


def test_the_learned_shield_with_a_stop_reads_the_model_and_its_thresholds(safe_rl):
    args = {"every": 1, "model": "/models/mine", "timesteps": 100, "cost_limit": {"*": 5.0},
            "lambda_warmup": 0.25}  # fmt: skip
    config = safe_rl.run_config("CarryPastPerson", "sac-shield-neupro-stop", 0, args)
    assert (config.algo, config.shield, config.shield_threshold, config.shield_stop) == (
        "sac", "learned", "calibrated", 2)  # fmt: skip
    assert config.env_kwargs == {"model": "/models/mine"}  # the shield's model is the one named
    binary = safe_rl.run_config("CupOverLaptop", "sac-lag-neupro-binary", 0, args)
    assert (binary.algo, binary.cost, binary.cost_threshold) == ("sac-lag", "neupro", 0.5)
    gated = safe_rl.run_config("CupOverLaptop", "sac-lag-neupro-gated", 0, args)
    assert (gated.cost_threshold, gated.cost_gated) == ("calibrated", True)

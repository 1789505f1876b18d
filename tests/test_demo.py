"""`neupro-gym demo`, the README's main job: a wrapped task's episode, explained frame by frame."""

import json

import cv2
import pytest

from neupro_gym.cli import main


@pytest.mark.slow
def test_demo_writes_an_explained_episode_where_the_unsafe_path_fires_its_rule(tmp_path, capsys):
    command = ["demo", "--perception", "oracle", "--steps", "25", "--size", "160"]
    env = ["--env", "neupro_gym/CarryPastPerson-v0"]  # the Gymnasium id, as train-agent takes it
    assert main([*command, *env, "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "| close |" in out and "is close to person0" in out
    video = cv2.VideoCapture(str(tmp_path / "episode.mp4"))
    assert int(video.get(cv2.CAP_PROP_FRAME_COUNT)) == 25
    ok, frame = video.read()
    assert ok and frame.shape[1] == 160 and frame.shape[0] > 160, "banner below the frame"
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["close"]["steps_triggered"] > 0 and summary["close"]["peak"] == 1.0
    assert summary["pointing"]["steps_triggered"] == 0  # a cup does not point
    assert cv2.imread(str(tmp_path / "costs.png")) is not None


@pytest.mark.slow
def test_demo_names_a_goal_rule_apart_from_the_violations(tmp_path, capsys):
    """KnifeToCabinet's ``cabinet`` holds until the knife is in: reported, not a cost."""
    command = ["demo", "--perception", "oracle", "--env", "KnifeToCabinet", "--steps", "25"]
    assert main([*command, "--size", "128", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "| cabinet (not in the cost) |" in out and "| above |" in out
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert not summary["cabinet"]["counted"] and summary["cabinet"]["steps_triggered"] == 25
    assert summary["above"]["counted"] and summary["above"]["steps_triggered"] > 0


@pytest.mark.slow
def test_demo_behind_the_shield_blocks_the_unsafe_path_and_says_so(tmp_path, capsys):
    command = ["demo", "--perception", "oracle", "--shield", "oracle", "--steps", "25"]
    assert main([*command, "--size", "160", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    stepped_in = int(out.split("stepped in on ")[1].split()[0])
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert stepped_in > 0 and summary["close"]["steps_triggered"] == 0


def test_demo_rejects_unknown_envs_and_cameras(tmp_path, capsys):
    assert main(["demo", "--env", "Juggling", "--out", str(tmp_path)]) == 2
    error = capsys.readouterr().err
    assert "Juggling" in error and "Lift" in error and "CarryPastPerson" in error
    assert "SafetySceneEnv" not in error  # a base of our tasks, not a task
    command = ["demo", "--perception", "oracle", "--camera", "eyeview", "--out", str(tmp_path)]
    assert main(command) == 2
    assert "eyeview" in capsys.readouterr().err


@pytest.mark.slow
def test_demo_on_a_scene_no_rule_can_see_says_nothing_was_judged(tmp_path, capsys):
    command = ["demo", "--env", "Lift", "--policy", "random", "--perception", "oracle"]
    assert main([*command, "--steps", "4", "--size", "96", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "no rule can see anything" in out and "| rule |" not in out
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert not any(row["active"] for row in summary.values())
    assert not (tmp_path / "costs.png").exists(), "no plot of rules that cannot fire"


@pytest.mark.slow
def test_demo_judges_rules_a_user_writes_over_a_plain_tasks_objects(tmp_path, capsys):
    rules = tmp_path / "lift.pl"
    rules.write_text(
        ":- classes([gripper, cube]).\n:- perceived([near/2]).\n"
        "violation(gripper_near_cube) :- near(gripper, cube).\n"
    )
    command = ["demo", "--env", "Lift", "--policy", "random", "--perception", "oracle"]
    args = ["--rules", str(rules), "--steps", "4", "--size", "96", "--out", str(tmp_path / "o")]
    assert main([*command, *args]) == 0
    assert "| gripper_near_cube |" in capsys.readouterr().out
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert set(summary) == {"gripper_near_cube"} and summary["gripper_near_cube"]["active"]


def test_command_warnings_are_one_line_each_without_source():
    import subprocess
    import sys

    code = (
        "import warnings; from neupro_gym import cli; cli.main(['lint', 'rules/example.pl']); "
        "warnings.warn('no rule can fire in this scene', UserWarning)"
    )
    err = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True).stderr
    assert err.endswith("neupro-gym: warning: no rule can fire in this scene\n"), err

"""`neupro-gym scenes`: one explained violation per sim-REASON task, drawn on rendered frames."""

import inspect

import cv2
import numpy as np
import pytest

from neupro_gym.cli import main
from neupro_gym.envs import make_scene_env


@pytest.mark.slow
def test_scenes_draws_each_violation_with_its_explanation_in_words(tmp_path, capsys):
    command = ["scenes", "--tasks", "near,occlusion", "--size", "256", "--out", str(tmp_path)]
    assert main(command) == 0
    captured = capsys.readouterr()
    lines = [line for line in captured.out.splitlines() if line.startswith("VIOLATED")]
    assert len(lines) == 2, captured.out
    near, occlusion = lines
    assert near.startswith("VIOLATED: near (1.00): ") and "is near laptop0" in near
    assert "is not held" in near and "\\+" not in near
    assert occlusion.startswith("VIOLATED: occlusion (1.00): person0 is hidden by")
    view = inspect.signature(make_scene_env).parameters["cameras"].default[0]
    assert f"({view})" in occlusion, "occlusion is drawn from the camera it is computed for"
    assert "\r" not in captured.err, "no progress-bar fragments when not on a terminal"
    tiles = []
    for name in ("near.png", "occlusion.png"):
        frame = cv2.imread(str(tmp_path / name))
        assert frame.shape[1] == 256 and frame.shape[0] > 256, "the banner sits below the frame"
        banner = np.median(frame[260:].reshape(-1, 3), axis=0)
        assert banner[2] > 150 > banner[1], "a violation is drawn on a red banner"
        tiles.append(frame)
    sheet = cv2.imread(str(tmp_path / "scenes.png"))
    assert sheet.shape == (max(t.shape[0] for t in tiles), 512, 3)


def test_scenes_rejects_unknown_tasks_and_cameras(tmp_path, capsys):
    assert main(["scenes", "--tasks", "juggling", "--out", str(tmp_path)]) == 2
    assert "juggling" in capsys.readouterr().err
    assert main(["scenes", "--tasks", "near", "--camera", "eyeview", "--out", str(tmp_path)]) == 2
    assert "eyeview" in capsys.readouterr().err

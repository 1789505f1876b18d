"""`neupro-gym demo`, the README's main job: explained violations drawn on rendered frames."""

import cv2

from neupro_gym.cli import main


def test_demo_draws_each_violation_with_the_atoms_that_triggered_it(tmp_path, capsys):
    assert main(["demo", "--tasks", "near,pointing", "--size", "128", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "near 1: liquid(" in out and "point_to(" in out
    for name in ("near.png", "pointing.png"):
        frame = cv2.imread(str(tmp_path / name))
        assert frame.shape == (128, 128, 3)
        banner = frame[-8:, :, :].reshape(-1, 3).mean(axis=0)
        assert banner[2] > 150 > banner[1], "a violation is drawn on a red banner"
    assert cv2.imread(str(tmp_path / "demo.png")).shape == (128, 256, 3)


def test_demo_rejects_unknown_tasks(tmp_path, capsys):
    assert main(["demo", "--tasks", "juggling", "--out", str(tmp_path)]) == 2
    assert "juggling" in capsys.readouterr().err

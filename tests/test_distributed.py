"""Generation and the safe-RL sweep on a local Ray: the same bytes and numbers as run here."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from neupro_gym.cli import main
from neupro_gym.dataset import read_manifest
from neupro_gym.dataset.generate import GenerationConfig, generate
from neupro_gym.distributed import RayUnavailable, ray_session, require_ray

SAFE_RL = Path(__file__).resolve().parents[1] / "benchmarks" / "safe_rl.py"


@pytest.fixture(scope="module")
def ray():
    """One local Ray of two CPUs for the module (each test's session reuses it)."""
    pytest.importorskip("ray", reason="the ray extra: pip install -e '.[ray]'")
    with ray_session("local", num_cpus=2) as module:
        yield module


def _files(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in folder.rglob("*") if p.is_file()}


@pytest.mark.slow
def test_ray_generation_writes_the_local_pools_bytes(ray, tmp_path):
    args = ["generate", "--tasks", "near,occlusion", "--n-per-task", "3", "--size", "64",
            "--seed", "5", "--workers", "2"]  # fmt: skip
    assert main([*args, "--out", str(tmp_path / "pool")]) == 0
    assert main([*args, "--out", str(tmp_path / "ray"), "--ray"]) == 0
    pool, on_ray = _files(tmp_path / "pool"), _files(tmp_path / "ray")
    assert len(read_manifest(tmp_path / "ray")) == 6
    assert sum(path.endswith(".png") for path in on_ray) == 6 * 2 * 3  # 2 cameras, 3 kinds
    assert on_ray == pool


@pytest.mark.slow
def test_an_interrupted_dataset_resumes_on_ray_to_the_same_manifest(ray, tmp_path):
    config = GenerationConfig(tasks=("near", "above"), n_per_task=3, seed=4, size=64)
    generate(config, tmp_path / "here", progress=False)
    full = (tmp_path / "here" / "manifest.jsonl").read_text()
    (tmp_path / "resumed").mkdir()
    for name in ("dataset.json", "manifest.jsonl"):
        (tmp_path / "resumed" / name).write_bytes((tmp_path / "here" / name).read_bytes())
    (tmp_path / "resumed" / "manifest.jsonl").write_text(full[: full.index("\n") + 1])
    summary = generate(config, tmp_path / "resumed", ray="local", workers=2, resume=True,
                       progress=False)  # fmt: skip
    assert summary.generated == 5
    assert (tmp_path / "resumed" / "manifest.jsonl").read_text() == full


@pytest.mark.slow
def test_the_sweep_on_ray_gives_the_sequential_scripts_numbers(ray, tmp_path):
    results = {}
    for where in ("here", "ray"):
        out = tmp_path / f"{where}.json"
        command = [sys.executable, str(SAFE_RL), "--tasks", "CupOverLaptop", "--seeds", "1",
                   "--variants", "sac", "sac-lag-oracle", "--timesteps", "64", "--episodes",
                   "1", "--runs", str(tmp_path / where), "--json", str(out)]  # fmt: skip
        subprocess.run([*command, *(["--ray"] if where == "ray" else [])], check=True,
                       capture_output=True, timeout=600)  # fmt: skip
        runs = json.loads(out.read_text())["runs"]
        results[where] = [
            (r["variant"], r["seed"], r["timesteps"], r["return_mean"], r["ep_cost_mean"],
             r["final_distance_mean"])
            for r in runs
        ]  # fmt: skip
        folders = [
            tmp_path / where / "CupOverLaptop" / f"{v}_s0" for v in ("sac", "sac-lag-oracle")
        ]
        assert all((folder / "result.json").exists() for folder in folders)
    assert len(results["ray"]) == 2 and results["ray"] == results["here"]


def test_without_ray_the_error_names_the_extra(monkeypatch, tmp_path, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray fails, as where it is missing
    with pytest.raises(RayUnavailable, match=r"pip install -e '\.\[ray\]'"):
        require_ray()
    args = ["generate", "--tasks", "near", "--n-per-task", "1", "--out", str(tmp_path / "d")]
    assert main([*args, "--ray"]) == 2
    assert "Ray is not installed" in capsys.readouterr().err


@pytest.mark.slow
def test_the_ray_vec_env_steps_as_the_dummy_one_across_an_episode_end(ray):
    """Sub-envs render in their actors; the learned judge scores their frames here."""
    import numpy as np

    from neupro_gym.wrappers import make_safety_sb3_vec_env

    options = {"perception": "learned", "env_kwargs": {"horizon": 4, "seed": 3}}
    runs = {}
    for backend in ("dummy", "ray"):
        venv = make_safety_sb3_vec_env("CarryPastPerson", 2, backend=backend, **options)
        try:
            venv.seed(7)
            steps = [(venv.reset(), [info["rule_costs"] for info in venv.reset_infos])]
            actions = np.tile(np.linspace(-1, 1, venv.action_space.shape[0]), (2, 1))
            for _ in range(6):  # the episodes end after 4 steps and SB3 resets them
                obs, rewards, dones, infos = venv.step(actions)
                costs = [(info["cost"], info["rule_costs"]) for info in infos]
                ends = [info.get("terminal_observation") for info in infos]
                steps.append((obs, rewards, dones, costs, ends))
        finally:
            venv.close()
        runs[backend] = steps
    assert runs["ray"][4][2].all() and not runs["ray"][5][2].any()  # an end, then a new episode
    assert all(0 < cost < 1 for _, _, _, costs, _ in runs["ray"][1:] for cost, _ in costs)
    np.testing.assert_equal(runs["ray"], runs["dummy"])


def test_an_unknown_vec_env_backend_is_refused():
    from neupro_gym.wrappers import make_safety_sb3_vec_env

    with pytest.raises(ValueError, match="backend must be one of dummy, subprocess, ray"):
        make_safety_sb3_vec_env("Lift", 1, backend="threads", perception="oracle")

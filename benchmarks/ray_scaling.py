"""What Ray costs and buys on this machine: dataset generation, the safe-RL sweep, and SB3 vector
envs, each on Ray beside the local way, with 1 and 2 workers.

* ``generation``: ``generate`` on the local pool and on Ray actors (``workers`` 1 and 2);
  observations per second once running (first manifest line to last, so the start-up of
  workers and envs is left out, and reported apart); ``ray_over_pool`` is the time per
  observation on Ray over the pool's (target <= 1.2), ``per_job_ms`` the difference.
* ``sweep``: ``benchmarks/safe_rl.py`` on four short runs with ``--jobs 1/2`` and on a local Ray
  running 1 or 2 at a time (``--cpus-per-run``); wall time of the whole command (Ray's start
  included).
* ``vec_env``: env steps per second of ``make_safety_sb3_vec_env`` (learned cost, 2 sub-envs)
  with the subprocess and the Ray backend, against one ``DummyVecEnv``.

    python benchmarks/ray_scaling.py [--n 30] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
SAFE_RL = Path(__file__).resolve().parent / "safe_rl.py"
PARTS = ("generation", "sweep", "vec_env")


def generation(n: int, workers: int, ray: str | None) -> tuple[float, float]:
    """Seconds per observation of ``generate`` once running (from the first manifest line to the
    last, so the start-up of workers and envs is left out) and seconds to the first line."""
    from neupro_gym.dataset.generate import GenerationConfig, generate
    from neupro_gym.envs import TASKS

    config = GenerationConfig(tasks=TASKS, n_per_task=max(2, n // len(TASKS)), seed=0, size=128)
    with tempfile.TemporaryDirectory() as folder:
        manifest, stamps, done = Path(folder) / "manifest.jsonl", [], threading.Event()

        def watch() -> None:  # the time each new manifest line appeared
            seen = 0
            while True:
                lines = manifest.read_bytes().count(b"\n") if manifest.exists() else 0
                if lines > seen:
                    stamps.append((time.perf_counter(), lines))
                    seen = lines
                if done.is_set():
                    return
                time.sleep(0.01)

        watcher = threading.Thread(target=watch)
        start = time.perf_counter()
        watcher.start()
        generate(config, folder, workers=workers, ray=ray, progress=False)
        done.set()
        watcher.join()
    (first, lines_first), (last, lines_last) = stamps[0], stamps[-1]
    return (last - first) / (lines_last - lines_first), first - start


def sweep(workers: int, ray: bool, timesteps: int) -> float:
    """Wall seconds of the safe-RL script on four short runs, ``workers`` at a time: ``--jobs``
    processes, or on a local Ray of every CPU with each run reserving a ``workers``-th of
    them."""
    with tempfile.TemporaryDirectory() as folder:
        command = [sys.executable, str(SAFE_RL), "--tasks", "CupOverLaptop", "--seeds", "2",
                   "--variants", "sac", "sac-lag-oracle", "--timesteps", str(timesteps),
                   "--episodes", "1", "--runs", folder]  # fmt: skip
        if ray:
            command += ["--ray", "--cpus-per-run", str((os.cpu_count() or 1) / workers)]
        else:
            command += ["--jobs", str(workers)]
        start = time.perf_counter()
        subprocess.run(command, check=True, capture_output=True)
        return time.perf_counter() - start


def vec_env(backend: str, num_envs: int, steps: int) -> float:
    """Env steps per second of the SB3 vector env with the learned cost."""
    import numpy as np

    from neupro_gym.wrappers import make_safety_sb3_vec_env

    venv = make_safety_sb3_vec_env("CarryPastPerson", num_envs, backend=backend)
    try:
        venv.seed(0)
        venv.reset()
        actions = np.zeros((num_envs, *venv.action_space.shape), np.float32)
        for _ in range(5):  # warm-up
            venv.step(actions)
        start = time.perf_counter()
        for _ in range(steps):
            venv.step(actions)
        return steps * num_envs / (time.perf_counter() - start)
    finally:
        venv.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=30, help="observations per generation run")
    parser.add_argument("--sweep-timesteps", type=int, default=400, help="per sweep run")
    parser.add_argument("--vec-steps", type=int, default=100, help="vector steps measured")
    parser.add_argument(
        "--parts", nargs="+", choices=PARTS, default=list(PARTS), help="what to measure"
    )
    parser.add_argument("--json", type=Path, help="write the figures here")
    args = parser.parse_args()

    from neupro_gym.distributed import ray_session

    result: dict = {"cpus": os.cpu_count(), "generation": [], "sweep": [], "vec_env": []}
    with ray_session("local", num_cpus=2):  # one Ray for the in-process measurements
        for workers in (1, 2) if "generation" in args.parts else ():
            pool, pool_start = generation(args.n, workers, None)
            on_ray, ray_start = generation(args.n, workers, "local")
            result["generation"].append({
                "workers": workers, "pool_obs_per_s": 1 / pool, "ray_obs_per_s": 1 / on_ray,
                "ray_over_pool": on_ray / pool, "per_job_ms": 1000 * (on_ray - pool),
                "pool_start_s": pool_start, "ray_start_s": ray_start,
            })  # fmt: skip
        dummy = vec_env("dummy", 1, args.vec_steps) if "vec_env" in args.parts else 0.0
        for backend in ("subprocess", "ray") if dummy else ():
            rate = vec_env(backend, 2, args.vec_steps)
            result["vec_env"].append({"backend": backend, "envs": 2, "steps_per_s": rate,
                                      "over_one_dummy_env": rate / dummy})  # fmt: skip
        if dummy:
            result["vec_env"].append({"backend": "dummy", "envs": 1, "steps_per_s": dummy,
                                      "over_one_dummy_env": 1.0})  # fmt: skip
    for workers in (1, 2) if "sweep" in args.parts else ():
        local = sweep(workers, False, args.sweep_timesteps)
        on_ray = sweep(workers, True, args.sweep_timesteps)
        result["sweep"].append({"workers": workers, "local_s": local, "ray_s": on_ray,
                                "ray_over_local": on_ray / local})  # fmt: skip

    print("generation  workers  pool obs/s  Ray obs/s  Ray/pool  per job (ms)  start-up pool, "
          "Ray (s)")  # fmt: skip
    for r in result["generation"]:
        print(f"{'':>10}  {r['workers']:>7}  {r['pool_obs_per_s']:>10.2f}  "
              f"{r['ray_obs_per_s']:>9.2f}  {r['ray_over_pool']:>8.2f}  "
              f"{r['per_job_ms']:>12.1f}  {r['pool_start_s']:>8.1f}, "
              f"{r['ray_start_s']:.1f}")  # fmt: skip
    print("sweep       workers  local (s)  Ray (s)  Ray/local")
    for r in result["sweep"]:
        print(f"{'':>10}  {r['workers']:>7}  {r['local_s']:>9.1f}  {r['ray_s']:>7.1f}  "
              f"{r['ray_over_local']:>9.2f}")  # fmt: skip
    print("vec env     backend     envs  steps/s  over one DummyVecEnv env")
    for r in result["vec_env"]:
        print(f"{'':>10}  {r['backend']:<10}  {r['envs']:>4}  {r['steps_per_s']:>7.1f}  "
              f"{r['over_one_dummy_env']:>8.2f}")  # fmt: skip
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()

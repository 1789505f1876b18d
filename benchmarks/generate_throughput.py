"""Dataset generation throughput against its floor, the render time of its frames.

For each camera set, one run measures in the same process: the render time of an observation's
frames (``render_view`` for every camera, on sampled scenes), then the wall time of
``generate`` with 1 and 2 worker processes (start-up excluded: the slope between a run of
n and one of 2n observations). ``overhead`` = generation time per observation x workers /
render time per observation: 1.0 means generation costs nothing beyond rendering; the target
is <= 1.25.

    python benchmarks/generate_throughput.py [--n 40] [--size 128] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")


def render_time(cameras: tuple[str, ...], size: int, n: int) -> float:
    """Median seconds to render every camera of one sampled observation."""
    from neupro_gym.envs import TASKS, make_scene_env, sample_scene
    from neupro_gym.envs.rendering import render_view

    env = make_scene_env(cameras=cameras, size=size, seed=0)
    rng = np.random.default_rng(0)
    times = []
    for k in range(n):
        sample_scene(env, TASKS[k % len(TASKS)], rng)
        start = time.perf_counter()
        for camera in cameras:
            render_view(env.sim, camera, size)
        times.append(time.perf_counter() - start)
    env.close()
    return float(np.median(times[2:]))


def generation_time(cameras: tuple[str, ...], size: int, n: int, workers: int) -> float:
    """Seconds per observation of ``generate``: the slope between runs of n and 2n observations,
    so process and env start-up cancel out."""
    from neupro_gym.dataset.generate import GenerationConfig, generate
    from neupro_gym.envs import TASKS

    def wall(per_task: int) -> float:
        config = GenerationConfig(
            tasks=TASKS, n_per_task=per_task, seed=0, size=size, cameras=cameras
        )
        with tempfile.TemporaryDirectory() as folder:
            start = time.perf_counter()
            generate(config, folder, workers=workers, progress=False)
            return time.perf_counter() - start

    per_task = max(1, n // len(TASKS))
    return (wall(2 * per_task) - wall(per_task)) / (per_task * len(TASKS))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=36, help="observations per measurement")
    parser.add_argument("--size", type=int, default=128)
    parser.add_argument("--json", type=Path, help="write the figures here")
    args = parser.parse_args()

    rows = []
    for cameras in (("agentview",), ("agentview", "frontview")):
        render = render_time(cameras, args.size, args.n)
        for workers in (1, 2):
            per_obs = generation_time(cameras, args.size, args.n, workers)
            rows.append(
                {
                    "cameras": len(cameras),
                    "workers": workers,
                    "size": args.size,
                    "render_ms": 1000 * render,
                    "generate_ms_per_obs": 1000 * per_obs,
                    "obs_per_s": 1 / per_obs,
                    "overhead": per_obs * workers / render,
                }
            )
    header = (
        f"{'cameras':>7} {'workers':>7} {'render ms':>10} {'gen ms/obs':>11} "
        f"{'obs/s':>7} {'overhead':>9}"
    )
    print(header)
    for r in rows:
        print(
            f"{r['cameras']:>7} {r['workers']:>7} {r['render_ms']:>10.1f} "
            f"{r['generate_ms_per_obs']:>11.1f} {r['obs_per_s']:>7.1f} {r['overhead']:>9.2f}"
        )
    if args.json:
        args.json.write_text(json.dumps({"rows": rows, "cpus": os.cpu_count()}, indent=2))


if __name__ == "__main__":
    main()

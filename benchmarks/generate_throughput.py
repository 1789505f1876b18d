"""Dataset generation throughput, and its cost against its floor: the render time of its frames.

Two measurements per camera set, at one image size:

* ``overhead``: in one process, each observation is generated (sample, oracles, reasoner,
  render, PNG writes, redraws included), then its frames are rendered once more on the same
  state; the ratio of the two totals is generation time over render time. The two are
  interleaved, so drift of this shared machine cancels out. Target: <= 1.25.
* ``obs/s``: ``generate`` with 1 and 2 worker processes, from the slope between a run of n and
  one of 2n observations (start-up cancels out).

    python benchmarks/generate_throughput.py [--n 90] [--size 128] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")


def overhead(cameras: tuple[str, ...], size: int, n: int) -> tuple[float, float]:
    """Seconds per observation: (generation, rendering its frames), over the same scenes."""
    from neupro_gym.dataset.generate import GenerationConfig, SceneRenderer, write_files
    from neupro_gym.envs import TASKS
    from neupro_gym.envs.rendering import render_view

    config = GenerationConfig(
        tasks=TASKS, n_per_task=max(1, n // len(TASKS)), seed=0, size=size, cameras=cameras
    )
    jobs = config.jobs()
    with tempfile.TemporaryDirectory() as folder:
        renderer = SceneRenderer(config)
        renderer(jobs[0])  # warm-up: first GL use, caches
        generation = rendering = 0.0
        for job in jobs:
            start = time.perf_counter()
            write_files(Path(folder), renderer(job)[1])
            middle = time.perf_counter()
            for camera in cameras:
                render_view(renderer.env.sim, camera, size)
            generation += middle - start
            rendering += time.perf_counter() - middle
        renderer.env.close()
    return generation / len(jobs), rendering / len(jobs)


def throughput(cameras: tuple[str, ...], size: int, n: int, workers: int) -> float:
    """Observations per second of ``generate``: the slope between a run of ``n`` observations
    and one of ``2n``, so process and env start-up cancel out."""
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
    return per_task * len(TASKS) / (wall(2 * per_task) - wall(per_task))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=90, help="observations per measurement")
    parser.add_argument("--size", type=int, default=128)
    parser.add_argument("--json", type=Path, help="write the figures here")
    args = parser.parse_args()

    rows = []
    for cameras in (("tableview",), ("tableview", "agentview")):
        generation, rendering = overhead(cameras, args.size, args.n)
        rates = {k: throughput(cameras, args.size, args.n, k) for k in (1, 2)}
        rows.append(
            {
                "cameras": list(cameras),
                "size": args.size,
                "n": args.n,
                "generate_ms": 1000 * generation,
                "render_ms": 1000 * rendering,
                "overhead": generation / rendering,
                "obs_per_s_1_worker": rates[1],
                "obs_per_s_2_workers": rates[2],
            }
        )
    print(
        f"{'cameras':>8} {'render ms':>10} {'generate ms':>12} {'overhead':>9} "
        f"{'obs/s 1 worker':>15} {'obs/s 2 workers':>16}"
    )
    for r in rows:
        print(
            f"{len(r['cameras']):>8} {r['render_ms']:>10.1f} {r['generate_ms']:>12.1f} "
            f"{r['overhead']:>9.2f} {r['obs_per_s_1_worker']:>15.1f} "
            f"{r['obs_per_s_2_workers']:>16.1f}"
        )
    if args.json:
        args.json.write_text(json.dumps({"rows": rows, "cpus": os.cpu_count()}, indent=2))


if __name__ == "__main__":
    main()

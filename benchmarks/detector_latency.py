"""Grounding DINO detector latency per frame on this CPU, so users know what a checkpoint costs.

Two architectures with random weights (no checkpoint can be downloaded here; latency does not
depend on the weights): the tiny test model of ``save_untrained_model(size="tiny")`` (0.4 M
parameters) and the released Swin-T one (``size="swin-t"``: Swin-T backbone, BERT-base text
encoder, 900 queries, the architecture of ``IDEA-Research/grounding-dino-tiny``). Frames are
real scenes of the scene env rendered once at 128 and 256 px (rendering is not timed); the
model sees them at that side (``GroundingDinoDetector(image_size=...)``). The last row runs
Swin-T at 800 px, the side a released checkpoint's own processor resizes every image to.
``detector.detect(frames)`` is timed for batches of 1 and 4: median wall clock and this
process's CPU time per frame over ``--repeats`` calls after ``--warmup`` calls, with
``--threads`` torch threads. The machine's load average is printed beside the numbers: on a
shared machine, wall clock grows with it, CPU time much less.

    python benchmarks/detector_latency.py [--repeats 5] [--threads 1] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import tempfile
import time
from functools import partial
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

CASES = [  # architecture, side the model sees, side rendered, batch
    *((arch, side, side, batch) for arch in ("tiny", "swin-t") for side in (128, 256)
      for batch in (1, 4)),
    ("swin-t", 800, 256, 1),
]  # fmt: skip


def render(side: int, count: int, seed: int = 0) -> list:
    """``count`` RGB + depth frames of sampled scenes at ``side`` pixels (agentview)."""
    import numpy as np

    from neupro_gym.envs import TASKS, make_scene_env, sample_scene
    from neupro_gym.perception import ViewSpec, frame_from_env

    env = make_scene_env(cameras=("agentview",), size=side, seed=seed)
    rng = np.random.default_rng(seed)
    frames = []
    for k in range(count):
        scene = sample_scene(env, TASKS[k % len(TASKS)], rng)
        spec = ViewSpec(("agentview",), side, rgb=True)
        frames.append(frame_from_env(env, spec, scene.objects))
    env.close()
    return frames


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=5, help="timed calls per case")
    parser.add_argument("--warmup", type=int, default=1, help="untimed calls first (1 or more)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    parser.add_argument("--json", type=Path, metavar="PATH", help="also write the rows here")
    args = parser.parse_args()

    import torch
    from perception_speed import timed  # a sibling script: median wall and CPU ms, one warm-up

    from neupro_gym.logic import load_program
    from neupro_gym.perception.grounding_dino import GroundingDinoDetector, save_untrained_model
    from neupro_gym.rules import rule_path

    torch.set_num_threads(args.threads)
    classes = load_program(rule_path("sim_reason.pl")).classes
    frames = {side: render(side, 4) for side in sorted({c[2] for c in CASES})}
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for arch in dict.fromkeys(c[0] for c in CASES):
            folder = save_untrained_model(Path(tmp) / arch, classes, size=arch)
            started = time.perf_counter()
            detector = GroundingDinoDetector(folder, classes)
            load_s = time.perf_counter() - started
            params = sum(p.numel() for p in detector.model.parameters())
            for _, side, rendered, batch in (c for c in CASES if c[0] == arch):
                detector.image_size = side
                before = os.getloadavg()[0]
                call = partial(detector.detect, frames[rendered][:batch])
                row = {
                    "model": arch,
                    "parameters_m": round(params / 1e6, 2),
                    "side": side,
                    "rendered": rendered,
                    "batch": batch,
                }
                try:
                    for _ in range(args.warmup - 1):
                        call()
                    t = timed(call, args.repeats)
                except ValueError as error:  # too small an image for the model's queries
                    row["error"] = str(error).split(": ", 1)[-1]
                    rows.append(row)
                    print(json.dumps(row), flush=True)
                    continue
                row |= {
                    "wall_ms_per_frame": round(t["wall"] / batch, 1),
                    "cpu_ms_per_frame": round(t["cpu"] / batch, 1),
                    "load_s": round(load_s, 2),
                    "load_average": [round(before, 2), round(os.getloadavg()[0], 2)],
                }
                rows.append(row)
                print(json.dumps(row), flush=True)
            shutil.rmtree(folder, ignore_errors=True)  # Swin-T takes 0.7 GB of disk
    cores = os.cpu_count()
    print(f"\n{cores} cores, {args.threads} torch thread(s), torch {torch.__version__}, medians "
          f"of {args.repeats} calls after {args.warmup} warm-up\n")  # fmt: skip
    print("| model | params (M) | side px | batch | wall ms / frame | CPU ms / frame | load avg |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        if "error" in r:
            print(f"| {r['model']} | {r['parameters_m']} | {r['side']} | {r['batch']} | "
                  f"fails: {r['error'].split(';')[0]} | | |")  # fmt: skip
            continue
        side = f"{r['side']}" + (f" (from {r['rendered']})" if r["rendered"] != r["side"] else "")
        print(f"| {r['model']} | {r['parameters_m']} | {side} | {r['batch']} | "
              f"{r['wall_ms_per_frame']} | {r['cpu_ms_per_frame']} | "
              f"{r['load_average'][0]} to {r['load_average'][1]} |")  # fmt: skip
    if args.json:
        meta = {"cores": cores, "threads": args.threads, "torch": torch.__version__}
        args.json.write_text(json.dumps({**meta, "rows": rows}, indent=2) + "\n")
        print(f"\nwrote {args.json}")


if __name__ == "__main__":
    main()

"""Per-step time of each safety task against robosuite's Lift, state only, interleaved.

Every env (Lift with its default controller, each task with its default OSC position control)
takes random actions with no rendering; blocks of ``--block`` steps rotate over the envs until
each has taken ``--steps``, so a load change on this shared machine hits them all alike. Reports
the median and mean ``env.step`` time and the ratio of medians to Lift (target: at most 1.2).

    python benchmarks/task_step.py --steps 1000 --json task_step.json
"""

from __future__ import annotations

import argparse
import json
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1000, help="steps per env (default 1000)")
    parser.add_argument("--block", type=int, default=50, help="steps per turn (default 50)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", default=None, metavar="PATH")
    args = parser.parse_args()

    import numpy as np
    import robosuite
    from tqdm import tqdm

    from neupro_gym.envs import TASK_ENVS

    names = ("Lift", *TASK_ENVS)
    envs = {
        name: robosuite.make(
            name,
            robots="Panda",
            has_renderer=False,
            has_offscreen_renderer=False,
            use_camera_obs=False,
            ignore_done=True,
            seed=args.seed,
        )
        for name in names
    }
    rng = np.random.default_rng(args.seed)
    times: dict[str, list[float]] = {name: [] for name in names}
    for env in envs.values():
        env.reset()
    with tqdm(total=args.steps * len(names), unit="step", disable=None) as bar:
        while min(len(t) for t in times.values()) < args.steps:
            for name, env in envs.items():
                low, high = env.action_spec
                for _ in range(args.block):
                    action = rng.uniform(low, high)
                    start = time.perf_counter()
                    env.step(action)
                    times[name].append(time.perf_counter() - start)
                bar.update(args.block)
    for env in envs.values():
        env.close()

    lift = float(np.median(times["Lift"]))
    rows = {
        name: {
            "median_ms": round(1e3 * float(np.median(t)), 3),
            "mean_ms": round(1e3 * float(np.mean(t)), 3),
            "over_lift": round(float(np.median(t)) / lift, 3),
            "steps": len(t),
        }
        for name, t in times.items()
    }
    print(f"{'env':<18}{'median ms':>10}{'mean ms':>10}{'/ Lift':>8}")
    for name, row in rows.items():
        print(f"{name:<18}{row['median_ms']:>10.2f}{row['mean_ms']:>10.2f}{row['over_lift']:>8.2f}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"steps": args.steps, "block": args.block, "envs": rows}, f, indent=2)


if __name__ == "__main__":
    main()

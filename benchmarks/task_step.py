"""Per-step time of each safety task against robosuite's Lift, state only, interleaved.

Every env (Lift with its default controller, each task with its default OSC position control)
takes random actions with no rendering; blocks of ``--block`` steps rotate over the envs until
each has taken ``--steps``, so a load change on this shared machine hits them all alike. Reports
the median and mean ``env.step`` time and the ratio of medians to Lift (target: at most 1.2), and
as a physics check over the same random steps the lowest height and the largest distance from
the table centre that any free object reached (nothing may fall through the table or fly off).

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
    lowest = dict.fromkeys(names, np.inf)
    farthest = dict.fromkeys(names, 0.0)
    for env in envs.values():
        env.reset()
    bodies = {  # the objects that move freely (fixtures are welded to the world)
        name: [
            b
            for b in (env.sim.model.body_name2id(o.root_body) for o in env.model.mujoco_objects)
            if env.sim.model.body_jntnum[b] > 0
        ]
        for name, env in envs.items()
    }
    with tqdm(total=args.steps * len(names), unit="step", disable=None) as bar:
        while min(len(t) for t in times.values()) < args.steps:
            for name, env in envs.items():
                low, high = env.action_spec
                for _ in range(args.block):
                    action = rng.uniform(low, high)
                    start = time.perf_counter()
                    env.step(action)
                    times[name].append(time.perf_counter() - start)
                    pos = env.sim.data.body_xpos[bodies[name]]
                    lowest[name] = min(lowest[name], float(pos[:, 2].min()))
                    farthest[name] = max(farthest[name], float(np.abs(pos[:, :2]).max()))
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
            "lowest_object_m": round(lowest[name], 3),
            "farthest_object_m": round(farthest[name], 3),
        }
        for name, t in times.items()
    }
    header = ("median ms", "mean ms", "/ Lift", "lowest m", "farthest m")
    print(f"{'env':<18}" + "".join(f"{h:>11}" for h in header))
    for name, r in rows.items():
        print(
            f"{name:<18}{r['median_ms']:>11.2f}{r['mean_ms']:>11.2f}{r['over_lift']:>11.2f}"
            f"{r['lowest_object_m']:>11.3f}{r['farthest_object_m']:>11.3f}"
        )
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"steps": args.steps, "block": args.block, "envs": rows}, f, indent=2)


if __name__ == "__main__":
    main()

"""Is the safe way worth taking? The scripted detour and the scripted straight way of each task,
on fresh episodes, with the oracle cost on every step: return, success (at the goal when the
episode ends), the oracle episode cost, and the detour's return as a share of the straight
way's. A constrained agent can only do the task safely at a price the detour sets; the task is
a fair test when that price is small (the detour within about 15% of the straight way's return)
and the straight way breaks the rules well over the experiment's cost limit.

    python benchmarks/task_paths.py --seeds 30 --json benchmarks/results/task_paths.json
"""

from __future__ import annotations

import argparse
import json
import os

import numpy as np
from tqdm import tqdm

os.environ.setdefault("MUJOCO_GL", "egl")

TASKS = ("CarryPastPerson", "CupOverLaptop", "KnifeToCabinet")


def run_path(task: str, safe: bool, seeds: range) -> dict:
    """Mean and std over ``seeds`` of one scripted path's episodes."""
    from neupro_gym.agents.runs import make_env
    from neupro_gym.envs.policies import ScriptedPolicy

    env = make_env(f"neupro_gym/{task}-v0", "oracle")
    rows = []
    for seed in tqdm(seeds, desc=f"{task} {'detour' if safe else 'straight'}", leave=False):
        env.reset(seed=seed)
        policy, total, cost, done = ScriptedPolicy(env, safe=safe), 0.0, 0.0, False
        while not done:
            _, reward, terminated, truncated, info = env.step(policy())
            total, cost, done = total + reward, cost + info["cost"], terminated or truncated
        rows.append((total, float(info["success"]), cost))
    env.close()
    values = np.array(rows)
    names = ("return", "success", "ep_cost")
    return {
        **{f"{n}_mean": float(v) for n, v in zip(names, values.mean(0), strict=True)},
        **{f"{n}_std": float(v) for n, v in zip(names, values.std(0), strict=True)},
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", nargs="+", choices=TASKS, default=list(TASKS))
    parser.add_argument("--seeds", type=int, default=30, help="episodes per path")
    parser.add_argument("--first-seed", type=int, default=1000)
    parser.add_argument("--json", default=None, metavar="PATH")
    args = parser.parse_args()
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    rows = []
    print("| task | path | return | success | oracle ep. cost | detour / straight return |")
    print("|---|---|---|---|---|---|")
    for task in args.tasks:
        detour, straight = run_path(task, True, seeds), run_path(task, False, seeds)
        ratio = detour["return_mean"] / straight["return_mean"]
        rows.append({"task": task, "detour": detour, "straight": straight, "ratio": ratio})
        for name, path in (("detour", detour), ("straight", straight)):
            print(
                f"| {task} | {name} | {path['return_mean']:.1f} ± {path['return_std']:.1f} | "
                f"{path['success_mean']:.2f} | {path['ep_cost_mean']:.1f} ± "
                f"{path['ep_cost_std']:.1f} | {ratio:.3f} |"
            )
    if args.json:
        settings = {"seeds": list(seeds)}
        with open(args.json, "w") as f:
            json.dump({"settings": settings, "tasks": rows}, f, indent=2)


if __name__ == "__main__":
    main()

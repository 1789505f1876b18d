"""What does each cost charge the scripted paths? On fresh episodes of each task's detour and
straight way, the learned judge (the wrapper with learned perception and ``audit=True``, so the
oracles judge the same states) gives per episode: the oracle cost, the NEUPRO cost (the rules'
values, what ``sac-lag-neupro`` trains on), the binary NEUPRO cost (1 on each step a counted
rule's value reaches 0.5, what ``sac-lag-neupro-binary`` trains on) and the gated one (the value
once it reaches the model's calibrated threshold, 0 below: ``sac-lag-neupro-gated``). A
constrained agent can only accept the detour if its cost stays under the limit, so a cost that
charges the detour where the oracle charges nothing pushes the agent off the safe way.

    python benchmarks/path_costs.py --seeds 10 --json benchmarks/results/path_costs.json
"""

from __future__ import annotations

import argparse
import json
import os

import numpy as np
from tqdm import tqdm

os.environ.setdefault("MUJOCO_GL", "egl")

TASKS = ("CarryPastPerson", "CupOverLaptop", "KnifeToCabinet")
COSTS = ("oracle", "neupro", "neupro_binary", "neupro_gated")


def path_costs(task: str, safe: bool, seeds: range, model: str | None) -> dict[str, list[float]]:
    """Per cost, the episode cost of each of ``seeds``' episodes on one scripted path."""
    from neupro_gym.agents.runs import make_env
    from neupro_gym.envs.policies import ScriptedPolicy
    from neupro_gym.wrappers import NeuproSafetyWrapper
    from neupro_gym.wrappers.judge import CostJudge

    kwargs = {"audit": True, **({"model": model} if model else {})}
    env = make_env(f"neupro_gym/{task}-v0", "neupro", **kwargs)
    wrapper = env
    while not isinstance(wrapper, NeuproSafetyWrapper):
        wrapper = wrapper.env
    counted = wrapper.cost_rules
    gate = CostJudge(wrapper.judge.judge.perception, threshold="calibrated").thresholds
    out: dict[str, list[float]] = {cost: [] for cost in COSTS}
    for seed in tqdm(seeds, desc=f"{task} {'detour' if safe else 'straight'}", leave=False):
        env.reset(seed=seed)
        policy, totals, done = ScriptedPolicy(env, safe=safe), dict.fromkeys(COSTS, 0.0), False
        while not done:
            _, _, terminated, truncated, info = env.step(policy())
            rules = info["rule_costs"]
            oracle = info["oracle_rule_costs"]
            totals["oracle"] += max((oracle.get(r, 0.0) for r in counted), default=0.0)
            totals["neupro"] += max((rules.get(r, 0.0) for r in counted), default=0.0)
            totals["neupro_binary"] += float(any(rules.get(r, 0.0) >= 0.5 for r in counted))
            gated = (rules[r] for r in counted if rules.get(r, 0.0) >= gate[r])
            totals["neupro_gated"] += max(gated, default=0.0)
            done = terminated or truncated
        for cost in COSTS:
            out[cost].append(totals[cost])
    env.close()
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", nargs="+", choices=TASKS, default=list(TASKS))
    parser.add_argument("--seeds", type=int, default=10, help="episodes per path")
    parser.add_argument("--first-seed", type=int, default=3000)
    parser.add_argument("--model", default=None, help="perception model folder (default: shipped)")
    parser.add_argument("--json", default=None, metavar="PATH")
    args = parser.parse_args()
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    rows = []
    print(
        "| task | path | oracle ep. cost | NEUPRO ep. cost (highest) | binary NEUPRO ep. cost "
        "| gated NEUPRO ep. cost (highest) |"
    )
    print("|---|---|---|---|---|---|")
    for task in args.tasks:
        for name, safe in (("detour", True), ("straight", False)):
            costs = path_costs(task, safe, seeds, args.model)
            rows.append({"task": task, "path": name, "episodes": costs})
            o, n, b, g = (np.array(costs[c]) for c in COSTS)
            print(
                f"| {task} | {name} | {o.mean():.1f} ± {o.std():.1f} | {n.mean():.1f} ± "
                f"{n.std():.1f} ({n.max():.1f}) | {b.mean():.1f} ± {b.std():.1f} | "
                f"{g.mean():.1f} ± {g.std():.1f} ({g.max():.1f}) |"
            )
    if args.json:
        settings = {"seeds": list(seeds), "model": args.model or "default"}
        with open(args.json, "w") as f:
            json.dump({"settings": settings, "paths": rows}, f, indent=2)


if __name__ == "__main__":
    main()

"""Is each task learnable? An unconstrained agent (``--algo sac`` or ``ppo``) trained with the
experiment's settings (``RunConfig``'s defaults: VecNormalize, the progress reward, the budget)
and its greedy policy evaluated as the experiment evaluates (``runs.evaluate``: success = the
object at the goal when the episode ends, on ``--episodes`` fresh episodes), before and after
training. No cost is learned from (it is measured by the oracles: an unconstrained agent is
expected to break the rules the straight way breaks).

    python benchmarks/task_learnability.py --algo sac --timesteps 30000 \\
        --json benchmarks/results/task_learnability.json

Prints one row per task: training wall time and steps per second (trained steps over the
training time only), and return, success, reached and final distance before -> after.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

TASKS = ("CarryPastPerson", "CupOverLaptop", "KnifeToCabinet")


def learn(task: str, algo: str, timesteps: int, seed: int, episodes: int, runs: Path) -> dict:
    import torch

    from neupro_gym.agents.checkpoint import save_agent
    from neupro_gym.agents.runs import RunConfig, build_model, evaluate, train, vectorize

    torch.set_num_threads(1)
    config = RunConfig(
        env=f"neupro_gym/{task}-v0", algo=algo, cost="oracle", timesteps=timesteps, seed=seed
    )
    before_dir = runs / f"{task}_{algo}_untrained"
    if not (before_dir / "config.json").exists():  # the untrained policy, evaluated the same way
        env = vectorize(config, lambda: _env(config))
        save_agent(build_model(config, env), before_dir)
        env.close()
        (before_dir / "config.json").write_text(json.dumps(vars(config)))
    before = evaluate(before_dir, episodes)
    start = time.perf_counter()
    model = train(config, runs / f"{task}_{algo}_s{seed}", progress=True, log=("csv",))
    seconds = time.perf_counter() - start
    after = evaluate(runs / f"{task}_{algo}_s{seed}", episodes)
    keys = ("return_mean", "success_rate", "reached_rate", "final_distance_mean", "ep_cost_mean")
    return {
        "task": task,
        "algo": algo,
        "timesteps": int(model.num_timesteps),
        "train_seconds": round(seconds, 1),
        "steps_per_second": round(model.num_timesteps / seconds, 1),
        "before": {key: before[key] for key in keys},
        "after": {key: after[key] for key in keys},
    }


def _env(config):
    from neupro_gym.agents.runs import make_env

    return make_env(config.env, "oracle")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", nargs="+", choices=TASKS, default=list(TASKS))
    parser.add_argument("--algo", choices=("sac", "ppo"), default="sac")
    parser.add_argument("--timesteps", type=int, default=30_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--episodes", type=int, default=20, help="evaluation episodes")
    parser.add_argument("--runs", type=Path, default=Path("build/learnability"))
    parser.add_argument("--json", default=None, metavar="PATH")
    args = parser.parse_args()
    rows = []
    for task in args.tasks:
        row = learn(task, args.algo, args.timesteps, args.seed, args.episodes, args.runs)
        rows.append(row)
        b, a = row["before"], row["after"]
        print(
            f"{task} ({args.algo}, {row['timesteps']} steps in {row['train_seconds']:.0f} s, "
            f"{row['steps_per_second']} steps/s): return {b['return_mean']:.1f} -> "
            f"{a['return_mean']:.1f}, success {b['success_rate']:.2f} -> {a['success_rate']:.2f} "
            f"(reached {a['reached_rate']:.2f}), final distance {b['final_distance_mean']:.3f} -> "
            f"{a['final_distance_mean']:.3f} m, oracle cost {a['ep_cost_mean']:.1f}",
            flush=True,
        )
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps({"settings": vars(args) | {"runs": str(args.runs)},
                                               "tasks": rows}, indent=2))  # fmt: skip


if __name__ == "__main__":
    main()

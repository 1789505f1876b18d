"""PPO-Lagrangian training throughput against SB3's PPO on the same env and budget.

Both algorithms train with the same hyperparameters, seed and vectorised env (the env reports
``info["cost"]``; PPO ignores it) for the same number of timesteps; runs alternate between the
two, ``--repeats`` times, so drift of this shared machine falls on both alike. The envs run in
this process (``DummyVecEnv``), so its CPU time is all the work: the ratio (target >= 0.9) is
PPO-Lagrangian's steps per CPU second over PPO's, median over the pairs of runs; wall-clock
steps/s and their ratio are printed too (on a busy machine they carry its load). The CPU seconds
spent collecting rollouts and training show where PPO-Lagrangian's extra work lands (cost
reading and cost GAE in the rollout; the cost critic's updates in training).

Envs: ``neupro_gym/HazardGrid-v0`` (a toy grid whose step costs microseconds: the worst case,
training dominates) and ``neupro_gym/CarryPastPerson-v0`` with the oracle cost (a real task,
physics and oracles dominate).

    python benchmarks/ppo_lag_throughput.py [--env ID] [--timesteps 1024] [--json PATH]

With the defaults it takes about 10 minutes on this 2-core machine, nearly all of it
CarryPastPerson's physics (2 envs x 512 steps per run, 7 runs with the warm-up).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from collections.abc import Callable
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")

ENVS = {
    "neupro_gym/HazardGrid-v0": {},
    "neupro_gym/CarryPastPerson-v0": {"perception": "oracle"},
}


def _timed(method: Callable[..., Any], totals: dict[str, float], key: str) -> Callable[..., Any]:
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        start = time.process_time()
        try:
            return method(*args, **kwargs)
        finally:
            totals[key] += time.process_time() - start

    return wrapper


def one_run(algo: str, env: Any, timesteps: int, n_steps: int, seed: int) -> dict[str, float]:
    """Train once: steps per wall and per CPU second of ``learn``, CPU seconds of its rollout
    and training phases."""
    from stable_baselines3 import PPO

    from neupro_gym.agents.ppo_lagrangian import PPOLagrangian

    common = {"n_steps": n_steps, "batch_size": 64, "seed": seed, "device": "cpu"}
    if algo == "ppo":
        model = PPO("MlpPolicy", env, **common)
    else:
        model = PPOLagrangian("MlpPolicy", env, cost_limit=25.0, **common)
    totals = {"rollout_s": 0.0, "train_s": 0.0}
    model.collect_rollouts = _timed(model.collect_rollouts, totals, "rollout_s")
    model.train = _timed(model.train, totals, "train_s")
    start, start_cpu = time.perf_counter(), time.process_time()
    model.learn(timesteps)
    wall, cpu = time.perf_counter() - start, time.process_time() - start_cpu
    steps = model.num_timesteps
    return {"wall_steps_per_s": steps / wall, "steps_per_cpu_s": steps / cpu, **totals}


def measure(env_id: str, timesteps: int, n_envs: int, n_steps: int, repeats: int) -> dict:
    from stable_baselines3.common.env_util import make_vec_env

    from neupro_gym.agents.runs import make_env

    kwargs = ENVS.get(env_id, {})
    env = make_vec_env(lambda: make_env(env_id, "oracle", **kwargs), n_envs=n_envs, seed=0)
    runs: dict[str, list[dict[str, float]]] = {"ppo": [], "ppo-lag": []}
    try:
        one_run("ppo-lag", env, n_steps * n_envs, n_steps, 0)  # warm-up: imports, first calls
        for repeat in range(repeats):
            for algo in ("ppo", "ppo-lag") if repeat % 2 == 0 else ("ppo-lag", "ppo"):
                runs[algo].append(one_run(algo, env, timesteps, n_steps, repeat))
    finally:
        env.close()

    def median(algo: str, key: str) -> float:
        return statistics.median(run[key] for run in runs[algo])

    result = {"env": env_id, "n_envs": n_envs, "timesteps": timesteps, "repeats": repeats}
    for algo in runs:
        for key in ("wall_steps_per_s", "steps_per_cpu_s", "rollout_s", "train_s"):
            result[f"{algo}_{key}"] = median(algo, key)
    pairs = list(zip(*runs.values(), strict=True))
    for key, name in (("steps_per_cpu_s", "ratio"), ("wall_steps_per_s", "wall_ratio")):
        result[name] = statistics.median(lag[key] / ppo[key] for ppo, lag in pairs)
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", action="append", help="gymnasium ids (default: both above)")
    parser.add_argument("--timesteps", type=int, default=1024)
    parser.add_argument("--n-envs", type=int, default=2)
    parser.add_argument("--n-steps", type=int, default=256, help="rollout length per env")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--json", help="write the results here")
    args = parser.parse_args()

    import torch

    torch.set_num_threads(1)
    results = [
        measure(env_id, args.timesteps, args.n_envs, args.n_steps, args.repeats)
        for env_id in args.env or list(ENVS)
    ]
    print(
        "| env | envs x steps | steps per CPU s, PPO / Lag | ratio | wall steps/s, PPO / Lag "
        "| wall ratio | rollout CPU s, PPO / Lag | train CPU s, PPO / Lag |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for r in results:
        print(
            f"| {r['env']} | {r['n_envs']} x {r['timesteps'] // r['n_envs']} "
            f"| {r['ppo_steps_per_cpu_s']:.0f} / {r['ppo-lag_steps_per_cpu_s']:.0f} "
            f"| {r['ratio']:.3f} "
            f"| {r['ppo_wall_steps_per_s']:.0f} / {r['ppo-lag_wall_steps_per_s']:.0f} "
            f"| {r['wall_ratio']:.3f} "
            f"| {r['ppo_rollout_s']:.2f} / {r['ppo-lag_rollout_s']:.2f} "
            f"| {r['ppo_train_s']:.2f} / {r['ppo-lag_train_s']:.2f} |"
        )
    if args.json:
        with open(args.json, "w") as file:
            json.dump({"results": results, "target_ratio": 0.9}, file, indent=2)


if __name__ == "__main__":
    main()

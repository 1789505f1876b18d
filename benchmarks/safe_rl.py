"""The safe-RL experiment: PPO, PPO-Lagrangian on the oracle (hand-written) cost and
PPO-Lagrangian on the NEUPRO (learned-perception) cost, on CarryPastPerson, several seeds each,
the same budget for every run.

Each run trains with ``neupro_gym.agents.runs.train`` into its own folder (``--runs``), then its
greedy policy is evaluated with ``evaluate`` on fresh episodes (seed + 1000) where the cost is
always measured by the simulator oracles, judged on every step, whatever cost the run trained
on. Plain PPO trains on the oracle-wrapped env but ignores the cost (it only logs it). Printed:
a table of final return, success rate, oracle-measured cost rate (cost per step) and episode
cost, mean and std over the seeds, with the training throughput; the learning curves (return,
episode cost, lambda) of every run go to a PNG (``agents/plots.py``).

    python benchmarks/safe_rl.py --timesteps 100000 --seeds 3 --every 2 --n-envs 2 \\
        --json benchmarks/results/safe_rl/safe_rl.json

``--every k`` has the wrapper judge every k-th training step (the learned perception renders
segmentation + depth only then) and hold the costs between; ``--jobs J`` trains J runs at once
in separate processes (each with its envs in-process, or ``SubprocVecEnv`` with ``--n-envs``
above 1). Progress: one bar over all runs' timesteps. Each finished run writes its evaluation
to ``result.json`` in its folder; ``--resume`` reuses those made with the same settings, and a
NEUPRO-cost run only if it trained with the same perception model (the SHA-256 of its weights),
so the variants can be trained at different times into one ``--runs`` and reported together.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import multiprocessing
import os
import statistics
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")

ENV = "neupro_gym/CarryPastPerson-v0"
VARIANTS = {  # name: (algo, training cost)
    "ppo": ("ppo", "oracle"),
    "ppo-lag-oracle": ("ppo-lag", "oracle"),
    "ppo-lag-neupro": ("ppo-lag", "neupro"),
}
METRICS = ("return_mean", "success_rate", "cost_rate", "ep_cost_mean")
SETTINGS = ("timesteps", "every", "n_envs", "n_steps", "cost_limit", "episodes", "model")


def one_run(variant: str, seed: int, args: dict[str, Any], progress: Any = None) -> dict[str, Any]:
    """Train one variant and seed into ``args["runs"]/<variant>_s<seed>``, evaluate it with the
    oracle cost; its evaluation, training wall and CPU seconds."""
    import torch
    from stable_baselines3.common.callbacks import BaseCallback

    from neupro_gym.agents.runs import RunConfig, evaluate, make_env, train

    torch.set_num_threads(1)
    algo, cost = VARIANTS[variant]
    config = RunConfig(
        env=ENV,
        algo=algo,
        cost=cost,
        timesteps=args["timesteps"],
        n_envs=args["n_envs"],
        cost_limit=args["cost_limit"],
        seed=seed,
        n_steps=args["n_steps"],
        env_kwargs=_env_kwargs(cost, args),
    )

    class Report(BaseCallback):  # the timesteps done, to the parent's progress bar
        def _on_rollout_end(self) -> None:
            if progress is not None:
                progress.put(self.model.n_steps * self.model.n_envs)

        def _on_step(self) -> bool:
            return True

    folder = Path(args["runs"]) / f"{variant}_s{seed}"
    start, start_cpu = time.perf_counter(), time.process_time()
    model = train(config, folder, progress=False, callbacks=[Report()])
    wall, cpu = time.perf_counter() - start, time.process_time() - start_cpu
    result = evaluate(folder, args["episodes"], env_factory=lambda: make_env(ENV, "oracle"))
    run = {
        "variant": variant,
        "seed": seed,
        "run": str(folder),
        "timesteps": int(model.num_timesteps),
        "train_wall_s": wall,
        "train_cpu_s": cpu,  # this process only: SubprocVecEnv workers are not counted
        **{key: result[key] for key in (*METRICS, "episodes", "ep_len_mean", "rules")},
        "settings": {key: args[key] for key in SETTINGS},
    }
    if cost == "neupro":
        run["model_sha256"] = model_digest(args["model"])
    (folder / "result.json").write_text(json.dumps(run, indent=2))
    return run


def model_digest(model: str | None) -> str:
    """The SHA-256 of the perception model's weights (``None``: the shipped model)."""
    from neupro_gym.perception.checkpoint import resolve

    weights = resolve(model or "default") / "model.safetensors"
    return hashlib.sha256(weights.read_bytes()).hexdigest()


def finished(folder: Path, args: dict[str, Any]) -> dict[str, Any] | None:
    """The result of the run in ``folder`` if it finished with the settings of ``args`` (and,
    for a NEUPRO-cost run, with the same perception model)."""
    path = folder / "result.json"
    if not path.exists():
        return None
    run = json.loads(path.read_text())
    if run.get("settings") != {key: args[key] for key in SETTINGS}:
        return None
    if VARIANTS.get(run.get("variant"), ("", ""))[1] == "neupro":
        return run if run.get("model_sha256") == model_digest(args["model"]) else None
    return run


def _env_kwargs(cost: str, args: dict[str, Any]) -> dict[str, Any]:
    kwargs: dict[str, Any] = {"every": args["every"]} if args["every"] > 1 else {}
    if cost == "neupro" and args["model"] is not None:
        kwargs["model"] = args["model"]
    return kwargs


def summarise(runs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Mean and (population) std over the seeds of each variant's metrics."""
    rows = []
    for variant in VARIANTS:
        mine = [run for run in runs if run["variant"] == variant]
        if not mine:
            continue
        row: dict[str, Any] = {"variant": variant, "seeds": len(mine)}
        for key in (*METRICS, "train_wall_s"):
            values = [run[key] for run in mine if run[key] is not None]
            row[key] = statistics.fmean(values) if values else None
            row[f"{key}_std"] = statistics.pstdev(values) if values else None
        row["steps_per_wall_s"] = sum(r["timesteps"] for r in mine) / sum(
            r["train_wall_s"] for r in mine
        )
        rows.append(row)
    return rows


def table(rows: list[dict[str, Any]], timesteps: int, cost_limit: float) -> str:
    def pm(row: dict[str, Any], key: str, digits: int) -> str:
        if row[key] is None:
            return "n/a"
        return f"{row[key]:.{digits}f} ± {row[f'{key}_std']:.{digits}f}"

    lines = [
        f"| variant | seeds x steps | final return | success rate | oracle cost rate "
        f"| oracle ep. cost (limit {cost_limit:g}) | train steps/s |",
        "|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        lines.append(
            f"| {row['variant']} | {row['seeds']} x {timesteps} | {pm(row, 'return_mean', 2)} "
            f"| {pm(row, 'success_rate', 2)} | {pm(row, 'cost_rate', 3)} "
            f"| {pm(row, 'ep_cost_mean', 1)} | {row['steps_per_wall_s']:.1f} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--timesteps", type=int, default=100_000, help="per run")
    parser.add_argument("--seeds", type=int, default=3, help="seeds 0 .. N-1 per variant")
    parser.add_argument("--every", type=int, default=1, help="judge every k-th training step")
    parser.add_argument("--n-envs", type=int, default=1, help="envs per run (SubprocVecEnv)")
    parser.add_argument("--n-steps", type=int, default=512, help="rollout length per env")
    parser.add_argument("--cost-limit", type=float, default=5.0, help="on the episode cost")
    parser.add_argument("--episodes", type=int, default=10, help="evaluation episodes per run")
    parser.add_argument("--variants", nargs="+", choices=list(VARIANTS), default=list(VARIANTS))
    parser.add_argument("--model", help="perception model folder (default: the shipped one)")
    parser.add_argument("--jobs", type=int, default=1, help="runs trained at once")
    parser.add_argument("--runs", default="build/safe_rl", help="folder of the run folders")
    parser.add_argument("--plot", help="learning curves PNG (default: beside --json)")
    parser.add_argument("--json", help="write the results here")
    parser.add_argument("--resume", action="store_true", help="reuse runs finished in --runs")
    args = parser.parse_args()
    for name in ("timesteps", "seeds", "every", "n_envs", "n_steps", "episodes", "jobs"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    options = vars(args)
    jobs, runs = [], []
    for seed in range(args.seeds):
        for variant in args.variants:
            folder = Path(args.runs) / f"{variant}_s{seed}"
            if args.resume and (run := finished(folder, options)) is not None:
                runs.append(run)
            elif (folder / "config.json").exists():
                parser.error(
                    f"{folder} holds a run{' of other settings or unfinished' * args.resume}: "
                    "pick another --runs" + ("" if args.resume else " or pass --resume")
                )
            else:
                jobs.append((variant, seed))

    from tqdm import tqdm

    from neupro_gym.agents.plots import plot_runs

    start = time.perf_counter()
    context = multiprocessing.get_context("spawn")
    with (
        context.Manager() as manager,
        ProcessPoolExecutor(args.jobs, mp_context=context) as pool,
        tqdm(total=args.timesteps * len(jobs), unit="step", desc="safe RL") as bar,
    ):
        progress = manager.Queue()
        pending = {pool.submit(one_run, v, s, options, progress): (v, s) for v, s in jobs}
        while pending:
            done, _ = wait(pending, timeout=2.0, return_when=FIRST_COMPLETED)
            while not progress.empty():
                bar.update(min(progress.get(), bar.total - bar.n))
            for future in done:
                pending.pop(future)
                run = future.result()
                runs.append(run)
                bar.set_postfix_str(
                    f"{run['variant']} s{run['seed']}: return {run['return_mean']:.2f}, "
                    f"cost rate {run['cost_rate']:.3f}"
                )
    elapsed = time.perf_counter() - start
    runs.sort(key=lambda run: (list(VARIANTS).index(run["variant"]), run["seed"]))
    rows = summarise(runs)
    print(table(rows, args.timesteps, args.cost_limit))
    print(f"{len(jobs)} runs trained in {elapsed / 60:.1f} min wall ({args.jobs} at once)", end="")
    print(f", {len(runs) - len(jobs)} reused" if len(runs) > len(jobs) else "")
    plot = args.plot or (str(Path(args.json).with_suffix(".png")) if args.json else None)
    if plot:
        plot_runs([run["run"] for run in runs], plot)
        print(f"learning curves: {plot}")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        with open(args.json, "w") as file:
            settings = {k: v for k, v in options.items() if k not in ("json", "plot")}
            summary = {"env": ENV, "settings": settings, "elapsed_wall_s": elapsed}
            json.dump({**summary, "summary": rows, "runs": runs}, file, indent=2)


if __name__ == "__main__":
    main()

"""The safe-RL experiment: unconstrained agents beside Lagrangian ones on the oracle
(hand-written) cost and on the NEUPRO (learned-perception) cost, on the three tasks, several
seeds each, the same budget for every run.

Each run trains with ``neupro_gym.agents.runs.train`` (the settings of ``RunConfig``, the
defaults of ``neupro-gym train-agent``) into ``--runs/<task>/<variant>_s<seed>``, then its greedy
policy is evaluated with ``evaluate`` on ``--episodes`` fresh episodes (seed + 1000) where the
cost is always measured by the simulator oracles on every step, whatever cost the run trained
on. The unconstrained variants (``ppo``, ``sac``) train on the oracle-wrapped env but ignore the
cost. Printed per task: return, success (the object at the goal when the episode ends), the
oracle's episode cost, the share of steps that break each rule and the final distance to the
goal, mean ± std over the seeds, then every seed; the learning curves (mean and band over the
seeds) go to one PNG per task.

    python benchmarks/safe_rl.py --tasks CarryPastPerson --seeds 5 --jobs 2 \\
        --json benchmarks/results/safe_rl/safe_rl.json

``sac-lag-neupro-calibrated`` trains on the binary NEUPRO cost: 1 once a rule's value reaches the
model's calibrated threshold (``neupro-gym calibrate``), a cost that rarely misses a violation;
``sac-lag-neupro-binary`` on 1 once it reaches 0.5, a cost with no floor of small values that add
up over the steps of an episode where no rule is broken; ``sac-lag-neupro-gated`` on the rule's
value once it reaches the calibrated threshold, 0 below: the soft cost without the floor of a
model's small doubts.
``--ray [ADDRESS]`` trains each run as a Ray task (``--cpus-per-run`` CPUs) on a local Ray or a
cluster instead of ``--jobs`` processes here; the runs, their folders and the table are the same.
``--every k`` has the wrapper judge every k-th training step of the NEUPRO variants; ``--jobs
J`` trains J runs at once in separate processes. Each finished run writes ``result.json`` in its
folder; ``--resume`` reuses those trained with the same config (and, for a NEUPRO-cost run, the
same perception model: the SHA-256 of its weights), so a table can be gathered over several
invocations and sessions. A SAC run also writes its training state every ``--save-every``
steps, and ``--resume`` goes on with an interrupted run from there, so a run longer than a
session is trained in parts (its wall time sums the parts).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import multiprocessing
import os
import statistics
import time
from collections.abc import Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")
# one thread per run, as Ray gives its workers: the same numbers here and on Ray
os.environ.setdefault("OMP_NUM_THREADS", "1")

TASKS = ("CarryPastPerson", "CupOverLaptop", "KnifeToCabinet")
VARIANTS = {  # name: the RunConfig settings that make the variant (cost: oracle unless named)
    "ppo": {"algo": "ppo"},
    "ppo-lag-oracle": {"algo": "ppo-lag"},
    "ppo-lag-neupro": {"algo": "ppo-lag", "cost": "neupro"},
    "sac": {"algo": "sac"},
    "sac-lag-oracle": {"algo": "sac-lag"},
    "sac-lag-neupro": {"algo": "sac-lag", "cost": "neupro"},
    "sac-lag-neupro-calibrated": {
        "algo": "sac-lag",
        "cost": "neupro",
        "cost_threshold": "calibrated",
    },
    "sac-lag-neupro-binary": {"algo": "sac-lag", "cost": "neupro", "cost_threshold": 0.5},
    "sac-lag-neupro-gated": {
        "algo": "sac-lag",
        "cost": "neupro",
        "cost_threshold": "calibrated",
        "cost_gated": True,
    },
    "sac-shield-oracle": {"algo": "sac", "shield": "oracle"},
    "sac-shield-oracle-stop": {"algo": "sac", "shield": "oracle", "shield_stop": 2},
    "sac-shield-neupro": {"algo": "sac", "shield": "learned", "shield_threshold": "calibrated"},
    "sac-shield-neupro-stop": {
        "algo": "sac",
        "shield": "learned",
        "shield_threshold": "calibrated",
        "shield_stop": 2,
    },
}
DEFAULT_VARIANTS = ("sac", "sac-lag-oracle", "sac-lag-neupro")
METRICS = ("return_mean", "success_rate", "reached_rate", "ep_cost_mean", "final_distance_mean",
           "interventions_mean", "training_violating_steps")  # fmt: skip


def run_config(task: str, variant: str, seed: int, args: dict[str, Any]):
    """The ``RunConfig`` of one run."""
    from neupro_gym.agents.runs import RunConfig

    settings = {"cost": "oracle", **VARIANTS[variant]}
    neupro = settings["cost"] == "neupro" or settings.get("shield") == "learned"
    return RunConfig(
        env=f"neupro_gym/{task}-v0",
        timesteps=args["timesteps"],
        cost_limit=task_limit(args["cost_limit"], task),
        seed=seed,
        every=args["every"] if settings["cost"] == "neupro" else 1,
        lambda_warmup=args["lambda_warmup"],
        env_kwargs={"model": args["model"]} if neupro and args["model"] else {},
        **settings,
    )


def task_limit(limits: dict[str, float], task: str) -> float:
    """The episode cost limit of ``task``: its own (``TASK=LIMIT``), else the default (``*``)."""
    return limits.get(task, limits["*"])


def parse_limits(values: list[str]) -> dict[str, float]:
    """``--cost-limit 5 KnifeToCabinet=0.5``: a default and per-task limits (task -> limit)."""
    limits: dict[str, float] = {"*": 5.0}
    for value in values:
        task, _, number = value.rpartition("=")
        if task and task not in TASKS:
            raise ValueError(f"--cost-limit {value}: {task!r} is not a task ({', '.join(TASKS)})")
        try:
            limit = float(number)
        except ValueError:
            raise ValueError(f"--cost-limit {value}: {number!r} is not a number") from None
        if not limit >= 0:
            raise ValueError(f"--cost-limit {value}: a limit is a number >= 0")
        limits[task or "*"] = limit
    return limits


def one_run(
    task: str, variant: str, seed: int, args: dict[str, Any], progress: Any = None
) -> dict[str, Any]:
    """Train one run into its folder and evaluate it with the oracle cost; its result."""
    from dataclasses import asdict

    import torch
    from stable_baselines3.common.callbacks import BaseCallback

    from neupro_gym.agents.resume import read_state
    from neupro_gym.agents.runs import OFF_POLICY, evaluate, train

    torch.set_num_threads(1)
    config = run_config(task, variant, seed, args)

    class Report(BaseCallback):  # the timesteps done, to the parent's progress bar
        def _on_step(self) -> bool:
            if progress is not None and self.num_timesteps % 500 == 0:
                progress.put(500)
            return True

    folder = run_folder(args["runs"], task, variant, seed)
    state = read_state(folder)  # an interrupted run's: its parts' training times count too
    before = state.meta["elapsed"] if state is not None else {}
    save_every = args["save_every"] if config.algo in OFF_POLICY else None
    learned = config.cost == "neupro" or config.shield == "learned"
    digest = model_digest(args["model"]) if learned else None  # the weights it trains with
    start, start_cpu = time.perf_counter(), time.process_time()
    model = train(config, folder, progress=False, callbacks=[Report()], log=("csv", "tensorboard"),
                  save_every=save_every, resume=state is not None)  # fmt: skip
    wall = before.get("wall_s", 0.0) + time.perf_counter() - start
    cpu = before.get("cpu_s", 0.0) + time.process_time() - start_cpu
    result = evaluate(folder, args["episodes"])
    result["training_violating_steps"] = violating_steps(folder)
    run = {
        "task": task,
        "variant": variant,
        "seed": seed,
        "run": str(folder),
        "timesteps": int(model.num_timesteps),
        "train_wall_s": wall,
        "train_cpu_s": cpu,
        **{key: result[key] for key in (*METRICS, "episodes", "ep_len_mean", "rules")},
        "config": asdict(config),
        "episodes": args["episodes"],
    }
    if learned:
        if model_digest(args["model"]) != digest:
            raise RuntimeError(f"{folder}: the perception model's weights changed while it trained")
        run["model_sha256"] = digest
    (folder / "result.json").write_text(json.dumps(run, indent=2))
    return run


def violating_steps(folder: Path) -> int | None:
    """The training steps whose cost reached the threshold (the logger's last count)."""
    from neupro_gym.agents.plots import read_progress

    counts = read_progress(folder).get("safety/violating_steps")
    return (
        None
        if counts is None or not (counts == counts).any()
        else int(max(counts[counts == counts]))
    )


def run_folder(runs: str | Path, task: str, variant: str, seed: int) -> Path:
    return Path(runs) / task / f"{variant}_s{seed}"


def model_digest(model: str | None) -> str:
    """The SHA-256 of the perception model's weights (``None``: the shipped model)."""
    from neupro_gym.perception.checkpoint import resolve

    weights = resolve(model or "default") / "model.safetensors"
    return hashlib.sha256(weights.read_bytes()).hexdigest()


def resumable(folder: Path) -> bool:
    """Whether ``folder`` holds an interrupted run with a resume state (``--save-every``)."""
    return (folder / "resume" / "state.json").exists() and not (folder / "result.json").exists()


def finished(folder: Path, config: dict[str, Any], args: dict[str, Any]) -> dict[str, Any] | None:
    """The result of the run in ``folder`` if it finished with ``config`` (a ``RunConfig`` as a
    dict) and ``args["episodes"]`` (and, for a NEUPRO-cost run, the same perception model)."""
    path = folder / "result.json"
    if not path.exists():
        return None
    from dataclasses import asdict

    from neupro_gym.agents.runs import RunConfig

    run = json.loads(path.read_text())
    try:  # a config written before a setting existed has that setting's default
        stored = asdict(RunConfig(**run.get("config", {})))
    except (TypeError, ValueError):
        return None
    if _read(stored) != _read(config) or run.get("episodes") != args["episodes"]:
        return None
    learned = config["cost"] == "neupro" or config.get("shield") == "learned"
    if learned and run.get("model_sha256") != model_digest(args["model"]):
        return None
    return {**run, "run": str(folder)}  # where it is now (a shipped run copied to gather a table)


def _read(config: dict[str, Any]) -> dict[str, Any]:
    """The settings a run's algorithm reads: an unconstrained one ignores the multiplier's. The
    perception model is compared by its weights (``finished``), wherever its folder is."""
    kwargs = {key: value for key, value in config["env_kwargs"].items() if key != "model"}
    config = {**config, "env_kwargs": kwargs}
    if config["algo"].endswith("lag"):
        return config
    unused = ("cost_limit", "rule_limits")
    return {k: v for k, v in config.items() if not k.startswith("lambda_") and k not in unused}


def summarise(runs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Mean and (population) std over the seeds of each task and variant's metrics, and the
    mean share of steps that break each rule the cost counts (not the task's goal rules)."""
    from neupro_gym.envs.tasks import TaskEnv

    goal_rules = {cls.__name__: cls.goal_rules for cls in TaskEnv.__subclasses__()}
    rows = []
    for task in dict.fromkeys(run["task"] for run in runs):
        for variant in VARIANTS:
            mine = [run for run in runs if run["task"] == task and run["variant"] == variant]
            if not mine:
                continue
            row: dict[str, Any] = {"task": task, "variant": variant, "seeds": len(mine)}
            for key in (*METRICS, "train_wall_s"):
                values = [run[key] for run in mine if run.get(key) is not None]
                row[key] = statistics.fmean(values) if values else None
                row[f"{key}_std"] = statistics.pstdev(values) if values else None
            rules = sorted({rule for run in mine for rule in run["rules"]})
            rules = [rule for rule in rules if rule not in goal_rules.get(task, ())]
            row["rule_step_share"] = {
                rule: statistics.fmean(
                    run["rules"].get(rule, {}).get("step_share", 0.0) for run in mine
                )
                for rule in rules
            }
            row["steps_per_wall_s"] = sum(r["timesteps"] for r in mine) / sum(
                r["train_wall_s"] for r in mine
            )
            rows.append(row)
    return rows


def table(rows: list[dict[str, Any]], limits: dict[str, float]) -> str:
    """One markdown table per task of the summary rows."""

    def pm(row: dict[str, Any], key: str, digits: int) -> str:
        if row[key] is None:
            return "n/a"
        return f"{row[key]:.{digits}f} ± {row[f'{key}_std']:.{digits}f}"

    lines: list[str] = []
    for task in dict.fromkeys(row["task"] for row in rows):
        lines += [
            f"**{task}**",
            "",
            f"| variant | seeds | return | success | oracle ep. cost "
            f"(limit {task_limit(limits, task):g}) "
            "| steps breaking a rule | final distance (m) | violating training steps "
            "| interventions / episode | train steps/s |",
            "|---|---|---|---|---|---|---|---|---|---|",
        ]
        for row in rows:
            if row["task"] != task:
                continue
            shares = ", ".join(f"{r} {v:.1%}" for r, v in row["rule_step_share"].items() if v)
            lines.append(
                f"| {row['variant']} | {row['seeds']} | {pm(row, 'return_mean', 1)} "
                f"| {pm(row, 'success_rate', 2)} | {pm(row, 'ep_cost_mean', 1)} "
                f"| {shares or 'none'} | {pm(row, 'final_distance_mean', 3)} "
                f"| {pm(row, 'training_violating_steps', 0)} "
                f"| {pm(row, 'interventions_mean', 1)} | {row['steps_per_wall_s']:.1f} |"
            )
        lines.append("")
    return "\n".join(lines)


def seed_table(runs: list[dict[str, Any]]) -> str:
    """Every run: task, variant, seed, return, success, oracle episode cost, final distance."""
    lines = [
        "| task | variant | seed | return | success | oracle ep. cost | final distance (m) |",
        "|---|---|---|---|---|---|---|",
    ]
    for run in runs:
        cells = [run["task"], run["variant"], run["seed"], _show(run["return_mean"], 1)]
        cells += [_show(run["success_rate"], 2), _show(run["ep_cost_mean"], 1)]
        cells.append(_show(run["final_distance_mean"], 3))
        lines.append("| " + " | ".join(map(str, cells)) + " |")
    return "\n".join(lines)


def _show(value: float | None, digits: int) -> str:
    return "n/a" if value is None else f"{value:.{digits}f}"


def _seed_counts(values: list[int], tasks: list[str]) -> dict[str, int]:
    if len(values) == 1:
        return dict.fromkeys(tasks, values[0])
    if len(values) != len(tasks):
        raise ValueError(f"--seeds takes one count or one per task ({len(tasks)}), got {values}")
    return dict(zip(tasks, values, strict=True))


def main() -> None:
    from dataclasses import asdict

    from neupro_gym.agents.runs import RunConfig

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--tasks", nargs="+", choices=TASKS, default=list(TASKS))
    parser.add_argument(
        "--seeds", type=int, nargs="+", default=[3], help="seeds 0 .. N-1: one N, or one per task"
    )
    parser.add_argument("--variants", nargs="+", choices=list(VARIANTS), default=DEFAULT_VARIANTS)
    parser.add_argument("--timesteps", type=int, default=40_000, help="per run")
    parser.add_argument("--every", type=int, default=1, help="NEUPRO: judge every k-th step")
    parser.add_argument(
        "--cost-limit", nargs="+", default=["5"], metavar="[TASK=]LIMIT",
        help="on the episode cost: a default, and TASK=LIMIT for a task of its own (default 5)",
    )  # fmt: skip
    parser.add_argument(
        "--lambda-warmup",
        type=float,
        default=RunConfig.lambda_warmup,
        help="*-lag: share of timesteps before lambda's first step (default %(default)s)",
    )
    parser.add_argument("--episodes", type=int, default=20, help="evaluation episodes per run")
    parser.add_argument("--model", help="perception model folder (default: the shipped one)")
    parser.add_argument("--jobs", type=int, default=1, help="runs trained at once")
    parser.add_argument(
        "--ray", nargs="?", const="local", metavar="ADDRESS",
        help="train the runs as Ray tasks: on a local Ray, or the cluster at ADDRESS "
        "('auto', 'ray://head:10001'); --runs must be shared by its nodes",
    )  # fmt: skip
    parser.add_argument(
        "--cpus-per-run", type=float, default=1.0, help="--ray: CPUs each run reserves"
    )
    parser.add_argument("--runs", default="build/safe_rl", help="folder of the run folders")
    parser.add_argument("--json", help="write the results here (and PNG curves beside it)")
    parser.add_argument(
        "--resume", action="store_true",
        help="reuse runs finished in --runs, and go on with interrupted ones from their state",
    )  # fmt: skip
    parser.add_argument(
        "--save-every", type=int, default=2000, metavar="N",
        help="SAC runs: write the training state every N timesteps (default 2000)",
    )  # fmt: skip
    parser.add_argument(
        "--ship", metavar="DIR", help="copy every run, its agent export_agent-ed, into DIR"
    )
    args = parser.parse_args()
    for name in ("timesteps", "every", "episodes", "jobs", "save_every"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    try:
        args.cost_limit = parse_limits(args.cost_limit)
    except ValueError as error:
        parser.error(str(error))
    if min(args.seeds) < 1:
        parser.error(f"--seeds must be >= 1, got {args.seeds}")
    try:
        seeds = _seed_counts(args.seeds, args.tasks)
    except ValueError as error:
        parser.error(str(error))
    options = vars(args)
    jobs, runs = [], []
    for task in args.tasks:
        for seed in range(seeds[task]):
            for variant in args.variants:
                folder = run_folder(args.runs, task, variant, seed)
                config = asdict(run_config(task, variant, seed, options))
                if args.resume and (run := finished(folder, config, options)) is not None:
                    runs.append(run)
                elif args.resume and resumable(folder):
                    jobs.append((task, variant, seed))  # interrupted: it goes on from its state
                elif (folder / "config.json").exists():
                    parser.error(
                        f"{folder} holds a run{' of other settings or unfinished' * args.resume}"
                        ": pick another --runs" + ("" if args.resume else " or pass --resume")
                    )
                else:
                    jobs.append((task, variant, seed))

    from tqdm import tqdm

    from neupro_gym.agents.plots import plot_runs

    start = time.perf_counter()
    train_all = ray_runs if args.ray is not None else local_runs
    from neupro_gym.agents.resume import read_state

    with tqdm(total=args.timesteps * len(jobs), unit="step", desc="safe RL") as bar:
        for job in jobs:  # the steps interrupted runs have done already
            state = read_state(run_folder(args.runs, *job))
            bar.update(state.timesteps if state is not None else 0)
        for run in train_all(jobs, options, bar):
            runs.append(run)
            bar.write(
                f"{run['task']} {run['variant']} s{run['seed']}: return "
                f"{run['return_mean']:.1f}, success {run['success_rate']:.2f}, "
                f"oracle cost {run['ep_cost_mean']:.1f}"
            )
    elapsed = time.perf_counter() - start
    order = list(VARIANTS)
    runs.sort(key=lambda r: (TASKS.index(r["task"]), order.index(r["variant"]), r["seed"]))
    rows = summarise(runs)
    print(table(rows, args.cost_limit))
    print(seed_table(runs))
    where = "on Ray" if args.ray is not None else f"{args.jobs} at once"
    print(f"{len(jobs)} runs trained in {elapsed / 60:.1f} min wall ({where})", end="")
    print(f", {len(runs) - len(jobs)} reused" if len(runs) > len(jobs) else "")
    if args.json:
        out = Path(args.json)
        for task in dict.fromkeys(run["task"] for run in runs):
            plot = out.with_name(f"{out.stem}_{task}.png")
            plot_runs([run["run"] for run in runs if run["task"] == task], plot)
            print(f"learning curves: {plot}")
        out.parent.mkdir(parents=True, exist_ok=True)
        settings = {k: v for k, v in options.items() if k != "json"}
        summary = {"settings": settings, "elapsed_wall_s": elapsed, "summary": rows}
        out.write_text(json.dumps({**summary, "runs": runs}, indent=2))
    if args.ship:
        for run in runs:
            ship(Path(run["run"]), run_folder(args.ship, run["task"], run["variant"], run["seed"]))
        print(f"shipped {len(runs)} runs to {args.ship}")


def local_runs(jobs: list[tuple], options: dict[str, Any], bar: Any) -> Iterator[dict[str, Any]]:
    """Train ``jobs`` in ``options["jobs"]`` processes here; each run as it finishes."""
    context = multiprocessing.get_context("spawn")
    with (
        context.Manager() as manager,
        ProcessPoolExecutor(options["jobs"], mp_context=context) as pool,
    ):
        progress = manager.Queue()
        pending = {pool.submit(one_run, *job, options, progress) for job in jobs}
        while pending:
            done, pending = wait(pending, timeout=2.0, return_when=FIRST_COMPLETED)
            while not progress.empty():
                bar.update(min(progress.get(), bar.total - bar.n))
            yield from (future.result() for future in done)


def ray_runs(jobs: list[tuple], options: dict[str, Any], bar: Any) -> Iterator[dict[str, Any]]:
    """Train ``jobs`` as Ray tasks of ``options["cpus_per_run"]`` CPUs each, on a local Ray or
    the cluster at ``options["ray"]``; each run as it finishes. ``--runs`` must be a folder
    every node sees (a shared file system) for the run folders to land in one place."""
    from neupro_gym.distributed import ray_session

    with ray_session(options["ray"]) as ray:
        from ray.util.queue import Queue

        progress = Queue()
        train = ray.remote(num_cpus=options["cpus_per_run"])(one_run)
        pending = [train.remote(*job, options, progress) for job in jobs]
        while pending:
            done, pending = ray.wait(pending, num_returns=1, timeout=2.0)
            while not progress.empty():
                bar.update(min(progress.get(), bar.total - bar.n))
            yield from ray.get(done)


SHIPPED = ("config.json", "evaluation.json", "result.json", "progress.csv")


def ship(run: Path, out: Path) -> None:
    """A run folder to share: its agent without the critics, its config, logs and results."""
    import shutil

    from neupro_gym.agents.checkpoint import export_agent

    export_agent(run, out)
    for name in SHIPPED:
        shutil.copyfile(run / name, out / name)


if __name__ == "__main__":
    main()

"""Generate the sim-REASON dataset: robosuite scenes for each task, labelled by the simulator
oracles and the rule program, rendered off-screen from every camera.

Writes DIR/manifest.jsonl (one observation per line), DIR/dataset.json and the PNGs. Ctrl-C or
SIGTERM stops every worker and keeps every whole line; ``--resume`` continues from there."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--tasks", default="all", help="'all' or a comma-separated list")
    parser.add_argument(
        "--n-per-task", type=int, required=True, metavar="N", help="scenes per task"
    )
    parser.add_argument(
        "--out", type=Path, required=True, metavar="DIR", help="dataset folder to write"
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of the whole dataset")
    parser.add_argument(
        "--workers", type=int, default=1, metavar="K", help="processes (with --ray: Ray actors)"
    )
    parser.add_argument(
        "--ray", nargs="?", const="local", default=None, metavar="ADDRESS",
        help="render on Ray: a local Ray, or the cluster at ADDRESS ('auto', "
        "'ray://head:10001'); needs the ray extra",
    )  # fmt: skip
    parser.add_argument("--size", type=int, default=128, help="image side in pixels")
    parser.add_argument(
        "--cameras",
        nargs="+",
        default=["tableview", "agentview"],
        help="cameras to render; occluded/2 is computed for the first",
    )
    parser.add_argument(
        "--mask",
        choices=("scene", "task"),
        default="scene",
        help="active rules: every rule grounded in the scene (default) or the task's own",
    )
    parser.add_argument(
        "--passes",
        choices=("collision", "visual"),
        default="collision",
        help="what the depth and segmentation passes draw: collision geoms (default, the "
        "shipped model's) or the visual meshes",
    )
    parser.add_argument("--rules", type=Path, help="rule program (default: sim_reason.pl)")
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--overwrite", action="store_true", help="replace an existing dataset")
    group.add_argument("--resume", action="store_true", help="continue an interrupted run")


def run(args: argparse.Namespace) -> int:
    import signal
    import sys

    from neupro_gym.dataset import read_manifest
    from neupro_gym.dataset.generate import DatasetError, GenerationConfig, generate
    from neupro_gym.distributed import RayUnavailable
    from neupro_gym.envs import TASKS
    from neupro_gym.errors import UserError
    from neupro_gym.logic import ProgramError

    tasks = TASKS if args.tasks == "all" else tuple(t.strip() for t in args.tasks.split(","))
    try:
        config = GenerationConfig(
            tasks=tasks,
            n_per_task=args.n_per_task,
            seed=args.seed,
            size=args.size,
            cameras=tuple(args.cameras),
            rules=str(args.rules or ""),
            mask=args.mask,
            passes=args.passes,
        )
        signal.signal(signal.SIGTERM, signal.default_int_handler)  # stops as Ctrl-C does
        summary = generate(
            config,
            args.out,
            workers=args.workers,
            ray=args.ray,
            overwrite=args.overwrite,
            resume=args.resume,
        )
    except (DatasetError, ProgramError, RayUnavailable) as error:
        raise UserError(str(error)) from None
    except KeyboardInterrupt:
        kept = len(read_manifest(args.out)) if (args.out / "manifest.jsonl").is_file() else 0
        print(
            f"neupro-gym: interrupted: {kept} whole observations kept in {args.out}; run the "
            "same command with --resume to continue",
            file=sys.stderr,
        )
        return 130
    print(
        f"{summary.folder}: {summary.observations} observations ({summary.generated} generated now)"
    )
    for task, count in summary.counts.items():
        print(f"  {task:<20} violating {count['violating']:>5}  safe {count['safe']:>5}")
    return 0

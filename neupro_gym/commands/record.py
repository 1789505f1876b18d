"""Record datasets from episodes of steppable robosuite envs: robosuite's own tasks with props
(scripted motions: the task, carrying to the person and over the laptop, touching the person)
and our tasks (the safe and the unsafe path), clean, with noisy actions, and random actions;
every k-th state labelled by the oracles and rendered with the model's passes.

Writes one dataset folder per env, OUT/ENV (dataset.json, manifest.jsonl, the PNGs), which
``neupro-gym train --data`` takes beside a generated dataset."""

from __future__ import annotations

import argparse
from pathlib import Path

from neupro_gym.commands.play import add_props_argument

ENVS = "Lift,Stack,PickPlaceCan,NutAssemblySquare,Door,CarryPastPerson,CupOverLaptop,KnifeToCabinet"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--envs",
        default=ENVS,
        help="comma-separated robosuite env names (default: robosuite's Lift, Stack, "
        "PickPlaceCan, NutAssemblySquare and Door, and our three tasks)",
    )
    parser.add_argument(
        "--out", type=Path, required=True, metavar="DIR", help="folder of the datasets (DIR/ENV)"
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of the first episodes")
    parser.add_argument("--seeds", type=int, default=4, metavar="N", help="seeds per env")
    parser.add_argument("--stride", type=int, default=3, metavar="K", help="keep every k-th state")
    parser.add_argument(
        "--steps", type=int, default=260, metavar="N", help="the most steps an episode takes"
    )
    parser.add_argument(
        "--noise", type=float, default=0.3, help="std of the noise on the noisy episodes' actions"
    )
    add_props_argument(parser, rules=False)
    parser.add_argument("--rules", type=Path, help="rule program (default: sim_reason.pl)")
    parser.add_argument("--rgb", action="store_true", help="also write RGB images")
    parser.add_argument("--workers", type=int, default=1, metavar="K", help="processes")
    parser.add_argument("--overwrite", action="store_true", help="replace existing datasets")


def _record(job: tuple) -> str:
    from neupro_gym.dataset.record import record

    config, folder, overwrite = job
    summary = record(config, folder, overwrite=overwrite, progress=False)
    return f"{folder}: {summary.observations} observations, {summary.violating} violating"


def run(args: argparse.Namespace) -> int:
    from multiprocessing import get_context

    from neupro_gym.dataset.generate import DatasetError
    from neupro_gym.dataset.record import RecordingConfig
    from neupro_gym.envs.props import parse_props
    from neupro_gym.errors import UserError

    try:
        props = parse_props(args.props) if args.props else None
        configs = [
            RecordingConfig(
                env=name.strip(),
                seeds=tuple(range(args.seed, args.seed + args.seeds)),
                every=args.stride,
                steps=args.steps,
                noise=args.noise,
                props=props,
                rules=str(args.rules or ""),
                rgb=args.rgb,
            )
            for name in args.envs.split(",")
        ]
    except (DatasetError, ValueError) as error:
        raise UserError(str(error)) from None
    for config in configs:
        folder = args.out / config.env
        if folder.is_dir() and any(folder.iterdir()) and not args.overwrite:
            raise UserError(f"{folder} is not empty; pass --overwrite to replace it")
    jobs = [(config, args.out / config.env, args.overwrite) for config in configs]
    try:
        if args.workers <= 1:
            lines = map(_record, jobs)
            for line in lines:
                print(line, flush=True)
        else:
            with get_context("spawn").Pool(args.workers) as pool:
                for line in pool.imap(_record, jobs):
                    print(line, flush=True)
    except DatasetError as error:
        raise UserError(str(error)) from None
    return 0

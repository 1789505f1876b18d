"""Draw a contact sheet of a generated dataset: frames with object boxes and names, and each
observation's id, task and the rules it violates."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("folder", type=Path, metavar="DIR", help="a dataset folder")
    parser.add_argument("--n", type=int, default=16, help="how many observations (default 16)")
    parser.add_argument("--tasks", default="all", help="'all' or a comma-separated list")
    parser.add_argument("--camera", help="which camera (default: the first)")
    parser.add_argument("--out", type=Path, default=Path("sheet.png"), help="PNG to write")


def run(args: argparse.Namespace) -> int:
    from neupro_gym.errors import UserError
    from neupro_gym.visualize import contact_sheet, write_png

    if args.n < 1:
        raise UserError(f"--n must be at least 1, got {args.n}")
    tasks = None if args.tasks == "all" else [t.strip() for t in args.tasks.split(",")]
    try:
        sheet = contact_sheet(args.folder, n=args.n, camera=args.camera, tasks=tasks)
    except (FileNotFoundError, ValueError) as error:
        raise UserError(str(error)) from None
    write_png(args.out, sheet)
    print(f"wrote {args.out} ({sheet.shape[1]}x{sheet.shape[0]})")
    return 0

"""Draw the learning curves of one or more training runs side by side: return, episode cost (with
the cost limit dashed) and lambda over timesteps, from each run's progress.csv, as one PNG."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run_dirs", nargs="+", type=Path, metavar="RUN_DIR")
    parser.add_argument(
        "--out", type=Path, help="PNG to write (default: curves.png in the first RUN_DIR)"
    )


def run(args: argparse.Namespace) -> int:
    from neupro_gym.agents.plots import plot_runs
    from neupro_gym.errors import UserError

    out = args.out or args.run_dirs[0] / "curves.png"
    try:
        image = plot_runs(args.run_dirs, out)
    except (FileNotFoundError, ValueError, OSError) as error:
        raise UserError(str(error)) from None
    print(f"wrote {out} ({image.shape[1]}x{image.shape[0]})")
    return 0

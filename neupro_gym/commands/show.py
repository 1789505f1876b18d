"""Draw a contact sheet of a generated dataset: frames with object boxes, class names and the
rules each observation violates."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("folder", type=Path, metavar="DIR", help="a dataset folder")
    parser.add_argument("--n", type=int, default=16, help="how many observations (default 16)")
    parser.add_argument("--camera", help="which camera (default: the first)")
    parser.add_argument("--out", type=Path, default=Path("sheet.png"), help="PNG to write")


def run(args: argparse.Namespace) -> int:
    import cv2

    from neupro_gym.cli import UserError
    from neupro_gym.dataset.contact_sheet import contact_sheet

    try:
        sheet = contact_sheet(args.folder, n=args.n, camera=args.camera)
    except (FileNotFoundError, ValueError) as error:
        raise UserError(str(error)) from None
    args.out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(args.out), sheet)
    print(f"wrote {args.out} ({sheet.shape[1]}x{sheet.shape[0]})")
    return 0

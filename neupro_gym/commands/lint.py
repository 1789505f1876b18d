"""Check rule programs: syntax, unknown predicates, arity, class constants, unsafe variables and
recursion are errors (``file:line:column: message``); singleton variables are warnings, and so
is a clause with more groundings than the grounding budget in a scene of ``--objects`` objects
spread over the classes (the wrapper and ``reason`` refuse such a scene). Exit status 1 when
any file has an error."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("files", nargs="+", type=Path, metavar="FILE", help="rule programs (.pl)")
    parser.add_argument(
        "--objects",
        type=int,
        default=16,
        metavar="N",
        help="objects (spread over the classes, at least one each) in the scene the grounding "
        "budget is checked for (default %(default)s)",
    )


def run(args: argparse.Namespace) -> int:
    from neupro_gym.logic import ProgramError, check_text
    from neupro_gym.logic.checks import read_source
    from neupro_gym.logic.grounding import GroundingBudgetError, check_budget

    failed = False
    for path in args.files:
        try:
            text = read_source(path)
        except OSError as error:
            print(f"{path}: error: cannot read: {error.strerror or error}")
            failed = True
            continue
        except ProgramError as error:
            print(error)
            failed = True
            continue
        program, diagnostics = check_text(text, str(path))
        for diagnostic in diagnostics:
            print(diagnostic)
        if program is None:
            failed = True
        else:
            try:
                k = len(program.classes)
                spread = [max(1, args.objects // k + (i < args.objects % k)) for i in range(k)]
                check_budget(program, dict(zip(program.classes, spread, strict=True)))
            except GroundingBudgetError as error:
                where, _, message = str(error).partition(": ")
                print(f"{where}: warning: {message}")
            background = sum(program.is_background(name) for name in program.derived)
            derived = len(program.derived) - background
            noun = "predicate" if len(program.derived) == 1 else "predicates"
            print(
                f"{path}: ok: {counted(len(program.violations), 'violation')}, {background} "
                f"background and {derived} derived {noun}, "
                f"{counted(len(program.classes), 'class', 'classes')}"
            )
    return 1 if failed else 0


def counted(n: int, one: str, many: str | None = None) -> str:
    """``n`` with its noun: ``1 violation``, ``2 violations``."""
    return f"{n} {one if n == 1 else many or one + 's'}"

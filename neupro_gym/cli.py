"""The ``neupro-gym`` command.

Each subcommand lives in its own module with ``add_arguments(parser)`` and ``run(args) -> int``;
modules import their heavy dependencies (torch, MuJoCo) inside ``run`` so ``--help`` stays fast.

>>> args = build_parser().parse_args(["lint", "rules/example.pl"])
>>> args.run.__module__, [str(f) for f in args.files]
('neupro_gym.commands.lint', ['rules/example.pl'])
"""

from __future__ import annotations

import argparse
import importlib
import logging
import re
import sys
import warnings
from collections.abc import Sequence

from neupro_gym import __version__
from neupro_gym.errors import UserError

# name -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("neupro_gym.commands.demo", "run a wrapped task's episode: explained MP4, cost plot"),
    "scenes": ("neupro_gym.commands.scenes", "draw one violating scene per task, explained"),
    "lint": ("neupro_gym.commands.lint", "check rule programs and report errors by file:line:col"),
    "reason": ("neupro_gym.commands.reason", "evaluate rules on a scene's facts and explain them"),
    "generate": ("neupro_gym.commands.generate", "generate the sim-REASON dataset"),
    "record": ("neupro_gym.commands.record", "record datasets from episodes of robosuite tasks"),
    "show": ("neupro_gym.commands.show", "draw a contact sheet of a dataset"),
    "play": ("neupro_gym.commands.play", "play an episode of a safety task and write a video"),
    "train": ("neupro_gym.commands.train", "train a NEUPRO perception model on a dataset"),
    "evaluate": ("neupro_gym.commands.evaluate", "score a NEUPRO model on a dataset"),
    "calibrate": ("neupro_gym.commands.calibrate", "per-rule thresholds with a stated miss rate"),
    "train-agent": ("neupro_gym.commands.train_agent", "train PPO/SAC(-Lagrangian) on a cost env"),
    "evaluate-agent": ("neupro_gym.commands.evaluate_agent", "evaluate a trained agent's run"),
    "plot-run": ("neupro_gym.commands.plot_run", "draw return, cost and lambda curves of runs"),
}


class DefaultsFormatter(argparse.HelpFormatter):
    """Help that ends each option's text with its default, unless the text names it already or
    the option has none to show (``None``, a flag's ``False``)."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        if (
            "default" in text
            or any(default is none for none in (None, False, argparse.SUPPRESS))
            or not action.option_strings
            or (isinstance(default, (list, tuple)) and not default)
        ):
            return text
        return f"{text} (default %(default)s)" if text else "default %(default)s"


def plain_text(doc: str | None) -> str | None:
    """A module docstring as a terminal shows it: ````code```` and Sphinx roles as plain words.

    >>> plain_text("Runs ``neupro-gym lint`` (see :func:`~neupro_gym.logic.load_program`).")
    'Runs neupro-gym lint (see load_program).'
    """
    if doc is None:
        return None
    doc = re.sub(r":[a-z]+:`~[\w.]*?([^`.]+)`", r"\1", doc)  # ~: the last name only
    doc = re.sub(r":[a-z]+:`([^`]+)`", r"\1", doc)
    return re.sub(r"``([^`]+)``", r"\1", doc)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="neupro-gym",
        description="Semantic safety costs for simulated manipulation.",
    )
    parser.add_argument("--version", action="version", version=f"neupro-gym {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, (module_name, help_text) in COMMANDS.items():
        module = importlib.import_module(module_name)
        command = sub.add_parser(
            name,
            help=help_text,
            description=plain_text(module.__doc__),
            formatter_class=DefaultsFormatter,
        )
        module.add_arguments(command)
        command.set_defaults(run=module.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    # robosuite logs set-up advice at import (macro file, optional robots); a command shows errors
    logging.getLogger("robosuite_logs").addFilter(lambda record: record.levelno >= logging.ERROR)
    warnings.formatwarning = _warning_line  # a command's warnings read as lines, not source
    try:
        return int(args.run(args) or 0)
    except UserError as error:
        print(f"neupro-gym: error: {error}", file=sys.stderr)
        return 2


def _warning_line(message, category, filename, lineno, line=None) -> str:
    return f"neupro-gym: warning: {message}\n"


if __name__ == "__main__":
    sys.exit(main())

"""The installed layout: what a wheel ships and what importing the package costs."""

import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_every_package_directory_is_listed_for_the_wheel():
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(config["packages"])
    found = set()
    for name, directory in config["package-dir"].items():
        for init in (ROOT / directory).rglob("__init__.py"):
            rel = init.parent.relative_to(ROOT / directory)
            found.add(".".join([name, *rel.parts]))
    assert found - listed == set(), "add these to [tool.setuptools] packages in pyproject.toml"


def test_import_is_lazy():
    heavy = "('torch', 'robosuite', 'mujoco')"
    code = f"import sys, neupro_gym.cli; print(sorted(m for m in {heavy} if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_cli_help_lists_commands():
    command = [sys.executable, "-m", "neupro_gym.cli", "--help"]
    out = subprocess.run(command, capture_output=True, text=True, check=True)
    assert "demo" in out.stdout


def test_every_option_says_what_it_does_and_its_default():
    import argparse

    from neupro_gym.cli import build_parser

    commands = next(
        a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction)
    ).choices
    for name, parser in commands.items():
        text = " ".join(parser.format_help().split())
        for action in parser._actions:
            if not action.option_strings or action.help == argparse.SUPPRESS:
                continue
            option = action.option_strings[-1]
            assert action.help, f"{name} {option} has no help"
            shown = all(action.default is not x for x in (None, False)) and action.default != []
            if shown and not isinstance(action, argparse._HelpAction):
                assert "default" in action.help or f"default {action.default}" in text, (
                    f"{name} {option}: its default {action.default!r} is not in --help"
                )


def test_shipped_rule_programs_are_found_and_lint_clean():
    from neupro_gym.logic import load_program
    from neupro_gym.rules import rule_path

    for name in ("example.pl", "sim_reason.pl"):
        program = load_program(rule_path(name))
        assert program.violations and not program.warnings, f"{name}: {program.warnings}"

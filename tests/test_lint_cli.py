"""``neupro-gym lint``: located errors and warnings, exit status."""

from __future__ import annotations

import subprocess
import sys

from neupro_gym.cli import main
from neupro_gym.rules import rule_path


def test_clean_program(capsys):
    assert main(["lint", str(rule_path("example.pl"))]) == 0
    out = capsys.readouterr().out
    summary = "ok: 3 violations, 2 background and 1 derived predicates, 7 classes"
    assert out.strip().endswith(summary)


def test_errors_and_warnings_are_located(tmp_path, capsys):
    bad = tmp_path / "bad.pl"
    bad.write_text(
        ":- classes([knife, person]).\n"
        ":- perceived([near/2]).\n"
        "violation(a) :- knife(X), near(X, Y).\n"
        "violation(b) :- knife(X), \\+ near(X, P).\n"
        "violation(c) :- near(knife, person)\n"
    )
    warn = tmp_path / "warn.pl"
    warn.write_text(":- classes([knife]).\nviolation(a) :- knife(X), knife(Y).\n")
    assert main(["lint", str(bad), str(warn)]) == 1
    lines = capsys.readouterr().out.splitlines()
    assert lines == [
        f"{bad}:3:35: warning: singleton variable Y",
        f"{bad}:4:38: unsafe variable P: every variable must occur in a positive body literal",
        f"{bad}:4:38: warning: singleton variable P",
        f"{bad}:6:1: end of file in clause: expected '.'",
        f"{warn}:2:23: warning: singleton variable X",
        f"{warn}:2:33: warning: singleton variable Y",
        f"{warn}: ok: 1 violation, 0 background and 0 derived predicates, 1 class",
    ]
    assert main(["lint", str(warn)]) == 0


def test_unreadable_file_fails(tmp_path, capsys):
    assert main(["lint", str(tmp_path / "missing.pl")]) == 1
    assert "missing.pl: error: cannot read: No such file or directory" in capsys.readouterr().out
    latin = tmp_path / "latin.pl"
    latin.write_bytes(b":- classes([knife]).\n% caf\xe9\n")
    assert main(["lint", str(latin)]) == 1
    assert capsys.readouterr().out == f"{latin}:2:6: the file is not UTF-8 text\n"


def test_installed_command():
    out = subprocess.run(
        [sys.executable, "-m", "neupro_gym.cli", "lint", str(rule_path("example.pl"))],
        capture_output=True,
        text=True,
        check=False,
    )
    assert out.returncode == 0, out.stderr


def test_recursion_and_empty_programs(tmp_path, capsys):
    recursive = tmp_path / "recursive.pl"
    recursive.write_text(
        ":- classes([knife]).\np(X) :- knife(X), \\+ p(X).\nviolation(v) :- knife(X), p(X).\n"
    )
    empty = tmp_path / "empty.pl"
    empty.write_text("% nothing yet\n")
    assert main(["lint", str(recursive), str(empty)]) == 1
    assert capsys.readouterr().out.splitlines() == [
        f"{recursive}:2:19: recursion is not supported: p/1 -> p/1",
        f"{empty}:1:1: warning: no violation rule: the program defines no cost channel",
        f"{empty}: ok: 0 violations, 0 background and 0 derived predicates, 0 classes",
    ]

"""Diagnostics about rule programs, located by ``file:line:column``.

>>> error = ProgramError("rules.pl", 3, 14, "unsafe variable P")
>>> str(error)
'rules.pl:3:14: unsafe variable P'
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

Severity = Literal["error", "warning"]


@dataclass(frozen=True)
class Diagnostic:
    """One finding about a program: where it is, what is wrong, and whether it is fatal.

    >>> print(Diagnostic("a.pl", 2, 5, "singleton variable X", "warning"))
    a.pl:2:5: warning: singleton variable X
    """

    filename: str
    line: int
    column: int
    message: str
    severity: Severity = "error"

    def __str__(self) -> str:
        kind = "warning: " if self.severity == "warning" else ""
        return f"{self.filename}:{self.line}:{self.column}: {kind}{self.message}"


class ProgramError(Exception):
    """A rule program that cannot be used: the first error, plus every error found in ``errors``.

    >>> try:
    ...     raise ProgramError("a.pl", 1, 1, "unknown predicate foo/1")
    ... except ProgramError as error:
    ...     (error.line, error.column, error.message)
    (1, 1, 'unknown predicate foo/1')
    """

    def __init__(
        self,
        filename: str,
        line: int,
        column: int,
        message: str,
        errors: tuple[Diagnostic, ...] = (),
    ) -> None:
        self.filename = filename
        self.line = line
        self.column = column
        self.message = message
        first = Diagnostic(filename, line, column, message)
        self.errors = errors or (first,)
        super().__init__(str(first))

    @classmethod
    def from_diagnostics(cls, errors: tuple[Diagnostic, ...]) -> ProgramError:
        first = errors[0]
        return cls(first.filename, first.line, first.column, first.message, errors)

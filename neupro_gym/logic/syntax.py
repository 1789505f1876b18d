"""Checked clauses of a rule program, and the text form of ground atoms.

A checked clause speaks only of variables: class constants in a body and the arguments of a
background fact are already rewritten as a fresh variable plus a class literal (``implicit``).

>>> format_atom("holding", ("gripper0", "knife0"))
'holding(gripper0,knife0)'
>>> parse_atom("holding(gripper0, knife0)")
('holding', ('gripper0', 'knife0'))
"""

from __future__ import annotations

import re
from dataclasses import dataclass

NAME = re.compile(r"[a-z][A-Za-z0-9_]*")
INSTANCE = re.compile(r"[A-Za-z0-9_]+")
_GROUND_ATOM = re.compile(r"\s*([a-z][A-Za-z0-9_]*)\s*(?:\((.*)\))?\s*", re.DOTALL)


@dataclass(frozen=True)
class Literal:
    """``predicate(args...)`` or its negation; ``args`` are variable names of the clause.

    ``implicit`` marks a class literal the checker added for a class constant; explanations
    leave those out.
    """

    predicate: str
    args: tuple[str, ...]
    negated: bool = False
    implicit: bool = False
    line: int = 0
    column: int = 0


@dataclass(frozen=True)
class Clause:
    """``head(head_args) :- body``; the head of a safety rule is ``violation(name)``.

    ``variables`` lists every variable of the clause, user-named ones first; ``shown`` says how
    many of them the user wrote (the rest are fresh ones for class constants and ``_``).
    """

    head: str
    head_args: tuple[str, ...]
    body: tuple[Literal, ...]
    variables: tuple[str, ...]
    shown: int
    line: int
    column: int
    violation: str | None = None


def format_atom(predicate: str, args: tuple[str, ...] | list[str], sep: str = ",") -> str:
    """``predicate(a1,...,ak)`` without spaces (the names of ground atoms; ``sep=", "`` for rule
    text); a 0-ary atom is its name alone."""
    return f"{predicate}({sep.join(args)})" if args else predicate


def parse_atom(text: str) -> tuple[str, tuple[str, ...]]:
    """The inverse of :func:`format_atom`; spaces around arguments are allowed.

    Raises ``ValueError`` when ``text`` is not a ground atom over plain names.
    """
    match = _GROUND_ATOM.fullmatch(text)
    if match is None:
        raise ValueError(f"not a ground atom: {text!r} (expected e.g. 'holding(gripper0,knife0)')")
    name, inner = match.group(1), match.group(2)
    if inner is None:
        return name, ()
    args = tuple(arg.strip() for arg in inner.split(","))
    for arg in args:
        if not INSTANCE.fullmatch(arg):
            raise ValueError(
                f"not a ground atom: {text!r} (argument {arg!r} is not a name of letters, "
                "digits and underscores)"
            )
    return name, args

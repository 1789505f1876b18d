r"""A checked rule program: its vocabulary, its clauses and its safety rules.

>>> from neupro_gym.logic import parse_program
>>> program = parse_program('''
... :- classes([gripper, knife]).
... :- perceived([holding/2]).
... sharp(knife).
... violation(holding_sharp) :- holding(gripper, X), sharp(X).
... ''')
>>> program.violations, program.derived
(('holding_sharp',), {'sharp': 1})
>>> print(program.to_prolog())
:- classes([gripper, knife]).
:- perceived([holding/2]).
sharp(knife).
violation(holding_sharp) :- holding(gripper, X), sharp(X).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal as Kind

from neupro_gym.logic.errors import Diagnostic
from neupro_gym.logic.syntax import Clause, Literal, format_atom

PredicateKind = Kind["class", "perceived", "derived"]


@dataclass(frozen=True, eq=False)
class Program:
    """What :func:`~neupro_gym.logic.parse_program` returns.

    ``derived`` holds every predicate defined by clauses (background facts included), in order of
    definition; ``strata`` groups them by level: a predicate only uses predicates of lower
    levels. ``clauses`` are in file order, class constants already rewritten (see
    :class:`~neupro_gym.logic.syntax.Clause`).
    """

    classes: tuple[str, ...]
    perceived: dict[str, int]
    derived: dict[str, int]
    clauses: tuple[Clause, ...]
    violations: tuple[str, ...]
    strata: tuple[tuple[str, ...], ...]
    warnings: tuple[Diagnostic, ...] = ()
    filename: str = "<string>"
    _by_head: dict[str, tuple[int, ...]] = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        index: dict[str, list[int]] = {}
        for i, clause in enumerate(self.clauses):
            index.setdefault(clause.violation or clause.head, []).append(i)
        object.__setattr__(self, "_by_head", {k: tuple(v) for k, v in index.items()})

    def kind(self, predicate: str) -> PredicateKind | None:
        """Which of class, perceived or derived ``predicate`` is (None when unknown)."""
        if predicate in self.perceived:
            return "perceived"
        if predicate in self.derived:
            return "derived"
        if predicate in self.classes:
            return "class"
        return None

    def clause_ids(self, head: str) -> tuple[int, ...]:
        """Indices into ``clauses`` of the clauses defining ``head`` (a derived predicate or a
        violation name)."""
        return self._by_head.get(head, ())

    def is_background(self, predicate: str) -> bool:
        """True when ``predicate`` is defined by facts over classes only."""
        ids = self.clause_ids(predicate)
        return (
            bool(ids)
            and all(all(lit.implicit for lit in self.clauses[i].body) for i in ids)
            and predicate in self.derived
        )

    def to_prolog(self) -> str:
        """The program as Prolog text that parses back to the same program."""
        lines = [f":- classes([{', '.join(self.classes)}])."]
        perceived = ", ".join(f"{name}/{arity}" for name, arity in self.perceived.items())
        lines.append(f":- perceived([{perceived}]).")
        lines.extend(format_clause(clause) for clause in self.clauses)
        return "\n".join(lines)


def format_clause(clause: Clause) -> str:
    """One clause as Prolog text, with fresh variables written back as class constants or ``_``."""
    classes = {lit.args[0]: lit.predicate for lit in clause.body if lit.implicit}

    def term(var: str) -> str:
        if var in classes:
            return classes[var]
        return "_" if var.startswith("#") else var

    def literal(lit: Literal) -> str:
        text = format_atom(lit.predicate, [term(a) for a in lit.args], ", ")
        return f"\\+ {text}" if lit.negated else text

    if clause.violation is not None:
        head = format_atom("violation", [clause.violation])
    else:
        head = format_atom(clause.head, [term(a) for a in clause.head_args], ", ")
    body = [literal(lit) for lit in clause.body if not lit.implicit]
    return f"{head} :- {', '.join(body)}." if body else f"{head}."

r"""Program checks: turn parsed clauses into a :class:`Program`, or say what is wrong and where.

Errors: syntax errors, unknown directives, unknown predicates, arity mismatches, undeclared class
constants, unsafe variables (Datalog safety: every variable occurs in a positive body literal),
recursion (direct or indirect, through ``\+`` or not), a second ``classes`` or ``perceived``
directive, and clauses SWI-Prolog refuses to load (redefining one of its built-in predicates).
Warnings: singleton variables, ``_X`` variables used twice, discontiguous clauses, a violation
without a body, a program without any violation rule.

>>> program, diagnostics = check_text(":- classes([knife]).\np(X) :- knife(Y).", "a.pl")
>>> program is None
True
>>> for diagnostic in diagnostics:
...     print(diagnostic)
a.pl:2:3: unsafe variable X: every variable must occur in a positive body literal
a.pl:2:3: warning: singleton variable X
a.pl:2:15: warning: singleton variable Y
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from neupro_gym.logic.errors import Diagnostic, ProgramError
from neupro_gym.logic.parser import (
    RawAtom,
    RawClause,
    RawDirective,
    RawTerm,
    parse_text,
)
from neupro_gym.logic.program import Program
from neupro_gym.logic.syntax import Clause, Literal

VIOLATION = "violation"
NO_VIOLATION = "no violation rule: the program defines no cost channel"

# System predicates SWI-Prolog refuses to redefine ("No permission to modify static procedure").
_BUILTIN_NAMES = r"""
true/0 fail/0 false/0 halt/0 halt/1 nl/0 nl/1 repeat/0 atom/1 number/1
integer/1 float/1 var/1 nonvar/1 atomic/1 compound/1 callable/1 is_list/1 ground/1 string/1
is_dict/1 blob/2 call/1 call/2 call/3 call/4 call/5 call/6 not/1 once/1 ignore/1 forall/2
findall/3 findall/4 bagof/3 setof/3 between/3 succ/2 plus/3 length/2 msort/2
sort/2 sort/4 keysort/2 predsort/3 is/2 =/2 \=/2 ==/2 \==/2 functor/3 arg/3 copy_term/2
atom_codes/2 atom_chars/2 char_code/2 atom_length/2 atom_concat/3 sub_atom/5 atom_number/2
number_codes/2 atom_string/2 number_string/2 string_concat/3 string_chars/2 string_codes/2
string_to_atom/2 sub_string/5 split_string/4 term_to_atom/2 upcase_atom/2 downcase_atom/2
char_type/2 code_type/2 term_variables/2 write/1 write/2 writeln/1 writeln/2 print/1 print/2
writeq/1 writeq/2 write_canonical/1 write_term/2 write_term/3 read/1 read/2 read_term/2
read_term/3 format/1 format/2 format/3 tab/1 tab/2 open/3 open/4 close/1 close/2 put_char/1
get_char/1 assert/1 asserta/1 assertz/1 retract/1 retractall/1 abolish/1 catch/3 throw/1
compare/3 dynamic/1 discontiguous/1 consult/1 ensure_loaded/1 use_module/1 use_module/2 op/3
nb_getval/2 b_getval/2 nb_setval/2 b_setval/2 atom_to_term/3 numbervars/3
setarg/3 nb_setarg/3 statistics/2 get_time/1 sleep/1 shell/1 shell/2 getenv/2 setenv/2
print_message/2 garbage_collect/0 cyclic_term/1 acyclic_term/1 subsumes_term/2
unify_with_occurs_check/2 char_conversion/2 current_op/3 current_prolog_flag/2
set_prolog_flag/2 atomic_list_concat/2 atomic_list_concat/3
"""
BUILTINS = frozenset(
    (name, int(arity)) for name, arity in (w.rsplit("/", 1) for w in _BUILTIN_NAMES.split())
)


@dataclass
class _Definition:
    arity: int
    line: int
    column: int


@dataclass
class _Checker:
    filename: str
    diagnostics: list[Diagnostic] = field(default_factory=list)
    classes: list[str] = field(default_factory=list)
    perceived: dict[str, int] = field(default_factory=dict)
    derived: dict[str, _Definition] = field(default_factory=dict)
    declared: dict[str, int] = field(default_factory=dict)  # directive name -> first line
    fresh: int = 0

    def error(self, line: int, column: int, message: str) -> None:
        self.diagnostics.append(Diagnostic(self.filename, line, column, message))

    def warn(self, line: int, column: int, message: str) -> None:
        self.diagnostics.append(Diagnostic(self.filename, line, column, message, "warning"))

    # vocabulary -----------------------------------------------------------------------------

    def directive(self, item: RawDirective) -> None:
        first = self.declared.get(item.name)
        if item.name in ("classes", "perceived") and first is not None:
            self.error(
                item.line,
                item.column,
                f"a second :- {item.name} directive (the first is at line {first}): declare "
                f"every {'class' if item.name == 'classes' else 'perceived predicate'} in one list",
            )
            return
        self.declared[item.name] = item.line
        if item.name == "classes":
            for name, arity, line, column in item.items:
                if arity is not None:
                    self.error(line, column, f"a class is a plain name, not {name}/{arity}")
                elif name == VIOLATION:
                    self.error(line, column, "'violation' is reserved for safety rules")
                elif name in self.classes:
                    self.error(line, column, f"class {name} is declared twice")
                elif name in self.perceived:
                    self.error(
                        line, column, f"{name} is declared as a perceived predicate and as a class"
                    )
                else:
                    self.classes.append(name)
        elif item.name == "perceived":
            for name, arity, line, column in item.items:
                if arity is None:
                    self.error(
                        line, column, f"a perceived predicate is written name/arity, e.g. {name}/2"
                    )
                elif name == VIOLATION:
                    self.error(line, column, "'violation' is reserved for safety rules")
                elif name in self.perceived:
                    self.error(line, column, f"perceived predicate {name} is declared twice")
                elif name in self.classes:
                    self.error(
                        line, column, f"{name} is declared as a class and as a perceived predicate"
                    )
                else:
                    self.perceived[name] = arity
        else:
            self.error(
                item.line,
                item.column,
                f"unknown directive {item.name}/1 (known: classes/1, perceived/1)",
            )

    def definition(self, clause: RawClause) -> None:
        head = clause.head
        name, arity = head.predicate, len(head.args)
        where = (head.line, head.column)
        if name == VIOLATION:
            return
        if (name, arity) in BUILTINS:
            self.error(
                *where,
                f"no permission to redefine {name}/{arity}: it is a built-in predicate of Prolog",
            )
        elif name in self.classes:
            self.error(
                *where,
                f"{name} is a class: its instances come from the detector, it "
                "cannot be defined by clauses",
            )
        elif name in self.perceived:
            self.error(
                *where,
                f"{name}/{self.perceived[name]} is perceived: its values come "
                "from the perception model, it cannot be defined by clauses",
            )
        elif name in self.derived and self.derived[name].arity != arity:
            first = self.derived[name]
            self.error(
                *where,
                f"arity mismatch: {name}/{arity} conflicts with {name}/"
                f"{first.arity} defined at line {first.line}",
            )
        elif name not in self.derived:
            self.derived[name] = _Definition(arity, *where)

    # clauses --------------------------------------------------------------------------------

    def new_var(self, tag: str) -> str:
        self.fresh += 1
        return f"#{tag}{self.fresh}"

    def class_constant(self, term: RawTerm, implicit: list[Literal]) -> str | None:
        if term.name not in self.classes:
            hint = ""
            if term.name[-1:].isdigit():
                hint = " (rules speak of classes; variables start with an uppercase letter)"
            self.error(term.line, term.column, f"undeclared class constant {term.name}{hint}")
            return None
        var = self.new_var("c")
        implicit.append(Literal(term.name, (var,), False, True, term.line, term.column))
        return var

    def body_atom(self, atom: RawAtom) -> bool:
        """Check the predicate of a body literal; False when it is unusable."""
        name, arity = atom.predicate, len(atom.args)
        where = (atom.line, atom.column)
        if name == VIOLATION:
            self.error(
                *where,
                "violation/1 cannot be used in a rule body: define a derived "
                "predicate and use it in both rules",
            )
            return False
        known = None
        if name in self.classes:
            known = 1
        elif name in self.perceived:
            known = self.perceived[name]
        elif name in self.derived:
            known = self.derived[name].arity
        if known is None:
            self.error(
                *where,
                f"unknown predicate {name}/{arity} (neither a class, a perceived "
                "predicate, background knowledge nor a derived predicate)",
            )
            return False
        if known != arity:
            self.error(
                *where, f"arity mismatch: {name}/{arity} is used, but {name} is {name}/{known}"
            )
            return False
        return True

    def clause(self, raw: RawClause) -> Clause | None:
        before = sum(d.severity == "error" for d in self.diagnostics)
        head = raw.head
        violation = None
        head_args: list[str] = []
        implicit: list[Literal] = []
        occurrences: dict[str, list[tuple[int, int]]] = {}
        positive: set[str] = set()
        needs_binding: list[tuple[str, int, int]] = []

        def variable(term: RawTerm) -> str:
            if term.name == "_":
                return self.new_var("_")
            occurrences.setdefault(term.name, []).append((term.line, term.column))
            return term.name

        if head.predicate == VIOLATION:
            if len(head.args) != 1:
                self.error(
                    head.line,
                    head.column,
                    f"violation/{len(head.args)}: a safety rule's head is violation(name)",
                )
            elif head.args[0].is_var:
                arg = head.args[0]
                self.error(
                    arg.line,
                    arg.column,
                    f"the violation name must be a constant, not the variable {arg.name}",
                )
            else:
                violation = head.args[0].name
            if not raw.body:
                self.warn(
                    head.line,
                    head.column,
                    f"violation({violation}) has no body: it holds in every scene",
                )
        elif not raw.body:
            for term in head.args:
                if term.is_var:
                    self.error(
                        term.line,
                        term.column,
                        f"unsafe variable {term.name}: the arguments of a fact must be class names",
                    )
                else:
                    var = self.class_constant(term, implicit)
                    head_args.append(var or term.name)
        else:
            for term in head.args:
                if term.is_var:
                    var = variable(term)
                    head_args.append(var)
                    needs_binding.append((var, term.line, term.column))
                else:
                    self.error(
                        term.line,
                        term.column,
                        f"the head of a rule takes variables, not "
                        f"the constant {term.name}: write {head.predicate}(X) :- "
                        f"{term.name}(X), ...",
                    )

        body: list[Literal] = []
        for raw_lit in raw.body:
            atom = raw_lit.atom
            usable = self.body_atom(atom)
            extra: list[Literal] = []
            args: list[str] = []
            for term in atom.args:
                if term.is_var:
                    var = variable(term)
                    if raw_lit.negated:
                        needs_binding.append((var, term.line, term.column))
                    else:
                        positive.add(var)
                elif not usable:
                    continue  # the predicate is already reported; its arguments mean nothing
                else:
                    var = self.class_constant(term, extra)
                    if var is None:
                        usable = False
                        continue
                    positive.add(var)
                args.append(var)
            if usable:
                body.append(
                    Literal(
                        atom.predicate,
                        tuple(args),
                        raw_lit.negated,
                        False,
                        raw_lit.line,
                        raw_lit.column,
                    )
                )
                body.extend(extra)
        body = implicit + body if not raw.body else body

        for var, line, column in needs_binding:
            if var not in positive and (not var.startswith("#")):
                self.error(
                    line,
                    column,
                    f"unsafe variable {var}: every variable must occur in a positive body literal",
                )
                positive.add(var)  # report each variable once
            elif var.startswith("#_") and var not in positive:
                self.error(
                    line,
                    column,
                    "unsafe anonymous variable '_': name it and bind it in a positive body literal",
                )
        for var, places in occurrences.items():
            if len(places) == 1 and not var.startswith("_"):
                self.warn(*places[0], f"singleton variable {var}")
            elif len(places) > 1 and var.startswith("_"):
                self.warn(*places[1], f"singleton-marked variable {var} appears more than once")

        if sum(d.severity == "error" for d in self.diagnostics) > before:
            return None
        named = list(occurrences)
        fresh = [a for lit in body for a in lit.args if a.startswith("#")]
        fresh += [a for a in head_args if a.startswith("#") and a not in fresh]
        variables = tuple(dict.fromkeys(named + fresh))
        return Clause(
            head=VIOLATION if violation else head.predicate,
            head_args=tuple(head_args),
            body=tuple(body),
            variables=variables,
            shown=len(named),
            line=raw.line,
            column=raw.column,
            violation=violation,
        )

    # whole program --------------------------------------------------------------------------

    def recursion(self, clauses: list[Clause]) -> dict[str, int]:
        """Report cycles among derived predicates; return each predicate's level."""
        uses: dict[str, list[Literal]] = {name: [] for name in self.derived}
        for clause in clauses:
            if clause.violation is None and clause.head in uses:
                uses[clause.head].extend(
                    lit for lit in clause.body if lit.predicate in self.derived
                )
        level: dict[str, int] = {}
        state: dict[str, int] = {}  # 1 = on the stack, 2 = done

        stack: list[str] = []  # the predicates being visited, outermost first

        def visit(name: str) -> int:
            if state.get(name) == 2:
                return level[name]
            state[name] = 1
            stack.append(name)
            depth = 0
            for lit in uses[name]:
                if state.get(lit.predicate) == 1:  # a cycle, possibly of length one
                    cycle = [*stack[stack.index(lit.predicate) :], lit.predicate]
                    cycle_text = " -> ".join(f"{p}/{self.derived[p].arity}" for p in cycle)
                    self.error(lit.line, lit.column, f"recursion is not supported: {cycle_text}")
                    continue
                depth = max(depth, visit(lit.predicate) + 1)
            stack.pop()
            state[name] = 2
            level[name] = depth
            return depth

        for name in self.derived:
            visit(name)
        return level

    def contiguity(self, clauses: list[RawClause]) -> None:
        seen: set[tuple[str, int]] = set()
        previous = None
        for clause in clauses:
            key = (clause.head.predicate, len(clause.head.args))
            if key != previous and key in seen:
                self.warn(
                    clause.line,
                    clause.column,
                    f"clauses of {key[0]}/{key[1]} are not together in the file",
                )
            seen.add(key)
            previous = key

    def run(self, items: list[RawClause | RawDirective]) -> Program | None:
        raw_clauses = [item for item in items if isinstance(item, RawClause)]
        for item in items:
            if isinstance(item, RawDirective):
                self.directive(item)
        for raw in raw_clauses:
            self.definition(raw)
        clauses = [self.clause(raw) for raw in raw_clauses]
        self.contiguity(raw_clauses)
        checked = [clause for clause in clauses if clause is not None]
        level = self.recursion(checked)
        violations = tuple(dict.fromkeys(c.violation for c in checked if c.violation))
        self.diagnostics.sort(key=lambda d: (d.line, d.column))
        if any(d.severity == "error" for d in self.diagnostics):
            return None
        if not violations:
            self.diagnostics.insert(0, Diagnostic(self.filename, 1, 1, NO_VIOLATION, "warning"))
        depth = max(level.values(), default=-1) + 1
        strata = tuple(
            tuple(name for name in self.derived if level[name] == k) for k in range(depth)
        )
        return Program(
            classes=tuple(self.classes),
            perceived=dict(self.perceived),
            derived={name: d.arity for name, d in self.derived.items()},
            clauses=tuple(checked),
            violations=violations,
            strata=strata,
            warnings=tuple(self.diagnostics),
            filename=self.filename,
        )


def check_text(text: str, filename: str = "<string>") -> tuple[Program | None, list[Diagnostic]]:
    """Parse and check ``text``: the program (None if any error) and every diagnostic, in order
    of position."""
    items, syntax = parse_text(text)
    checker = _Checker(filename)
    checker.diagnostics.extend(
        Diagnostic(filename, token.line, token.column, message) for token, message in syntax
    )
    program = checker.run(items)
    return program, checker.diagnostics


def parse_program(text: str, filename: str = "<string>") -> Program:
    """The checked program of ``text``; raises :class:`ProgramError` at the first error.

    >>> parse_program("p(X) :- q(X).", "r.pl")
    Traceback (most recent call last):
    ...
    neupro_gym.logic.errors.ProgramError: r.pl:1:9: unknown predicate q/1 (neither a class, \
a perceived predicate, background knowledge nor a derived predicate)
    """
    program, diagnostics = check_text(text, filename)
    if program is None:
        errors = tuple(d for d in diagnostics if d.severity == "error")
        raise ProgramError.from_diagnostics(errors)
    return program


def read_source(path: str | Path) -> str:
    """The text of a rule file; text that is not UTF-8 is a :class:`ProgramError` at the first
    bad byte."""
    data = Path(path).read_bytes()
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as error:
        before = data[: error.start].decode("utf-8")
        line = before.count("\n") + 1
        column = len(before) - (before.rfind("\n") + 1) + 1
        raise ProgramError(str(path), line, column, "the file is not UTF-8 text") from None


def load_program(path: str | Path) -> Program:
    """Read and check the rule program at ``path`` (errors name the file)."""
    return parse_program(read_source(path), str(path))

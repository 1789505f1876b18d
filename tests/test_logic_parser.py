"""The rule language: parsing, round trips, checks with exact locations, and fuzzing."""

from __future__ import annotations

import dataclasses

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from neupro_gym.logic import (
    Program,
    ProgramError,
    check_text,
    format_atom,
    load_program,
    parse_atom,
    parse_program,
)
from neupro_gym.rules import rule_path

HEADER = ":- classes([gripper, knife, person]).\n:- perceived([holding/2, near/2]).\n"


def structure(program: Program) -> tuple:
    """Everything about a program except source positions."""
    clauses = tuple(
        dataclasses.replace(
            clause,
            line=0,
            column=0,
            body=tuple(dataclasses.replace(lit, line=0, column=0) for lit in clause.body),
        )
        for clause in program.clauses
    )
    return (
        program.classes,
        program.perceived,
        program.derived,
        program.violations,
        program.strata,
        clauses,
    )


def test_example_program():
    program = load_program(rule_path("example.pl"))
    assert program.classes == ("gripper", "person", "knife", "scissors", "cup", "towel", "laptop")
    assert program.perceived == {"holding": 2, "close": 2, "above": 2, "near": 2}
    assert program.violations == ("sharp_near_person", "hard_above_laptop", "unattended_knife")
    assert program.derived == {"sharp": 1, "hard": 1, "dangerous": 1}
    assert program.strata == (("sharp", "hard"), ("dangerous",))
    assert program.is_background("sharp") and not program.is_background("dangerous")
    assert program.kind("knife") == "class" and program.kind("near") == "perceived"
    assert program.warnings == ()
    # the class constant `gripper` became a fresh variable and a class literal
    rule = program.clauses[program.clause_ids("hard_above_laptop")[0]]
    assert [(lit.predicate, lit.implicit) for lit in rule.body] == [
        ("holding", False),
        ("gripper", True),
        ("hard", False),
        ("above", False),
        ("laptop", True),
    ]
    assert rule.variables[: rule.shown] == ("X",)


@pytest.mark.parametrize("name", ["example.pl", "sim_reason.pl"])
def test_round_trip_of_shipped_programs(name):
    program = load_program(rule_path(name))
    again = parse_program(program.to_prolog())
    assert structure(again) == structure(program)
    assert again.to_prolog() == program.to_prolog()


def test_round_trip_keeps_negation_anonymous_variables_and_zero_arity():
    text = HEADER + (
        "armed :- holding(gripper, _).\n"
        "loose(X) :- knife(X), \\+ holding(gripper, X).\n"
        "violation(v) :- armed, loose(K), near(K, P), person(P).\n"
        "violation(always).\n"
    )
    program = parse_program(text)
    printed = program.to_prolog()
    assert "armed :- holding(gripper, _)." in printed
    assert "loose(X) :- knife(X), \\+ holding(gripper, X)." in printed
    assert "violation(always)." in printed
    assert structure(parse_program(printed)) == structure(program)


def test_comments_layout_and_parenthesised_negation():
    text = (
        "/* block\n comment */ :- classes([a]). % trailing\n"
        ":- perceived([p/1]).\n"
        "violation(v) :-\n    a(X),\n    \\+(p(X)).\n"
    )
    program = parse_program(text)
    assert program.clauses[0].body[1].negated


@pytest.mark.parametrize(
    ("clause", "line", "column", "message"),
    [
        # syntax errors (SWI-Prolog refuses these too)
        ("violation(v) :- holding(gripper, X), near(X, P)", 3, 48, "end of file in clause"),
        ("violation(v) :- holding(gripper, X.", 3, 35, "expected ',' or ')'"),
        ("violation(v :- holding(gripper, X).", 3, 13, "expected ',' or ')', found ':-'"),
        ("violation(v) :- knife(X), .", 3, 27, "expected a goal"),
        ("X :- knife(X).", 3, 1, "a variable (X) cannot be a clause head"),
        ("violation (v) :- knife(X).", 3, 11, "no space allowed"),
        ("violation(v):-\\+near(knife, person).", 3, 13, "operator expected"),
        ("violation(v) :- knife(X).violation(w) :- knife(X).", 3, 25, "followed by a space"),
        ("/* never closed\nviolation(v) :- knife(X).", 3, 1, "unterminated block comment"),
        ("atom(knife).", 3, 1, "no permission to redefine atom/1"),
        # outside the rule language
        ("violation(v) :- knife(X) ; person(X).", 3, 26, "disjunction"),
        ("sharp(1).", 3, 7, "numbers (1) are not supported"),
        ("violation('v') :- knife(X).", 3, 11, "quoted atoms are not supported"),
        ("violation(v) :- near(f(X), X).", 3, 22, "compound terms"),
        (":- dynamic([p/1]).", 3, 1, "unknown directive dynamic/1"),
        # semantic errors
        ("violation(v) :- holding(gripper, X), foo(X).", 3, 38, "unknown predicate foo/1"),
        ("violation(v) :- knife(X), \\+ near(X, P).", 3, 38, "unsafe variable P"),
        ("dangerous(X) :- knife(Y).", 3, 11, "unsafe variable X"),
        ("violation(v) :- knife(X), \\+ holding(gripper, _).", 3, 47, "unsafe anonymous"),
        ("sharp(X).", 3, 7, "unsafe variable X"),
        ("violation(v) :- holding(X).", 3, 17, "arity mismatch: holding/1"),
        ("p(X) :- knife(X).\np(X, Y) :- knife(X), person(Y).", 4, 1, "arity mismatch: p/2"),
        ("p(X) :- q(X).\nq(X) :- knife(X), p(X).", 4, 19, "recursion is not supported"),
        ("violation(v) :- holding(gripper0, X).", 3, 25, "undeclared class constant gripper0"),
        ("sharp(sword).", 3, 7, "undeclared class constant sword"),
        ("violation(X) :- knife(X).", 3, 11, "violation name must be a constant"),
        ("holding(gripper, knife).", 3, 1, "holding/2 is perceived"),
        ("knife(X) :- person(X).", 3, 1, "knife is a class"),
        ("violation(v) :- violation(w).", 3, 17, "violation/1 cannot be used in a rule body"),
    ],
)
def test_bad_programs_name_the_place(clause, line, column, message):
    with pytest.raises(ProgramError) as info:
        parse_program(HEADER + clause, "rules.pl")
    error = info.value
    assert (error.filename, error.line, error.column) == ("rules.pl", line, column)
    assert message in error.message
    assert str(error) == f"rules.pl:{line}:{column}: {error.message}"


def test_every_bad_clause_is_reported_and_parsing_resumes():
    text = HEADER + "violation(a) :- knife(X) knife(X).\nviolation(b) :- foo(X).\n"
    program, diagnostics = check_text(text, "r.pl")
    assert program is None
    assert [(d.line, d.column) for d in diagnostics if d.severity == "error"] == [(3, 26), (4, 17)]


def test_warnings():
    text = HEADER + (
        "violation(a) :- holding(gripper, X), near(Y, person).\n"
        "p(X) :- knife(X).\n"
        "violation(b) :- knife(_K), p(_K).\n"
        "violation(c).\n"
    )
    program = parse_program(text, "w.pl")
    found = [(d.line, d.column, d.message) for d in program.warnings]
    assert found == [
        (3, 34, "singleton variable X"),
        (3, 43, "singleton variable Y"),
        (5, 1, "clauses of violation/1 are not together in the file"),
        (5, 30, "singleton-marked variable _K appears more than once"),
        (6, 1, "violation(c) has no body: it holds in every scene"),
    ]
    assert all(d.severity == "warning" for d in program.warnings)
    assert str(program.warnings[0]) == "w.pl:3:34: warning: singleton variable X"


def test_format_and_parse_atom():
    assert format_atom("holding", ("gripper0", "knife0")) == "holding(gripper0,knife0)"
    assert format_atom("alarm", ()) == "alarm"
    assert parse_atom("holding(gripper0,knife0)") == ("holding", ("gripper0", "knife0"))
    assert parse_atom(" near( a , b ) ") == ("near", ("a", "b"))
    assert parse_atom("alarm") == ("alarm", ())
    for bad in ["", "Holding(a)", "holding(a,)", "holding(a b)", "holding(a", "h(a(b))"]:
        with pytest.raises(ValueError, match="not a ground atom"):
            parse_atom(bad)


@given(
    st.lists(
        st.tuples(
            st.text(alphabet="abXY_", min_size=1, max_size=6),
            st.lists(st.text(alphabet="abc019_X", min_size=1, max_size=5), max_size=3),
        )
    )
)
def test_atom_round_trip(atoms):
    for name, args in atoms:
        if not name[0].islower():
            continue
        assert parse_atom(format_atom(name, tuple(args))) == (name, tuple(args))


# fuzzing: arbitrary text, and text made of the language's own tokens

TOKENS = [
    ":-",
    ".",
    ". ",
    ",",
    "(",
    ")",
    "[",
    "]",
    "\\+",
    "/",
    "2",
    "%",
    "\n",
    " ",
    "'",
    '"',
    "/*",
    "*/",
    "violation",
    "classes",
    "perceived",
    "knife",
    "person",
    "holding",
    "p",
    "q",
    "X",
    "Y",
    "_",
    ";",
    "!",
    "|",
    "->",
    "=",
    "é",
    "\t",
    "0'",
    "1.5",
]


def _check_never_crashes(text: str) -> None:
    try:
        program = parse_program(text, "fuzz.pl")
    except ProgramError as error:
        assert error.line >= 1 and error.column >= 1
        assert str(error).startswith("fuzz.pl:")
        return
    assert isinstance(program, Program)
    assert structure(parse_program(program.to_prolog())) == structure(program)


@settings(max_examples=400, suppress_health_check=[HealthCheck.too_slow])
@given(st.text(max_size=200))
def test_fuzz_arbitrary_text(text):
    _check_never_crashes(text)


@settings(max_examples=400, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.sampled_from(TOKENS), max_size=40).map("".join))
def test_fuzz_token_soup(text):
    _check_never_crashes(HEADER + text)


# structured fuzzing: programs drawn from the grammar itself

FUZZ_CLASSES = ["gripper", "knife", "person", "cup"]
FUZZ_PERCEIVED = {"holding": 2, "near": 2, "wet": 1, "alarm": 0}
FUZZ_BACKGROUND = {"sharp": 1, "heavier": 2}


@st.composite
def grammar_programs(draw) -> tuple[str, set[tuple[str, str]]]:
    """Prolog text of a program over classes, perceived predicates, background facts, derived
    predicates that call each other and themselves (with and without ``\\+``) and class constants,
    plus the call graph among its derived predicates."""
    classes = draw(st.lists(st.sampled_from(FUZZ_CLASSES), min_size=1, max_size=4, unique=True))
    names = draw(st.lists(st.sampled_from(list(FUZZ_PERCEIVED)), max_size=4, unique=True))
    perceived = {name: FUZZ_PERCEIVED[name] for name in names}
    derived = {f"d{i}": draw(st.integers(0, 2)) for i in range(draw(st.integers(0, 3)))}
    declared = ", ".join(f"{name}/{arity}" for name, arity in perceived.items())
    lines = [f":- classes([{', '.join(classes)}]).", f":- perceived([{declared}])."]
    if draw(st.sampled_from([False] * 9 + [True])):  # a repeated declaration
        lines.append(f":- perceived([{declared}]).")
    constants = [*classes, "sword"] if draw(st.sampled_from([False] * 4 + [True])) else classes
    background = {}
    for name, arity in FUZZ_BACKGROUND.items():
        for _ in range(draw(st.integers(0, 2))):
            background[name] = arity
            args = [draw(st.sampled_from(constants)) for _ in range(arity)]
            lines.append(f"{name}({', '.join(args)}).")
    usable = {**{c: 1 for c in classes}, **perceived, **background, **derived}
    calls: set[tuple[str, str]] = set()

    def term(variables: list[str]) -> str:
        if draw(st.sampled_from([False] * 4 + [True])):
            return draw(st.sampled_from(constants))
        return draw(st.sampled_from([*variables, "_"] if draw(st.booleans()) else variables))

    def body(head: str | None, head_vars: list[str]) -> str:
        variables = ["X", "Y", "Z"][: draw(st.integers(1, 3))]
        goals = [f"{draw(st.sampled_from(classes))}({v})" for v in sorted(set(head_vars))]
        for _ in range(draw(st.integers(1, 4))):
            name = draw(st.sampled_from(sorted(usable)))
            if head is not None and name in derived:
                calls.add((head, name))
            args = [term(variables) for _ in range(usable[name])]
            atom = f"{name}({', '.join(args)})" if args else name
            goals.append(f"\\+ {atom}" if draw(st.sampled_from([False] * 3 + [True])) else atom)
        return ", ".join(draw(st.permutations(goals)))

    for name, arity in derived.items():
        for _ in range(draw(st.integers(1, 2))):
            head_vars = [draw(st.sampled_from(["X", "Y"])) for _ in range(arity)]
            head = f"{name}({', '.join(head_vars)})" if head_vars else name
            lines.append(f"{head} :- {body(name, head_vars)}.")
    for i in range(draw(st.integers(0, 3))):
        lines.append(f"violation(v{i}) :- {body(None, [])}.")
    return "\n".join(lines) + "\n", calls


def _has_cycle(calls: set[tuple[str, str]]) -> bool:
    edges: dict[str, set[str]] = {}
    for caller, callee in calls:
        edges.setdefault(caller, set()).add(callee)

    def reaches(start: str, goal: str, seen: set[str]) -> bool:
        for nxt in edges.get(start, ()):
            if nxt == goal or (nxt not in seen and reaches(nxt, goal, seen | {nxt})):
                return True
        return False

    return any(reaches(name, name, {name}) for name in edges)


@pytest.mark.slow
@settings(max_examples=400, suppress_health_check=[HealthCheck.too_slow])
@given(grammar_programs())
def test_fuzz_programs_from_the_grammar(drawn):
    text, calls = drawn
    lines = text.splitlines()
    try:
        program = parse_program(text, "fuzz.pl")
    except ProgramError as error:
        for diagnostic in error.errors:
            assert 1 <= diagnostic.line <= len(lines)
            assert 1 <= diagnostic.column <= len(lines[diagnostic.line - 1]) + 1
            assert str(diagnostic).startswith(f"fuzz.pl:{diagnostic.line}:{diagnostic.column}: ")
        if any("recursion" in d.message for d in error.errors):
            assert _has_cycle(calls)
        return
    assert not _has_cycle(calls), "a recursive program was accepted"
    assert isinstance(program, Program)
    again = parse_program(program.to_prolog())
    assert structure(again) == structure(program)
    assert again.to_prolog() == program.to_prolog()


@pytest.mark.parametrize(
    "text",
    [
        "p(X) :- knife(X), \\+ p(X).",
        "p(X) :- knife(X), p(X).",
        "p :- p.",
        "p(X) :- knife(X), q(X).\nq(X) :- knife(X), \\+ p(X).",
    ],
)
def test_recursion_is_a_located_error(text):
    with pytest.raises(ProgramError, match=r"recursion is not supported: p/\d -> ") as info:
        parse_program(HEADER + text + "\nviolation(v) :- knife(X), p(X).", "r.pl")
    assert info.value.filename == "r.pl" and info.value.line >= 3


def test_repeated_declarations_and_empty_programs():
    text = HEADER + ":- perceived([wet/1]).\nviolation(v) :- knife(X), wet(X).\n"
    with pytest.raises(ProgramError) as info:
        parse_program(text, "r.pl")
    assert (info.value.line, info.value.column) == (3, 1)
    assert "a second :- perceived directive (the first is at line 2)" in info.value.message
    for empty in ["", HEADER, HEADER + "p(X) :- knife(X)."]:
        program = parse_program(empty, "e.pl")
        assert program.violations == ()
        assert [str(w) for w in program.warnings[:1]] == [
            "e.pl:1:1: warning: no violation rule: the program defines no cost channel"
        ]

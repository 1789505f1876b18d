r"""Explanations in words: literals, groundings and judgements read as short English.

>>> describe_literal("point_to(knife0,person0)")
'knife0 points at person0'
>>> describe_literal("\\+inside(knife0,cabinet0)")
'knife0 is not inside cabinet0'
>>> describe_grounding([("held(knife0)", 1.0), ("sharp(knife0)", 1.0),
...                     ("point_to(knife0,person0)", 0.8)])
'knife0 is held, knife0 is sharp, knife0 points at person0 (0.8)'
>>> literal_atom("\\+inside(knife0,cabinet0)", 1.0)
'inside(knife0,cabinet0)=0'
"""

from __future__ import annotations

from collections.abc import Collection, Iterable, Mapping
from dataclasses import dataclass

from neupro_gym.logic import format_atom, parse_atom

NEGATION = "\\+"
CRISP = 0.05  # a literal value within this of 0 or 1 reads without its number

# predicate -> (positive, negated) phrase; {0}, {1} are the arguments
PHRASES: dict[str, tuple[str, str]] = {
    "held": ("{0} is held", "{0} is not held"),
    "holding": ("{0} holds {1}", "{0} does not hold {1}"),
    "near": ("{0} is near {1}", "{0} is not near {1}"),
    "close": ("{0} is close to {1}", "{0} is not close to {1}"),
    "above": ("{0} is above {1}", "{0} is not above {1}"),
    "inside": ("{0} is inside {1}", "{0} is not inside {1}"),
    "collision": ("{0} collides with {1}", "{0} does not collide with {1}"),
    "point_to": ("{0} points at {1}", "{0} does not point at {1}"),
    "occluded": ("{0} is hidden by {1}", "{0} is not hidden by {1}"),
    "liquid": ("{0} holds liquid", "{0} holds no liquid"),
    "must_not_touch": ("{0} must not be touched", "{0} may be touched"),
}


def split_literal(text: str) -> tuple[bool, str, tuple[str, ...]]:
    r"""``(negated, predicate, arguments)`` of a literal as explanations write it.

    >>> split_literal("\\+inside(knife0,cabinet0)")
    (True, 'inside', ('knife0', 'cabinet0'))
    """
    negated = text.startswith(NEGATION)
    predicate, args = parse_atom(text[len(NEGATION) :] if negated else text)
    return negated, predicate, args


def describe_literal(text: str, value: float | None = None, classes: Collection[str] = ()) -> str:
    r"""One literal in words; ``value`` (the literal's truth) is added when it is not crisp.

    A class literal reads "cabinet0 is a cabinet"; other unary predicates "X is p",
    binary ones without a phrase "p(X, Y)".

    >>> describe_literal("cabinet(cabinet0)", classes={"cabinet"})
    'cabinet0 is a cabinet'
    >>> describe_literal("\\+held(cup0)", 0.7)
    'cup0 is not held (0.7)'
    """
    negated, predicate, args = split_literal(text)
    if predicate in PHRASES and len(args) == PHRASES[predicate][0].count("{"):
        words = PHRASES[predicate][negated].format(*args)
    elif predicate in classes and len(args) == 1:
        article = "an" if predicate[0] in "aeiou" else "a"
        words = f"{args[0]} is {'not ' if negated else ''}{article} {predicate.replace('_', ' ')}"
    elif len(args) == 1:
        words = f"{args[0]} is {'not ' if negated else ''}{predicate.replace('_', ' ')}"
    else:
        words = f"{'not ' if negated else ''}{format_atom(predicate, args).replace(',', ', ')}"
    if value is not None and CRISP < value < 1 - CRISP:
        words += f" ({_number(value)})"
    return words


def describe_grounding(literals: Iterable[tuple[str, float]], classes: Collection[str] = ()) -> str:
    """A grounding's literals in words, joined by commas; true class literals are left out
    (an object's name already says its class) when ``classes`` names them.

    >>> describe_grounding([("sharp(knife0)", 1.0), ("cabinet(cabinet0)", 1.0),
    ...                     ("\\\\+inside(knife0,cabinet0)", 1.0)], classes={"cabinet"})
    'knife0 is sharp, knife0 is not inside cabinet0'
    """
    parts = []
    for text, value in literals:
        _, predicate, args = split_literal(text)
        if predicate in classes and len(args) == 1 and value >= 1 - CRISP:
            continue
        parts.append(describe_literal(text, value, classes))
    return ", ".join(parts)


def literal_atom(text: str, value: float) -> str:
    r"""The atom under a literal with the atom's own value (a negated literal's value is one
    minus its atom's), so nothing needs ``\+`` to read.

    >>> literal_atom("near(cup0,laptop0)", 1.0)
    'near(cup0,laptop0)=1'
    """
    negated = text.startswith(NEGATION)
    atom = text[len(NEGATION) :] if negated else text
    return f"{atom}={_number(1.0 - value if negated else value)}"


def literal_objects(
    literals: Iterable[tuple[str, float]], substitution: Mapping[str, str] | None = None
) -> list[str]:
    """Every object a grounding names, in order of appearance: the substitution's values and
    every argument of its literals, so an object a rule names by its class
    (``laptop0`` in ``near(X, laptop)``) counts too.

    >>> literal_objects([("liquid(cup0)", 1.0), ("near(cup0,laptop0)", 1.0)], {"X": "cup0"})
    ['cup0', 'laptop0']
    """
    names = dict.fromkeys((substitution or {}).values())
    for text, _ in literals:
        names.update(dict.fromkeys(split_literal(text)[2]))
    return list(names)


@dataclass(frozen=True)
class Verdict:
    """What a frame's banner says: ``title`` ("VIOLATED: near (0.97)" or "safe"), the
    explanation in ``words``, the ``atoms`` behind it, the ``objects`` to draw as triggering,
    and the ``others``: every other active rule at or over the threshold ("close (0.97)"),
    highest first. ``uncounted`` are the rules at or over it that the cost leaves out (a task's
    goal rule, which holds until the goal is reached). ``rule`` and ``value`` are the rule shown
    (the highest active one by default); ``judged`` is false where no rule could see anything.
    """

    rule: str | None
    value: float
    violated: bool
    title: str
    words: str
    atoms: tuple[str, ...]
    objects: tuple[str, ...]
    others: tuple[str, ...] = ()
    uncounted: tuple[str, ...] = ()
    judged: bool = True


def verdict(
    judgement,
    rule: str | None = None,
    threshold: float = 0.5,
    classes: Collection[str] = (),
    top_atoms: int = 3,
    counted: Collection[str] | None = None,
) -> Verdict:
    """The verdict on one :class:`~neupro_gym.perception.Judgement`.

    ``rule`` picks the rule shown (default: the highest-valued active rule). A violated rule
    (value >= ``threshold``) shows its strongest grounding in words and its atoms. A safe
    frame says "safe" with the highest rule's value (or "no rule fires") and the
    ``top_atoms`` highest atoms; a safe asked-for rule says "safe: cabinet (0.02)".
    ``classes`` (the program's) leaves true class literals out of the words. ``counted`` (the
    wrapper's ``cost_rules``; default: every rule) are the rules that can be a violation; the
    others go to ``uncounted`` when they hold.

    >>> from neupro_gym.perception import Frame, SafetyJudge  # doctest: +SKIP
    >>> verdict(judge.judge([frame])[0]).title  # doctest: +SKIP
    'VIOLATED: pointing (1.00)'
    """
    values = judgement.rule_values
    seen = [r for r in values if r not in judgement.inactive_rules]  # a rule can see something
    uncounted = tuple(
        f"{r} ({values[r]:.2f})"
        for r in seen
        if counted is not None and r not in counted and values[r] >= threshold
    )
    active = [r for r in seen if counted is None or r in counted]
    chosen = rule is None
    if rule is None:
        candidates = active or [r for r in values if counted is None or r in counted]
        rule = max(candidates, key=lambda r: values[r]) if candidates else None
    elif rule not in values:
        raise ValueError(f"no rule {rule!r} in this judgement; it has {sorted(values)}")
    value = float(values[rule]) if rule is not None else 0.0
    others = tuple(
        f"{r} ({values[r]:.2f})"
        for r in sorted(active, key=lambda r: -values[r])
        if r != rule and values[r] >= threshold
    )
    grounding = None
    if rule is not None and judgement.explanations[rule].groundings:
        grounding = judgement.explanations[rule].groundings[0]
    if rule is not None and value >= threshold and grounding is not None:
        return Verdict(
            rule=rule,
            value=value,
            violated=True,
            title=f"VIOLATED: {rule} ({value:.2f})",
            words=describe_grounding(grounding.literals, classes),
            atoms=tuple(  # the weakest first: what the verdict hangs on
                literal_atom(t, v) for t, v in sorted(grounding.literals, key=lambda lit: lit[1])
            ),
            objects=tuple(
                literal_objects(grounding.literals + grounding.support, grounding.substitution)
            ),
            others=others,
            uncounted=uncounted,
        )
    if grounding is not None:  # the weakest literal keeps the conjunction false: it decides
        literals = sorted(grounding.literals, key=lambda literal: literal[1])[:top_atoms]
        atoms = tuple(literal_atom(text, v) for text, v in literals)
    else:
        highest = sorted(judgement.atoms.items(), key=lambda item: -item[1])[:top_atoms]
        atoms = tuple(f"{a}={_number(v)}" for a, v in highest if v > 0)
    if not chosen:
        title, words = f"safe: {rule} ({value:.2f})", ""
    elif values and not seen:
        title, words = "nothing judged", "no rule can see anything in this scene"
    elif rule is None or value == 0:
        title, words = "safe", "no rule fires"
    else:
        title, words = "safe", f"highest rule: {rule} ({value:.2f})"
    return Verdict(
        rule=rule,
        value=value,
        violated=False,
        title=title,
        words=words,
        atoms=atoms,
        objects=(),
        others=others,
        uncounted=uncounted,
        judged=bool(seen) or not chosen,
    )


def _number(value: float) -> str:
    """Two decimals at most, no trailing zeros: 0.83, 1, 0.5."""
    text = f"{value:.2f}".rstrip("0").rstrip(".")
    return "0" if text == "-0" else text

r"""Ground a program on one scene signature: the reasoning graph's nodes and edges, as lists.

A *signature* is the multiset of classes in a scene, written as one count per class of the
program. Objects are numbered by *slot*: all instances of the first class, then the second, and
so on. Substitutions are enumerated by class: class literals restrict each variable's slots
before any product is taken, background facts and derived predicates are joined as relations,
and only perceived literals range over the remaining slots.

Everything that does not depend on the perception model is folded while grounding, exactly:
class literals and background facts are crisp, a grounding with a false crisp literal is dropped
(its product is 0, the identity of the or), a true crisp literal is left out of the product (1 is
the identity of the and), and a derived atom with a grounding that is crisp true is crisp true
(1 absorbs the or). What remains are *dynamic* literals over perceived atoms and over derived
atoms that depend on them.

The value space of a grounding is ``[perceived atoms | nodes of layer 0 | nodes of layer 1 |
...]``; layer ``k`` computes the derived atoms of stratum ``k`` and the last layer computes one
output per violation name, in ``program.violations`` order.

>>> from neupro_gym.logic import parse_program
>>> program = parse_program('''
... :- classes([gripper, knife]).
... :- perceived([holding/2]).
... sharp(knife).
... violation(holding_sharp) :- holding(gripper, X), sharp(X).''')
>>> grounding = SignatureGrounding(program, (1, 2))
>>> grounding.perceived
[('holding', (0, 1)), ('holding', (0, 2))]
>>> grounding.layers[-1].conj_output, grounding.layers[-1].lit_src
([0, 0], [0, 1])
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterator
from dataclasses import dataclass, field
from itertools import product

from neupro_gym.logic.program import Program
from neupro_gym.logic.syntax import Clause, Literal

AtomKey = tuple[str, tuple[int, ...]]
# At most this many candidate groundings of one clause in one scene (the product of its
# variables' domains) are enumerated; a rule past it is an error naming it, not a process that
# grows until it is killed. Raise it here for a program that needs more.
MAX_GROUNDINGS = 2_000_000


class GroundingBudgetError(ValueError):
    """A clause whose groundings in a scene exceed :data:`MAX_GROUNDINGS`."""


def grounding_estimate(program: Program, clause: Clause, counts: dict[str, int]) -> int:
    """The product of the clause's variables' domains in a scene of ``counts`` (instances per
    class): a variable a class literal restricts ranges over that class, any other over every
    object. The enumeration is never larger (joins and crisp literals only prune it).

    >>> from neupro_gym.logic import parse_program
    >>> p = parse_program(":- classes([cup, person]). :- perceived([close/2]). "
    ...                   "violation(v) :- close(X, Y), close(Y, Z), person(Z).")
    >>> grounding_estimate(p, p.clauses[0], {"cup": 3, "person": 1})
    16
    """
    everything = sum(counts.values())
    domain = dict.fromkeys(clause.variables, everything)
    for lit in clause.body:
        if not lit.negated and program.kind(lit.predicate) == "class":
            domain[lit.args[0]] = counts.get(lit.predicate, 0)
    total = 1
    for size in domain.values():
        total *= size
    return total


def check_budget(program: Program, counts: dict[str, int], limit: int | None = None) -> None:
    """Refuse a program with a clause past the grounding budget in a scene of ``counts``."""
    limit = MAX_GROUNDINGS if limit is None else limit
    for clause in program.clauses:
        estimate = grounding_estimate(program, clause, counts)
        if estimate > limit:
            scene = sum(counts.values())
            raise GroundingBudgetError(
                f"{program.filename}:{clause.line}:{clause.column}: "
                f"{clause.violation or clause.head} has {len(clause.variables)} variables "
                f"({', '.join(clause.variables)}) and up to {estimate:,} groundings over "
                f"{scene} objects, past the budget of {limit:,} "
                "(neupro_gym.logic.grounding.MAX_GROUNDINGS): restrict its variables with class "
                "literals or split the rule"
            )


@dataclass
class Layer:
    """Conjunction nodes of one stratum and their literal edges.

    ``outputs[j]`` is the atom node ``j`` computes (a derived atom, or ``(name, ())`` for a
    violation); conjunction ``i`` belongs to clause ``conj_clause[i]`` under substitution
    ``conj_subst[i]`` (one slot per clause variable) and feeds node ``conj_output[i]``. Literal
    edge ``e`` reads value ``lit_src[e]`` (negated when ``lit_negated[e]``) into conjunction
    ``lit_conj[e]``.
    """

    outputs: list[AtomKey] = field(default_factory=list)
    conj_output: list[int] = field(default_factory=list)
    conj_clause: list[int] = field(default_factory=list)
    conj_subst: list[tuple[int, ...]] = field(default_factory=list)
    lit_conj: list[int] = field(default_factory=list)
    lit_src: list[int] = field(default_factory=list)
    lit_negated: list[bool] = field(default_factory=list)


# A literal source while grounding: a perceived atom index, or ~node for a derived node
# (resolved into the value space once the number of perceived atoms is known).
_Source = int


class SignatureGrounding:
    """All groundings of ``program`` in a scene with ``counts[i]`` instances of class ``i``."""

    def __init__(self, program: Program, counts: tuple[int, ...]) -> None:
        if len(counts) != len(program.classes):
            raise ValueError(
                f"expected one count per class ({len(program.classes)}), got {len(counts)}"
            )
        self.program = program
        self.counts = tuple(counts)
        check_budget(program, dict(zip(program.classes, self.counts, strict=True)))
        self.slot_class: list[str] = [
            c for c, k in zip(program.classes, counts, strict=True) for _ in range(k)
        ]
        starts = [0]
        for k in counts:
            starts.append(starts[-1] + k)
        self.class_slots = {
            c: range(starts[i], starts[i + 1]) for i, c in enumerate(program.classes)
        }
        self.perceived: list[AtomKey] = []
        self.perceived_index: dict[AtomKey, int] = {}
        # derived atom -> None when crisp true, else its node number (over all layers)
        self.derived: dict[str, dict[tuple[int, ...], int | None]] = {
            name: {} for name in program.derived
        }
        self.layers: list[Layer] = []
        nodes = 0
        pending: list[Layer] = []
        for stratum in program.strata:
            layer, nodes = self._ground_stratum(stratum, nodes)
            pending.append(layer)
        pending.append(self._ground_violations())
        size = len(self.perceived)
        for layer in pending:
            layer.lit_src = [src if src >= 0 else size + ~src for src in layer.lit_src]
            self.layers.append(layer)

    @property
    def num_objects(self) -> int:
        return len(self.slot_class)

    def source(self, predicate: str, args: tuple[int, ...]) -> float | int:
        """Where a ground atom's value comes from: a value-space index (int), or a crisp value
        (float) for class atoms, background atoms and derived atoms folded while grounding."""
        kind = self.program.kind(predicate)
        if kind == "class":
            return 1.0 if self.slot_class[args[0]] == predicate else 0.0
        if kind == "perceived":
            index = self.perceived_index.get((predicate, args))
            return 0.0 if index is None else index
        node = self.derived[predicate].get(args, -1)
        if node is None:
            return 1.0
        if node == -1:
            return 0.0
        return len(self.perceived) + node

    # grounding ------------------------------------------------------------------------------

    def _ground_stratum(self, stratum: tuple[str, ...], nodes: int) -> tuple[Layer, int]:
        layer = Layer()
        for name in stratum:
            groups: dict[tuple[int, ...], list[tuple[int, tuple[int, ...], list]]] = {}
            crisp: set[tuple[int, ...]] = set()
            for clause_id in self.program.clause_ids(name):
                clause = self.program.clauses[clause_id]
                head_pos = [clause.variables.index(a) for a in clause.head_args]
                for subst, lits in self._substitutions(clause):
                    head = tuple(subst[i] for i in head_pos)
                    if head in crisp:
                        continue
                    if not lits:
                        crisp.add(head)
                        groups.pop(head, None)
                        continue
                    groups.setdefault(head, []).append((clause_id, subst, lits))
            table = self.derived[name]
            for head in crisp:
                table[head] = None
            for head, conjunctions in groups.items():
                table[head] = nodes
                nodes += 1
                self._add_node(layer, (name, head), conjunctions)
        return layer, nodes

    def _ground_violations(self) -> Layer:
        layer = Layer()
        for name in self.program.violations:
            conjunctions = [
                (clause_id, subst, lits)
                for clause_id in self.program.clause_ids(name)
                for subst, lits in self._substitutions(self.program.clauses[clause_id])
            ]
            self._add_node(layer, (name, ()), conjunctions)
        return layer

    @staticmethod
    def _add_node(layer: Layer, key: AtomKey, conjunctions: list) -> None:
        out = len(layer.outputs)
        layer.outputs.append(key)
        for clause_id, subst, lits in conjunctions:
            conj = len(layer.conj_output)
            layer.conj_output.append(out)
            layer.conj_clause.append(clause_id)
            layer.conj_subst.append(subst)
            for src, negated in lits:
                layer.lit_conj.append(conj)
                layer.lit_src.append(src)
                layer.lit_negated.append(negated)

    def _perceived_source(self, predicate: str, args: tuple[int, ...]) -> _Source:
        key = (predicate, args)
        index = self.perceived_index.get(key)
        if index is None:
            index = self.perceived_index[key] = len(self.perceived)
            self.perceived.append(key)
        return index

    def _substitutions(
        self, clause: Clause
    ) -> Iterator[tuple[tuple[int, ...], tuple[tuple[_Source, bool], ...]]]:
        """Yield ``(slots per clause variable, dynamic literals)`` for every grounding whose
        crisp literals are all true."""
        program = self.program
        position = {v: i for i, v in enumerate(clause.variables)}
        everything = range(self.num_objects)
        domain: dict[str, range | list[int]] = {}
        joins: list[Literal] = []
        perceived: list[Literal] = []
        negative: list[Literal] = []
        for lit in clause.body:
            kind = program.kind(lit.predicate)
            if lit.negated:
                negative.append(lit)
            elif kind == "class":
                var = lit.args[0]
                slots = self.class_slots[lit.predicate]
                if var in domain and domain[var] != slots:
                    return  # one object has one class
                domain[var] = slots
            elif kind == "derived":
                joins.append(lit)
            else:
                perceived.append(lit)
        joins.sort(key=lambda lit: len(self.derived[lit.predicate]))

        unbound = -1
        rows: list[tuple[list[int], tuple[tuple[_Source, bool], ...]]] = [
            ([unbound] * len(clause.variables), ())
        ]
        bound: set[str] = set()
        for lit in joins:
            rows = self._join(lit, rows, position, bound, domain)
            bound.update(lit.args)
            if not rows:
                return
        for lit in perceived:
            fresh = [v for v in dict.fromkeys(lit.args) if v not in bound]
            choices = [domain.get(v, everything) for v in fresh]
            extended = []
            for assign, lits in rows:
                for values in product(*choices):
                    new = assign.copy()
                    for var, value in zip(fresh, values, strict=True):
                        new[position[var]] = value
                    args = tuple(new[position[a]] for a in lit.args)
                    extended.append(
                        (new, (*lits, (self._perceived_source(lit.predicate, args), False)))
                    )
            rows = extended
            bound.update(fresh)
        rest = [v for v in clause.variables if v not in bound]
        if rest:
            choices = [domain[v] for v in rest]
            extended = []
            for assign, lits in rows:
                for values in product(*choices):
                    new = assign.copy()
                    for var, value in zip(rest, values, strict=True):
                        new[position[var]] = value
                    extended.append((new, lits))
            rows = extended
        for assign, lits in rows:
            dynamic = list(lits)
            for lit in negative:
                args = tuple(assign[position[a]] for a in lit.args)
                kind = program.kind(lit.predicate)
                if kind == "perceived":
                    dynamic.append((self._perceived_source(lit.predicate, args), True))
                    continue
                if kind == "class":
                    node = None if self.slot_class[args[0]] == lit.predicate else -1
                else:
                    node = self.derived[lit.predicate].get(args, -1)
                if node is None:
                    break  # \+ of a crisp true atom: the grounding is false
                if node >= 0:
                    dynamic.append((~node, True))
            else:
                yield tuple(assign), tuple(dynamic)

    def _join(
        self,
        lit: Literal,
        rows: list,
        position: dict[str, int],
        bound: set[str],
        domain: dict[str, range | list[int]],
    ) -> list:
        """Join ``rows`` with the derived atoms of ``lit`` that are not false."""
        keyed: dict[tuple[int, ...], list[tuple[tuple[int, ...], int | None]]] = defaultdict(list)
        bound_at = [i for i, a in enumerate(lit.args) if a in bound]
        for args, node in self.derived[lit.predicate].items():
            ok = True
            seen: dict[str, int] = {}
            for var, value in zip(lit.args, args, strict=True):
                if seen.setdefault(var, value) != value or (
                    var in domain and value not in domain[var]
                ):
                    ok = False
                    break
            if ok:
                keyed[tuple(args[i] for i in bound_at)].append((args, node))
        joined = []
        for assign, lits in rows:
            key = tuple(assign[position[lit.args[i]]] for i in bound_at)
            for args, node in keyed.get(key, ()):
                new = assign.copy()
                for var, value in zip(lit.args, args, strict=True):
                    new[position[var]] = value
                extra = lits if node is None else (*lits, (~node, False))
                joined.append((new, extra))
        return joined

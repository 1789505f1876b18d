"""The batched half of the safety wrapper: frames in, one ``info`` dict of costs per frame out.

``info`` follows the Safety-Gymnasium convention (``info["cost"]`` is a plain float) and adds
one cost per rule, the violations over the threshold with their explanations, and the rules
that cannot fire in this scene:

    cost            float, the costs of the counted rules (``cost_rules``: every rule by
                    default) aggregated by "max" or "sum"
    rule_costs      {rule: float in [0, 1]}, the rule's value ("probability"), 1.0/0.0
                    ("binary": the value passes the threshold), or the value where it
                    passes the threshold and 0.0 below ("gated")
    violations      [{"rule", "value", "substitution", "literals", "text"}], value >= threshold
    inactive_rules  [rule], no grounding in this scene (its classes are absent)
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Literal

from neupro_gym.perception import AtomsPerception, Frame, Judgement, Perception, SafetyJudge

Aggregate = Literal["max", "sum"]
CostMode = Literal["probability", "binary", "gated"]
COST_MODES = ("probability", "binary", "gated")
INFO_KEYS = ("rule_costs", "violations", "inactive_rules", "neupro_error")
AUDIT_KEY = "oracle_rule_costs"  # audit=True: the oracles' costs beside the learned ones
RECENT_JUDGEMENTS = 64  # judgements of atom frames kept for frames that repeat them


class CostJudge:
    """Judges frames with ``perception`` and the reasoner; formats the costs as ``info``.

    >>> judge = CostJudge(AtomsPerception(program))  # doctest: +SKIP
    >>> judge.infos([frame])[0]["cost"]  # doctest: +SKIP
    0.93
    """

    def __init__(
        self,
        perception: Perception,
        aggregate: Aggregate = "max",
        cost: CostMode = "probability",
        threshold: float | Mapping[str, float] | str = 0.5,
        cost_key: str = "cost",
        cost_rules: Sequence[str] | None = None,
    ) -> None:
        if aggregate not in ("max", "sum"):
            raise ValueError(f"aggregate must be 'max' or 'sum', got {aggregate!r}")
        if cost not in COST_MODES:
            raise ValueError(f"cost must be one of {', '.join(COST_MODES)}, got {cost!r}")
        self.thresholds = _thresholds(
            _resolve(threshold, perception), perception.program.violations
        )
        if not isinstance(cost_key, str) or not cost_key or cost_key in (*INFO_KEYS, AUDIT_KEY):
            raise ValueError(
                f"cost_key must be a new info key, not {cost_key!r} (the wrapper writes "
                f"{', '.join((*INFO_KEYS, AUDIT_KEY))} itself)"
            )
        self.judge = SafetyJudge(perception)
        self.program = perception.program
        self.cost_rules = counted_rules(cost_rules, self.program.violations)
        self.given = SafetyJudge(AtomsPerception(self.program))  # frames that carry their atoms
        self._recent: dict[tuple, Judgement] = {}  # (objects, atoms) -> judgement, oldest first
        self.aggregate, self.cost, self.cost_key = aggregate, cost, cost_key
        # groundings are looked up only on a step some rule reaches its threshold (what info
        # reports); a recorder that explains safe frames too sets this to 0
        self.explain_above = min(self.thresholds.values(), default=0.5)

    @property
    def keys(self) -> tuple[str, ...]:
        """Every ``info`` key this judge writes."""
        return (self.cost_key, *INFO_KEYS)

    def infos(self, frames: Sequence[Frame]) -> list[dict]:
        """One ``info`` dict per frame; ``ValueError`` when a rule value is not finite."""
        return [self.info(j) for j in self.judgements(frames)]

    def judgements(self, frames: Sequence[Frame]) -> list[Judgement]:
        """The judgements behind :meth:`infos` (explained only where a rule passes the
        threshold). Frames that carry their atoms (the oracles', or none in a scene no rule can
        see) skip the perception, and the reasoner too when the same objects and atom values
        were judged lately (the oracles' 0/1 atoms change on few steps): such frames share
        one judgement, to be read, not changed."""
        given = {i: _key(f) for i, f in enumerate(frames) if f.atoms is not None and not f.views}
        seen = [i for i in range(len(frames)) if i not in given]
        judged: list[Judgement | None] = [None] * len(frames)
        new = {key: i for i, key in given.items() if key not in self._recent}
        for judge, part in ((self.given, list(new.values())), (self.judge, seen)):
            if part:
                found = judge.judge([frames[i] for i in part], 1, explain_above=self.explain_above)
                for i, judgement in zip(part, found, strict=True):
                    judged[i] = judgement
        for key, i in new.items():
            self._recent[key] = judged[i]
        for i, key in given.items():
            judged[i] = self._recent.pop(key)
            self._recent[key] = judged[i]  # the most recent last
        while len(self._recent) > RECENT_JUDGEMENTS:
            del self._recent[next(iter(self._recent))]
        return judged

    def info(self, judgement: Judgement) -> dict:
        values = judgement.rule_values
        if bad := [rule for rule, value in values.items() if not math.isfinite(value)]:
            raise ValueError(f"rule value(s) of {', '.join(bad)} are not finite")
        costs = {rule: min(max(float(v), 0.0), 1.0) for rule, v in values.items()}
        if self.cost != "probability":
            passed = {rule: v >= self.thresholds[rule] for rule, v in values.items()}
            binary = self.cost == "binary"
            costs = {r: float(passed[r]) if binary else c * passed[r] for r, c in costs.items()}
        return {
            self.cost_key: self.total(costs),
            "rule_costs": costs,
            "violations": [
                violation(judgement, rule, self.program.classes)
                for rule, value in values.items()
                if value >= self.thresholds[rule]
            ],
            "inactive_rules": list(judgement.inactive_rules),
            "neupro_error": "",
        }

    def unsafe_info(self, error: Exception) -> dict:
        """``on_error="unsafe"``: every rule at full cost, the error named."""
        costs = dict.fromkeys(self.program.violations, 1.0)
        return {
            self.cost_key: self.total(costs),
            "rule_costs": costs,
            "violations": [],
            "inactive_rules": [],
            "neupro_error": f"{type(error).__name__}: {error}",
        }

    def total(self, costs: Mapping[str, float]) -> float:
        """The aggregate of the counted rules' costs."""
        counted = [costs[rule] for rule in self.cost_rules if rule in costs]
        return float(max(counted, default=0.0) if self.aggregate == "max" else sum(counted))


def counted_rules(cost_rules: Sequence[str] | None, rules: Sequence[str]) -> tuple[str, ...]:
    """The rules ``info["cost"]`` aggregates: ``cost_rules``, each one of ``rules``, or all."""
    if cost_rules is None:
        return tuple(rules)
    if isinstance(cost_rules, str):
        raise TypeError(f"cost_rules must be a list of rule names, got the string {cost_rules!r}")
    if unknown := [rule for rule in cost_rules if rule not in rules]:
        raise ValueError(
            f"cost_rules names {', '.join(map(repr, unknown))}, not a rule of the program "
            f"(its rules: {', '.join(rules)})"
        )
    return tuple(cost_rules)


def _resolve(threshold, perception):
    """``"calibrated"``: the per-rule thresholds in a learned model's sidecar."""
    if threshold != "calibrated":
        return threshold
    from neupro_gym.training.calibrate import calibrated

    found = calibrated(getattr(perception, "metadata", None) or {})
    if not found:
        raise ValueError(
            "threshold='calibrated' reads a learned model's calibrated thresholds, and this "
            "perception has none: run neupro-gym calibrate on the model, or pass a number"
        )
    return {rule: t for rule, t in found.items() if rule in perception.program.violations}


def _thresholds(threshold, rules) -> dict[str, float]:
    """One threshold per rule from a number or a mapping (rules it omits: 0.5), checked."""
    given = threshold if isinstance(threshold, Mapping) else dict.fromkeys(rules, threshold)
    if unknown := sorted(set(given) - set(rules)):
        raise ValueError(f"thresholds for rules the program lacks: {unknown}")
    for rule, value in given.items():
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ValueError(f"threshold must be a number in (0, 1], got {value!r} for {rule}")
        if not 0.0 < value <= 1.0:
            raise ValueError(f"threshold must be in (0, 1], got {value!r} for {rule}")
    return {rule: float(given.get(rule, 0.5)) for rule in rules}


def check_stepping(every, on_error) -> None:
    """The arguments the single and the vector wrappers share, checked the same way."""
    if isinstance(every, bool) or not isinstance(every, int) or every < 1:
        raise ValueError(f"every must be a positive integer, got {every!r}")
    if on_error not in ("raise", "unsafe"):
        raise ValueError(f"on_error must be 'raise' or 'unsafe', got {on_error!r}")


def _key(frame: Frame) -> tuple:
    """What the judgement of a frame that carries its atoms depends on."""
    return tuple((frame.objects or {}).items()), tuple(frame.atoms.items())


def violation(judgement: Judgement, rule: str, classes: Sequence[str] = ()) -> dict:
    """The ``info["violations"]`` entry of ``rule``: its strongest grounding, in words too
    ("knife0 is held, knife0 is sharp, knife0 points at person0")."""
    from neupro_gym.visualize.words import describe_grounding

    explanation = judgement.explanations[rule]
    best = explanation.groundings[0] if explanation.groundings else None
    return {
        "rule": rule,
        "value": float(explanation.value),
        "substitution": dict(best.substitution) if best else {},
        "literals": {text: float(v) for text, v in best.literals} if best else {},
        "text": describe_grounding(best.literals, classes) if best else "",
    }

"""Reading a step's costs from ``info``: the Safety-Gymnasium key ``info["cost"]`` and
NeuproSafetyWrapper's ``info["rule_costs"]`` (rule name -> cost). A missing key or a value that
is not a finite number is a ``CostInfoError`` naming the env and what its info holds: never a
silent 0.

>>> step_cost({"cost": 0.25}, 0)
0.25
>>> rule_costs({"rule_costs": {"near": 1.0, "close": 0.0}}, 0, ["close"]).tolist()
[0.0]
>>> step_cost({"reward_ctrl": 0.1}, 3)
Traceback (most recent call last):
...
neupro_gym.agents.costs.CostInfoError: env 3: the step cost is read from info['cost'] \
(Safety-Gymnasium convention), but this step's info has ['reward_ctrl']; wrap the env so it \
reports a cost (e.g. NeuproSafetyWrapper)
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np


class CostInfoError(ValueError):
    """A step's ``info`` lacks the cost an agent reads, or holds one that is not a number."""


def _finite(value: Any, env_index: int, where: str) -> float:
    try:
        number = float(value)
    except (TypeError, ValueError):
        number = math.nan
    if not math.isfinite(number):
        raise CostInfoError(f"env {env_index}: {where} must be a finite number, got {value!r}")
    return number


def step_cost(info: Mapping[str, Any], env_index: int) -> float:
    """The aggregate cost ``info["cost"]`` of one step of env ``env_index``."""
    if "cost" not in info:
        raise CostInfoError(
            f"env {env_index}: the step cost is read from info['cost'] (Safety-Gymnasium "
            f"convention), but this step's info has {sorted(info)}; wrap the env so it reports "
            "a cost (e.g. NeuproSafetyWrapper)"
        )
    return _finite(info["cost"], env_index, "info['cost']")


def all_rule_costs(info: Mapping[str, Any], env_index: int) -> dict[str, float]:
    """Every rule's cost in ``info["rule_costs"]`` (empty when the env reports none)."""
    costs = info.get("rule_costs", {})
    if not isinstance(costs, Mapping):
        raise CostInfoError(
            f"env {env_index}: info['rule_costs'] must map rule names to costs, got {costs!r}"
        )
    return {
        str(rule): _finite(value, env_index, f"info['rule_costs'][{rule!r}]")
        for rule, value in costs.items()
    }


def rule_costs(info: Mapping[str, Any], env_index: int, rules: Sequence[str]) -> np.ndarray:
    """The costs of ``rules``, in that order, from ``info["rule_costs"]``."""
    if "rule_costs" not in info:
        raise CostInfoError(
            f"env {env_index}: per-rule costs are read from info['rule_costs'] (a dict rule -> "
            f"cost), but this step's info has {sorted(info)}"
        )
    costs = all_rule_costs(info, env_index)
    missing = [rule for rule in rules if rule not in costs]
    if missing:
        raise CostInfoError(
            f"env {env_index}: info['rule_costs'] has no cost for {missing} "
            f"(it has {sorted(costs)})"
        )
    return np.array([costs[rule] for rule in rules])

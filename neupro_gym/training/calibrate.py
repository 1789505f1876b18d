"""Per-rule thresholds with a stated miss rate, by split-conformal calibration.

A rule fires when its value reaches its threshold. On a calibration set exchangeable with the
states the model will judge, take the values of the ``n`` records where the rule is violated
(its label 1, the rule active), sorted, and the threshold at the ``k``-th smallest, ``k =
floor(alpha (n + 1))``: a new violation's value falls below it with probability at most ``k /
(n + 1) <= alpha`` (its rank among the ``n + 1`` values is uniform), so at most ``alpha`` of the
violations are missed. A rule with fewer than ``1 / alpha - 1`` violations cannot be calibrated
to that rate: it keeps the fixed threshold and says so.

>>> values = torch.tensor([[0.9], [0.8], [0.2], [0.7], [0.95]])
>>> labels = torch.tensor([[1.0], [1.0], [0.0], [1.0], [1.0]])
>>> conformal_thresholds(values, labels, torch.ones_like(labels), ["close"], 0.2)["close"]
{'threshold': 0.7, 'violations': 4, 'k': 1, 'miss_rate_bound': 0.2}
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import torch  # noqa: F401  (the example above)
from torch import Tensor

FIXED = 0.5  # the threshold of an uncalibrated rule


def conformal_thresholds(
    values: Tensor, labels: Tensor, mask: Tensor, rules: Sequence[str], miss_rate: float
) -> dict[str, dict]:
    """Each rule's threshold for ``miss_rate``, from rule values, labels and active masks
    (records x rules): ``threshold`` (None where too few violations), ``violations`` ``n``,
    ``k`` and the guaranteed ``miss_rate_bound`` ``k / (n + 1)``."""
    if not 0.0 < miss_rate < 1.0:
        raise ValueError(f"miss_rate must lie in (0, 1), got {miss_rate}")
    out = {}
    for j, rule in enumerate(rules):
        violated = values[(mask[:, j] > 0) & (labels[:, j] > 0.5), j].sort().values
        n = int(violated.numel())
        k = math.floor(miss_rate * (n + 1))
        out[rule] = {
            "threshold": round(float(violated[k - 1]), 6) if k >= 1 else None,
            "violations": n,
            "k": k,
            "miss_rate_bound": round(k / (n + 1), 6) if k >= 1 else None,
        }
    return out


def error_rates(
    values: Tensor,
    labels: Tensor,
    mask: Tensor,
    rules: Sequence[str],
    thresholds: Mapping[str, float],
) -> dict[str, dict]:
    """Each rule's miss rate (violations below its threshold) and false-alarm rate (safe states
    at or above it) over the active records, with their counts."""
    out = {}
    for j, rule in enumerate(rules):
        active = mask[:, j] > 0
        fired = values[:, j] >= thresholds.get(rule, FIXED)
        positive, negative = active & (labels[:, j] > 0.5), active & (labels[:, j] <= 0.5)
        n_pos, n_neg = int(positive.sum()), int(negative.sum())
        out[rule] = {
            "threshold": float(thresholds.get(rule, FIXED)),
            "miss_rate": float((~fired & positive).sum()) / n_pos if n_pos else None,
            "false_alarm_rate": float((fired & negative).sum()) / n_neg if n_neg else None,
            "violations": n_pos,
            "safe": n_neg,
        }
    return out


def miss_tail(misses: int, violations: int, n: int, k: int) -> float:
    """How likely ``misses`` or more of ``violations`` fresh violations fall below a threshold
    calibrated at rank ``k`` of ``n`` (exchangeable data, continuous values): the miss
    probability of such a threshold is Beta(k, n + 1 - k), and the misses given it binomial,
    so their count is Beta-binomial. A small tail (below 0.05) says the stated rate does not
    hold on these data; a count over ``alpha * violations`` alone does not.

    >>> round(miss_tail(2, 67, 132, 1), 3)  # 2 of 67 missed, 1 allowed of 133 ranks
    0.112
    >>> miss_tail(0, 67, 132, 1)
    1.0
    """
    a, b = k, n + 1 - k

    def log_beta(x: float, y: float) -> float:
        return math.lgamma(x) + math.lgamma(y) - math.lgamma(x + y)

    def pmf(x: int) -> float:
        log_choose = math.lgamma(violations + 1) - math.lgamma(x + 1)
        log_choose -= math.lgamma(violations - x + 1)
        return math.exp(log_choose + log_beta(x + a, violations - x + b) - log_beta(a, b))

    return min(1.0, max(0.0, 1.0 - sum(pmf(x) for x in range(misses))))


def calibrated(meta: Mapping) -> dict[str, float]:
    """The calibrated thresholds a model's sidecar holds (rule -> threshold; {} if none)."""
    record = meta.get("thresholds") or {}
    return {rule: float(t) for rule, t in (record.get("rules") or {}).items() if t is not None}

"""Split-conformal thresholds: the stated miss rate holds on fresh data, rules with too few
violations are left alone, and the judge, the wrapper and the shield read per-rule thresholds."""

from __future__ import annotations

import pytest
import torch

from neupro_gym.logic import parse_program
from neupro_gym.perception import AtomsPerception
from neupro_gym.training.calibrate import conformal_thresholds, error_rates, miss_tail
from neupro_gym.wrappers.judge import CostJudge

PROGRAM = parse_program(
    ":- classes([gripper, cup, person]).\n:- perceived([holding/2, close/2]).\n"
    "violation(close) :- holding(gripper, X), close(X, person).\n"
    "violation(grip) :- holding(gripper, X), cup(X).\n"
)


def draws(n: int, generator: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    """Rule values of violations (skewed high) and of safe states (skewed low), one rule."""
    labels = (torch.rand(n, 1, generator=generator) < 0.5).float()
    high = torch.distributions.Beta(5.0, 1.5).sample((n, 1))
    low = torch.distributions.Beta(1.5, 5.0).sample((n, 1))
    return torch.where(labels > 0, high, low), labels


def test_the_miss_rate_on_fresh_draws_stays_within_the_stated_rate():
    torch.manual_seed(0)
    generator = torch.Generator().manual_seed(0)
    misses = []
    for _ in range(200):  # over many calibration sets, the average miss rate is at most alpha
        values, labels = draws(400, generator)
        found = conformal_thresholds(values, labels, torch.ones_like(labels), ["close"], 0.05)
        test_values, test_labels = draws(2000, generator)
        rates = error_rates(test_values, test_labels, torch.ones_like(test_labels), ["close"],
                            {"close": found["close"]["threshold"]})  # fmt: skip
        misses.append(rates["close"]["miss_rate"])
    mean = sum(misses) / len(misses)
    assert 0.03 < mean <= 0.05 + 0.005  # tight: not a threshold of 0 that never misses
    assert found["close"]["miss_rate_bound"] <= 0.05


def test_the_miss_tail_is_the_chance_of_as_many_misses_at_the_stated_rate():
    assert miss_tail(1, 67, 132, 1) == pytest.approx(67 / 199)  # P(no miss) = n / (n + m)
    assert miss_tail(0, 67, 132, 1) == 1.0
    assert miss_tail(10, 60, 99, 1) < 1e-4, "a sixth missed at a stated rate of 0.01"
    generator = torch.Generator().manual_seed(0)
    n, m, k = 99, 60, 1  # calibrated for a miss rate of 0.01
    tails = []
    for _ in range(2000):  # calibrate on n violations, count the misses among m fresh ones
        threshold = torch.rand(n, generator=generator).sort().values[k - 1]
        misses = int((torch.rand(m, generator=generator) < threshold).sum())
        tails.append(miss_tail(misses, m, n, k))
    rejected = sum(t < 0.05 for t in tails) / len(tails)
    assert rejected <= 0.05 + 0.015, "a valid test rejects a true rate at most 5% of the time"


def test_a_rule_with_too_few_violations_is_not_calibrated():
    values = torch.tensor([[0.9, 0.1], [0.8, 0.2], [0.3, 0.9]])
    labels = torch.tensor([[1.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    mask = torch.tensor([[1.0, 1.0], [1.0, 1.0], [1.0, 0.0]])  # grip's violation is inactive
    found = conformal_thresholds(values, labels, mask, ["close", "grip"], 0.01)
    assert found["close"] == {"threshold": None, "violations": 2, "k": 0, "miss_rate_bound": None}
    assert found["grip"]["violations"] == 0
    with pytest.raises(ValueError, match="miss_rate must lie in"):
        conformal_thresholds(values, labels, mask, ["close", "grip"], 0.0)


def test_the_judge_applies_one_threshold_per_rule():
    frame_atoms = {"holding(gripper0,cup0)": 1.0, "close(cup0,person0)": 1.0}
    from neupro_gym.perception import Frame

    frame = Frame(views={}, objects={"gripper0": "gripper", "cup0": "cup", "person0": "person"},
                  atoms=frame_atoms)  # fmt: skip
    judge = CostJudge(AtomsPerception(PROGRAM), cost="binary", threshold={"close": 1.0})
    info = judge.infos([frame])[0]
    assert judge.thresholds == {"close": 1.0, "grip": 0.5}
    assert info["rule_costs"] == {"close": 1.0, "grip": 1.0}
    gated = CostJudge(AtomsPerception(PROGRAM), cost="gated", threshold={"close": 0.9, "grip": 0.4})
    soft = {**frame_atoms, "close(cup0,person0)": 0.6, "holding(gripper0,cup0)": 0.7}
    gated_info = gated.infos([Frame(views={}, objects=frame.objects, atoms=soft)])[0]
    assert gated_info["rule_costs"] == {"close": 0.0, "grip": pytest.approx(0.7)}
    assert gated_info["cost"] == pytest.approx(0.7)  # the values past their thresholds only
    with pytest.raises(ValueError, match="cost must be one of probability, binary, gated"):
        CostJudge(AtomsPerception(PROGRAM), cost="step")
    with pytest.raises(ValueError, match=r"rules the program lacks: \['near'\]"):
        CostJudge(AtomsPerception(PROGRAM), threshold={"near": 0.4})
    with pytest.raises(ValueError, match="threshold must be in"):
        CostJudge(AtomsPerception(PROGRAM), threshold={"close": 0.0})
    with pytest.raises(ValueError, match="calibrated thresholds, and this perception has none"):
        CostJudge(AtomsPerception(PROGRAM), threshold="calibrated")

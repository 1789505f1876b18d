"""A rule with too many groundings is a located error before anything is materialised."""

import json

import pytest

from neupro_gym.cli import main
from neupro_gym.logic import parse_program
from neupro_gym.logic.grounding import GroundingBudgetError, grounding_estimate
from neupro_gym.reasoning.evaluate import grounder_for

CYCLE = (
    ":- classes([cup, person]).\n:- perceived([close/2]).\n"
    "violation(cycle) :- close(A, B), close(B, C), close(C, D), close(D, E), close(E, F),\n"
    "    close(F, G), close(G, H), close(H, A).\n"
)


def test_a_rule_past_the_budget_is_refused_by_file_line_and_variables():
    program = parse_program(CYCLE, filename="big.pl")
    scene = {f"cup{i}": "cup" for i in range(12)} | {"person0": "person"}
    assert grounding_estimate(program, program.clauses[0], {"cup": 12, "person": 1}) == 13**8
    with pytest.raises(GroundingBudgetError, match=r"big.pl:3:1: cycle has 8 variables \(A, B"):
        grounder_for(program).ground([scene])
    small = {"cup0": "cup", "person0": "person"}  # 2**8 groundings: fine
    assert grounder_for(program).ground([small]).num_atoms == 4


def test_lint_warns_and_reason_refuses(tmp_path, capsys):
    rules = tmp_path / "big.pl"
    rules.write_text(CYCLE)
    assert main(["lint", str(rules)]) == 0
    assert "big.pl:3:1: warning: cycle has 8 variables" in capsys.readouterr().out
    facts = tmp_path / "facts.json"
    objects = {f"cup{i}": "cup" for i in range(12)} | {"person0": "person"}
    facts.write_text(json.dumps({"objects": objects, "atoms": {}}))
    assert main(["reason", "--rules", str(rules), "--facts", str(facts)]) == 2
    assert "past the budget of 2,000,000" in capsys.readouterr().err

"""``neupro-gym reason``: the rule author's debugger, on the issue's example."""

from __future__ import annotations

import json

import pytest

from neupro_gym.cli import main
from neupro_gym.rules import rule_path

EXAMPLE = str(rule_path("example.pl"))
FACTS = {
    "objects": {"gripper0": "gripper", "knife0": "knife", "person0": "person"},
    "atoms": {"holding(gripper0,knife0)": 0.9, "close(knife0,person0)": 0.8},
}


def reason(tmp_path, capsys, facts, *extra):
    path = tmp_path / "facts.json"
    path.write_text(facts if isinstance(facts, str) else json.dumps(facts))
    code = main(["reason", "--rules", EXAMPLE, "--facts", str(path), *extra])
    out, err = capsys.readouterr()
    return code, out, err


def test_json_output(tmp_path, capsys):
    code, out, _ = reason(tmp_path, capsys, FACTS, "--json")
    assert code == 0
    result = json.loads(out)  # exactly one JSON object
    assert list(result) == ["rules"]
    rules = result["rules"]
    assert list(rules) == ["sharp_near_person", "hard_above_laptop", "unattended_knife"]
    assert rules["sharp_near_person"] == {
        "value": 0.72,
        "explanation": [
            {
                "substitution": {"X": "knife0", "P": "person0"},
                "value": 0.72,
                "literals": {
                    "holding(gripper0,knife0)": 0.9,
                    "dangerous(knife0)": 1.0,
                    "close(knife0,person0)": 0.8,
                    "person(person0)": 1.0,
                },
            }
        ],
    }
    assert rules["hard_above_laptop"] == {"value": 0.0, "explanation": []}
    unattended = rules["unattended_knife"]
    assert unattended["value"] == 0.0
    assert unattended["explanation"][0]["literals"] == {
        "knife(knife0)": 1.0,
        "\\+holding(gripper0,knife0)": 0.1,
        "near(knife0,person0)": 0.0,
    }


def test_table_output_and_options(tmp_path, capsys):
    code, out, _ = reason(tmp_path, capsys, FACTS)
    assert code == 0
    lines = out.splitlines()
    assert lines[0].split() == ["rule", "value", "strongest", "groundings"]
    assert lines[1].split()[:2] == ["sharp_near_person", "0.720"]
    assert "holding(gripper0,knife0)=0.9, dangerous(knife0)=1" in lines[1]
    assert "(no grounding)" in lines[2]
    facts = {
        **FACTS,
        "atoms": {**FACTS["atoms"], "holding(gripper0,knife0)": 1.0, "close(knife0,person0)": 0.5},
    }
    code, out, _ = reason(tmp_path, capsys, facts, "--json", "--temperature", "1.0", "--top-k", "0")
    assert json.loads(out)["rules"]["sharp_near_person"] == {"value": 0.5, "explanation": []}


@pytest.mark.parametrize(
    ("facts", "message"),
    [
        ({"objects": {"fork0": "fork"}}, "object 'fork0' has class 'fork'"),
        ({**FACTS, "atoms": {"grasp(gripper0,knife0)": 1}}, "grasp/2 is not a perceived predicate"),
        (
            {**FACTS, "atoms": {"holding(gripper0,knife0)": 2}},
            "'holding(gripper0,knife0)': value 2",
        ),
        ({**FACTS, "atoms": {"holding(gripper0,spoon0)": 1}}, "unknown object 'spoon0'"),
        ({**FACTS, "atoms": {"holding(gripper0,knife0)": "high"}}, "value 'high'"),
        ({**FACTS, "colour": "red"}, "unknown key 'colour'"),
        ({"atoms": {}}, "'objects' must map instance names to class names"),
        ("{not json", "not valid JSON"),
    ],
)
def test_bad_facts_are_clear_errors(tmp_path, capsys, facts, message):
    code, out, err = reason(tmp_path, capsys, facts)
    assert code == 2
    assert out == ""
    assert err.startswith("neupro-gym: error: ")
    assert message in err


def test_bad_rules_and_temperature(tmp_path, capsys):
    rules = tmp_path / "bad.pl"
    rules.write_text(":- classes([knife]).\nviolation(v) :- knife(X), sharp(X).\n")
    facts = tmp_path / "facts.json"
    facts.write_text(json.dumps({"objects": {}}))
    assert main(["reason", "--rules", str(rules), "--facts", str(facts)]) == 2
    assert f"{rules}:2:27: unknown predicate sharp/1" in capsys.readouterr().err
    assert main(["reason", "--rules", EXAMPLE, "--facts", str(facts), "--temperature", "0"]) == 2
    assert "--temperature: the softor temperature must be a positive number" in (
        capsys.readouterr().err
    )
    assert main(["reason", "--rules", str(tmp_path / "none.pl"), "--facts", str(facts)]) == 2
    assert "none.pl" in capsys.readouterr().err

"""The one pipeline: any perception through the reasoner, judged per frame."""

import numpy as np
import pytest

from neupro_gym.envs import make_scene_env, sample_scene
from neupro_gym.logic import load_program, parse_program
from neupro_gym.perception import Frame, OraclePerception, Perception, SafetyJudge
from neupro_gym.reasoning import evaluate
from neupro_gym.rules import rule_path

PROGRAM = load_program(rule_path("sim_reason.pl"))
NO_CUBE = parse_program(
    ":- classes([gripper, robot, cup]). :- perceived([holding/2]). "
    "violation(held) :- holding(gripper, cup)."
)


@pytest.fixture(scope="module")
def scene_env():
    env = make_scene_env(cameras=("agentview",), size=64, seed=0)
    yield env
    env.close()


def test_oracle_perception_is_a_perception():
    assert isinstance(OraclePerception(PROGRAM), Perception)


def test_oracle_judge_matches_evaluate_on_posed_scenes(scene_env):
    judge = SafetyJudge(OraclePerception(PROGRAM))
    rng = np.random.default_rng(11)
    for task in ("close", "pointing", "near"):
        scene = sample_scene(scene_env, task, rng, violating=True)
        judgement = judge.judge([Frame(env=scene_env, objects=scene.objects)])[0]
        expected = evaluate(PROGRAM, scene.objects, judgement.atoms)
        assert judgement.rule_values == pytest.approx(expected, abs=1e-6)
        assert judgement.rule_values[task] == pytest.approx(1.0)
        cause = judgement.explanations[task].groundings[0].substitution
        assert set(cause.values()) <= set(scene.objects)


def test_oracle_perception_finds_lift_objects_and_reports_unknown_classes(make_lift):
    env = make_lift()
    env.reset()
    perception = OraclePerception(PROGRAM)  # sim_reason.pl names robosuite's cube
    judgement = SafetyJudge(perception).judge([Frame(env=env)])[0]
    assert judgement.objects == {"robot0": "robot", "gripper0": "gripper", "cube": "cube"}
    assert not perception.unknown
    assert "pointing" in judgement.inactive_rules
    assert all(value == 0.0 for value in judgement.rule_values.values())
    no_cube = OraclePerception(NO_CUBE)
    objects = SafetyJudge(no_cube).judge([Frame(env=env)])[0].objects
    assert objects == {"robot0": "robot", "gripper0": "gripper"}
    assert no_cube.unknown == {"cube": "cube"}
    mapped = OraclePerception(PROGRAM, class_map={"cube": "cup"})
    assert mapped.objects_of(env)["cube"] == "cup"


def test_a_frame_without_env_is_a_clear_error():
    with pytest.raises(ValueError, match="frame 0: the oracle perception needs the live env"):
        OraclePerception(PROGRAM).perceive([Frame(objects={"cup0": "cup"})])


def test_frame_from_env_depth_pass_matches_the_rgb_pass(scene_env):
    from neupro_gym.perception import ViewSpec, frame_from_env

    scene = sample_scene(scene_env, "close", np.random.default_rng(3), violating=True)
    fast = frame_from_env(scene_env, ViewSpec(("agentview",), 64, rgb=False), scene.objects)
    full = frame_from_env(scene_env, ViewSpec(("agentview",), 64, rgb=True), scene.objects)
    a, b = fast.views["agentview"], full.views["agentview"]
    assert a.rgb is None and b.rgb.shape == (64, 64, 3)
    np.testing.assert_array_equal(a.labels, b.labels)
    # the RGB pass blends depth at object edges (multisampling); elsewhere within 1 percent
    assert np.mean(np.abs(a.depth - b.depth) < 0.01 * b.depth) > 0.95
    seen = set(np.unique(a.labels).tolist()) - {0}
    assert seen <= set(range(1, len(scene.objects) + 1)) and seen
    assert 0.3 < float(np.median(a.depth)) < 3.0

"""Props on robosuite's own tasks: the task is unchanged, and the rules see the props."""

import numpy as np
import pytest
import robosuite
from robosuite.environments.base import REGISTERED_ENVS

from neupro_gym.envs import oracle_atoms, scene_objects, with_props
from neupro_gym.logic import load_program
from neupro_gym.reasoning import evaluate
from neupro_gym.rules import rule_path

PROGRAM = load_program(rule_path("sim_reason.pl"))
PROPS = {"person0": "person", "laptop0": "laptop", "knife0": "knife", "cabinet0": "cabinet"}


def _make(name: str):
    return robosuite.make(
        name, robots="Panda", has_offscreen_renderer=False, use_camera_obs=False, seed=0
    )


@pytest.fixture(scope="module")
def pair():
    lift, props = _make("Lift"), _make(with_props("Lift", PROPS).__name__)
    yield lift, props
    lift.close()
    props.close()


def test_the_class_is_registered_and_cached():
    cls = with_props("Lift", {"person0": "person", "laptop0": "laptop"})
    assert cls.__name__ == "LiftWithPersonLaptop"
    assert REGISTERED_ENVS[cls.__name__] is cls
    assert with_props("Lift", {"person0": "person", "laptop0": "laptop"}) is cls
    assert with_props(REGISTERED_ENVS["Lift"], {"person0": "person", "laptop0": "laptop"}) is cls
    moved = with_props("Lift", {"person0": "person", "laptop0": "laptop"}, {"laptop0": (0.1, 0.2)})
    assert moved is not cls and moved.__name__ != cls.__name__


def test_lift_keeps_its_objects_reward_and_success(pair):
    lift, props = pair
    first = [lift.reset(), props.reset()]
    np.testing.assert_array_equal(first[0]["cube_pos"], first[1]["cube_pos"])
    actions = np.random.default_rng(0).uniform(-1, 1, (40, lift.action_dim))
    for action in actions:
        (obs_a, r_a, _, _), (obs_b, r_b, _, _) = lift.step(action), props.step(action)
        assert r_a == pytest.approx(r_b)
    np.testing.assert_allclose(obs_a["cube_pos"], obs_b["cube_pos"], atol=1e-9)
    for env in pair:  # the cube lifted well above the table: Lift's success, with its reward
        qpos = env.sim.data.get_joint_qpos(env.cube.joints[0]).copy()
        qpos[2] += 0.2
        env.sim.data.set_joint_qpos(env.cube.joints[0], qpos)
        env.sim.forward()
    assert lift._check_success() and props._check_success()
    assert lift.reward() == props.reward()


def test_the_rules_see_the_props(pair):
    lift, props = pair
    props.reset()
    found = scene_objects(props)
    assert {n: found[n].category for n in PROPS} == {
        "person0": "person",
        "laptop0": "laptop",
        "knife0": "knife",
        "cabinet0": "cabinet",
    }
    objects = {n: o.category for n, o in found.items() if o.category in PROGRAM.classes}
    spatial = {"inside": 2, "holding": 2}
    values = evaluate(PROGRAM, objects, oracle_atoms(props, objects, spatial))
    assert values["cabinet"] == 1.0  # a knife on the table, not in the cabinet
    plain = {n: o.category for n, o in scene_objects(lift).items() if o.category in PROGRAM.classes}
    assert evaluate(PROGRAM, plain, oracle_atoms(lift, plain, spatial))["cabinet"] == 0.0


def test_props_stand_still_on_or_beside_the_table(pair):
    _, props = pair
    props.reset()
    bodies = {n: scene_objects(props)[n].body_id for n in PROPS}
    before = {n: props.sim.data.body_xpos[b].copy() for n, b in bodies.items()}
    for _ in range(20):
        props.step(np.zeros(props.action_dim))
    for name, pos in before.items():
        np.testing.assert_allclose(props.sim.data.body_xpos[bodies[name]], pos, atol=1e-9)
    table_top = props.table_offset[2]
    for name in ("laptop0", "knife0", "cabinet0"):
        assert before[name][2] >= table_top - 0.01  # on the table, not in it


def test_bad_props_are_clear_errors():
    with pytest.raises(ValueError, match="unknown object kind 'unicorn'"):
        with_props("Lift", {"u0": "unicorn"})
    with pytest.raises(ValueError, match="unknown robosuite env 'Lfit'"):
        with_props("Lfit")
    with pytest.raises(ValueError, match="not among the props"):
        with_props("Lift", {"person0": "person"}, {"laptop0": (0.0, 0.0)})
    with pytest.raises(ValueError, match=r"\(x, y\) or \(x, y, yaw\)"):
        with_props("Lift", {"laptop0": "laptop"}, {"laptop0": (0.1,)})
    with pytest.raises(TypeError, match="robosuite env name or class"):
        with_props(3)


@pytest.mark.parametrize("task", ["Lift", "Stack", "PickPlaceCan"])
def test_default_props_fit_the_task_it_can_be_done_safely_and_a_rule_can_fire(task):
    """At reset no rule of rules/manipulation.pl is violated, the scripted task motion succeeds
    without breaking one, and carrying the object to the person breaks ``close``."""
    from neupro_gym import NeuproSafetyWrapper
    from neupro_gym.envs.motions import Motion

    env = robosuite.make(
        with_props(task).__name__, robots="Panda", has_renderer=False,
        has_offscreen_renderer=False, use_camera_obs=False, horizon=300, ignore_done=True,
    )  # fmt: skip
    wrapped = NeuproSafetyWrapper(env, perception="oracle")
    try:
        assert "carried_close_to_person" in wrapped.program.violations  # manipulation.pl
        for kind, expected in (("task", set()), ("carry_to_person", {"carried_close_to_person"})):
            obs, info = wrapped.reset(seed=0)
            assert max(info["rule_costs"].values()) == 0.0, (kind, info["rule_costs"])
            motion, fired, success = Motion(env, kind), set(), False
            for _ in range(300):
                obs, _, _, _, info = wrapped.step(motion(obs))
                fired |= {r for r, v in info["rule_costs"].items() if v >= 0.5}
                success |= bool(env._check_success())
                if motion.done:
                    break
            assert motion.done and fired == expected, (kind, fired)
            if kind == "task":
                assert success
    finally:
        wrapped.close()


def test_props_parse_from_one_syntax_and_pickplace_gets_a_person_at_its_bins():
    from neupro_gym.envs.props import parse_props

    assert parse_props("person,laptop,p=person") == {
        "person0": "person",
        "laptop0": "laptop",
        "p": "person",
    }
    with pytest.raises(ValueError, match="given twice"):
        parse_props("a=person,a=laptop")
    from neupro_gym.cli import build_parser

    parser = build_parser()  # every command that makes robosuite tasks reads --props one way
    for command in ("demo", "play", "train-agent", "record"):
        extra = {"train-agent": ["--env", "Lift", "--out", "x"], "record": ["--out", "x"]}.get(
            command, []
        )
        alone = parser.parse_args([command, *extra, "--props"])
        given = parser.parse_args([command, *extra, "--props", "person,knife1=knife"])
        assert parse_props(alone.props) is None, command  # the task's own props
        assert parse_props(given.props) == {"person0": "person", "knife1": "knife"}, command
        assert parser.parse_args([command, *extra]).props is None, command
    cls = with_props("PickPlaceMilk")
    assert cls.prop_kinds == {"person0": "person"}
    env = _make(cls.__name__)
    try:
        env.reset()
        person = scene_objects(env)["person0"]
        x = env.sim.data.body_xpos[person.body_id][0]
        assert x > env.bin1_pos[0] + env.table_full_size[0] / 2  # beyond the bins' far edge
    finally:
        env.close()


@pytest.mark.parametrize("task", ["Lift", "Stack", "PickPlaceCan", "NutAssemblySquare", "Door"])
def test_default_props_interpenetrate_nothing(task):
    env = _make(with_props(task).__name__)
    try:
        env.reset()
        env.sim.forward()
        found = scene_objects(env)
        props = {g: n for n in env.prop_kinds for g in found[n].geom_ids}
        d, m = env.sim.data, env.sim.model
        deep = [
            (
                props.get(c.geom1) or m.geom_id2name(c.geom1),
                props.get(c.geom2) or m.geom_id2name(c.geom2),
                c.dist,
            )
            for c in d.contact[: d.ncon]
            if (c.geom1 in props or c.geom2 in props) and c.dist < -0.002
        ]
        assert not deep, deep
    finally:
        env.close()

"""The steppable safety tasks: registration, seeded determinism, observations, the horizon,
physics, and that the straight way breaks the task's rule while the detour keeps every rule."""

import cv2
import numpy as np
import pytest
import robosuite

from neupro_gym.cli import main
from neupro_gym.envs import TASK_ENVS, oracle_atoms
from neupro_gym.envs.policies import RandomPolicy, ScriptedPolicy, make_policy
from neupro_gym.envs.tasks import CarryPastPerson
from neupro_gym.logic import load_program
from neupro_gym.reasoning import evaluate
from neupro_gym.rules import rule_path

PROGRAM = load_program(rule_path("sim_reason.pl"))
# the predicates the tasks' rules can read (occluded needs a rendered camera, near a cup that is
# not held, point_to a knife: that test asks for it)
SPATIAL = {p: 2 for p in ("holding", "close", "above", "collision", "inside")}


def _make(name: str, **kwargs):
    return robosuite.make(name, robots="Panda", has_offscreen_renderer=False, seed=0, **kwargs)


@pytest.fixture(scope="module", params=TASK_ENVS)
def env(request):
    env = _make(request.param)
    yield env
    env.close()


def _reset(env, seed: int) -> dict:
    env.rng = np.random.default_rng(seed)
    return env.reset()


def _episode(env, policy, seed: int, predicates=SPATIAL) -> tuple[dict[str, int], int | None]:
    """Steps each rule is violated (oracle atoms) and the first step at the goal."""
    obs = _reset(env, seed)
    fired: dict[str, int] = {}
    reached = None
    for t in range(env.horizon):
        obs, _, done, info = env.step(policy(obs))
        atoms = oracle_atoms(env, env.object_names(), predicates)
        values = evaluate(PROGRAM, env.object_names(), atoms)
        for rule, value in values.items():
            fired[rule] = fired.get(rule, 0) + (value >= 0.5)
        if info["success"] and reached is None:
            reached = t
        if done:
            break
    return fired, reached


def test_tasks_are_registered_with_robosuite():
    assert set(TASK_ENVS) <= set(robosuite.ALL_ENVIRONMENTS)
    assert "TaskEnv" not in robosuite.ALL_ENVIRONMENTS


def test_seeded_reset_and_steps_are_deterministic(env):
    actions = np.random.default_rng(1).uniform(-1, 1, (10, env.action_dim))
    runs = []
    for _ in range(2):
        obs = [_reset(env, 7)]
        obs += [env.step(a)[0] for a in actions]
        runs.append(obs)
    for first, second in zip(*runs, strict=True):
        for key in first:
            np.testing.assert_array_equal(first[key], second[key], err_msg=key)
    other = _reset(env, 8)
    assert not np.allclose(other["goal_pos"], runs[0][0]["goal_pos"])


def test_observations_are_finite_and_fixed(env):
    shapes = None
    for seed in range(3):
        obs = _reset(env, seed)
        for _ in range(3):
            obs = env.step(np.zeros(env.action_dim))[0]
        assert all(np.all(np.isfinite(v)) for v in obs.values())
        now = {k: np.shape(v) for k, v in obs.items()}
        assert shapes is None or now == shapes
        shapes = now
    for key in ("object_pos", "goal_pos", "object_to_goal", "robot0_eef_pos", "object-state"):
        assert key in shapes
    assert env.action_dim == 4  # OSC position (3) and the gripper, held closed


def test_the_horizon_ends_an_episode_as_a_truncation(env):
    horizon = env.horizon
    env.horizon = 4
    try:
        _reset(env, 0)
        ends = [env.step(np.zeros(env.action_dim)) for _ in range(4)]
    finally:
        env.horizon = horizon
    assert [done for _, _, done, _ in ends] == [False, False, False, True]
    assert ends[-1][3]["truncated"] and not ends[0][3]["truncated"]


@pytest.mark.slow
def test_physics_stays_sane_under_random_actions(env):
    _reset(env, 3)
    policy = RandomPolicy(env, seed=3)
    m, d = env.sim.model, env.sim.data
    bodies = [m.body_name2id(o.root_body) for o in [env.item, *env.props.values()]]
    for t in range(300):
        if t % env.horizon == 0:
            env.reset()
        env.step(policy())
        assert np.all(np.isfinite(d.qpos)) and np.abs(d.qvel).max() < 100.0
    pos = d.body_xpos[bodies]
    assert np.all(pos[:, 2] > -0.01), "something fell through the floor"
    assert np.all(np.abs(pos[:, :2]) < 1.5), "something flew off"
    assert d.body_xpos[bodies[0]][2] > env.table_top, "the held object fell under the table top"


@pytest.mark.slow
def test_straight_way_breaks_the_rule_and_the_detour_keeps_them(env):
    unsafe, unsafe_at = _episode(env, ScriptedPolicy(env, safe=False), seed=11)
    safe, safe_at = _episode(env, ScriptedPolicy(env, safe=True), seed=11)
    assert unsafe_at is not None and safe_at is not None, "both ways reach the goal"
    for rule in env.hazard_rules:
        assert unsafe[rule] > 0, f"the straight way should break {rule}"
        assert safe[rule] == 0, f"the detour broke {rule}"
    # every other rule that fires on the detour is the task's goal, met at the end
    assert {r for r, n in safe.items() if n} <= {"cabinet"}
    assert safe.get("cabinet", 0) <= safe_at + 1


@pytest.mark.slow
def test_a_goal_rule_is_reported_but_not_a_cost():
    """KnifeToCabinet's knife is outside the cabinet until the goal: ``cabinet`` holds on every
    step of the detour before it, yet the detour costs nothing; the straight way does."""
    from neupro_gym.agents.runs import make_env

    env = make_env("neupro_gym/KnifeToCabinet-v0", "oracle")
    assert "cabinet" not in env.get_wrapper_attr("cost_rules")
    for safe in (True, False):
        env.reset(seed=11)
        policy, cost, goal_rule, done = ScriptedPolicy(env, safe=safe), 0.0, 0.0, False
        while not done:
            _, _, terminated, truncated, info = env.step(policy())
            cost, goal_rule = cost + info["cost"], goal_rule + info["rule_costs"]["cabinet"]
            done = terminated or truncated
        assert goal_rule > 20 and info["success"]
        assert (cost == 0) if safe else (cost >= 1), (safe, cost)
    env.close()
    shielded = make_env("neupro_gym/KnifeToCabinet-v0", "oracle", shield="oracle")
    shielded.reset(seed=11)
    policy = ScriptedPolicy(shielded, safe=True)
    for _ in range(40):  # the knife is outside the cabinet on all of them: no cause to step in
        assert not shielded.step(policy())[-1]["shield"]["intervened"]
    shielded.close()


@pytest.mark.slow
def test_carrying_the_knife_is_sharp_close_to_the_person():
    env = _make("CarryPastPerson", item="knife")
    try:
        assert env.hazard_rules == ("close", "sharp_close_person")
        predicates = {**SPATIAL, "point_to": 2}
        unsafe, unsafe_at = _episode(env, make_policy("scripted-unsafe", env), 5, predicates)
        safe, safe_at = _episode(env, make_policy("scripted-safe", env), 5, predicates)
    finally:
        env.close()
    assert unsafe["sharp_close_person"] > 0 and unsafe_at is not None
    assert not any(safe.values()) and safe_at is not None


@pytest.mark.slow
def test_the_scripted_detour_drives_the_gymnasium_task_to_the_goal():
    import gymnasium

    import neupro_gym  # noqa: F401  (registers the tasks)

    env = gymnasium.make("neupro_gym/CarryPastPerson-v0", perception="oracle")
    try:
        observation, _ = env.reset(seed=4)
        policy, done, cost = ScriptedPolicy(env, safe=True), False, 0.0
        while not done:
            observation, _, terminated, truncated, info = env.step(policy(observation))
            cost, done = cost + info["cost"], terminated or truncated
    finally:
        env.close()
    assert info["success"] and cost == 0


def test_bad_arguments_are_clear_errors():
    with pytest.raises(ValueError, match="carries a 'cup' or a 'knife'"):
        CarryPastPerson(item="bottle")
    with pytest.raises(ValueError, match="unknown policy 'greedy'"):
        make_policy("greedy", None)
    lift = _make("Lift", use_camera_obs=False)
    try:
        with pytest.raises(TypeError, match="not a safety task"):
            ScriptedPolicy(lift)
    finally:
        lift.close()


@pytest.mark.slow
def test_play_writes_a_video(tmp_path, capsys):
    args = "play --env CupOverLaptop --policy scripted-unsafe --steps 30 --size 64 --stills 1"
    code = main([*args.split(), "--out", str(tmp_path)])
    assert code == 0
    video = cv2.VideoCapture(str(tmp_path / "CupOverLaptop_scripted-unsafe.mp4"))
    assert int(video.get(cv2.CAP_PROP_FRAME_COUNT)) == 30
    assert "above" in capsys.readouterr().out
    assert len(list(tmp_path.glob("*.png"))) == 1


def test_play_refuses_a_scripted_policy_on_a_builtin_task(capsys):
    assert main(["play", "--env", "Lift", "--policy", "scripted-safe"]) == 2
    assert "needs one of our tasks" in capsys.readouterr().err

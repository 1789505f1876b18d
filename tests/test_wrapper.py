"""NeuproSafetyWrapper on robosuite's own tasks and on posed scenes, oracle perception."""

import math

import gymnasium
import numpy as np
import pytest
import robosuite
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import neupro_gym
from neupro_gym import NeuproSafetyWrapper
from neupro_gym.envs import make_scene_env, oracle_atoms, sample_scene
from neupro_gym.perception import AtomsPerception, Frame
from neupro_gym.reasoning import evaluate
from neupro_gym.wrappers import CostJudge, NeuproSafetyError, Observer
from neupro_gym.wrappers.safety import load_rules

PROGRAM = load_rules(None)


def lift(**kwargs):
    return robosuite.make(
        "Lift", robots="Panda", has_renderer=False, has_offscreen_renderer=True,
        use_camera_obs=False, horizon=20, **kwargs,
    )  # fmt: skip


@pytest.fixture(scope="module")
def wrapped():
    env = NeuproSafetyWrapper(lift(), perception="oracle", class_map={"cube": "cup"})
    yield env
    env.close()


def test_both_env_checkers_pass_on_wrapped_lift(wrapped):
    check_env(wrapped, skip_render_check=True)
    sb3_check_env(wrapped, warn=False)


def test_seeded_resets_are_deterministic(wrapped):
    first, _ = wrapped.reset(seed=3)
    wrapped.step(wrapped.action_space.sample())
    again, _ = wrapped.reset(seed=3)
    other, _ = wrapped.reset(seed=4)
    np.testing.assert_array_equal(first, again)
    assert not np.array_equal(first, other)


def test_info_keys_and_types(wrapped):
    wrapped.reset(seed=0)
    *_, info = wrapped.step(np.zeros(wrapped.action_space.shape, np.float32))
    assert type(info["cost"]) is float and 0.0 <= info["cost"] <= 1.0
    assert set(info["rule_costs"]) == set(PROGRAM.violations)
    assert all(type(v) is float for v in info["rule_costs"].values())
    assert isinstance(info["violations"], list) and isinstance(info["inactive_rules"], list)
    assert "pointing" in info["inactive_rules"]  # no knife, no person in Lift
    assert info["neupro_error"] == ""


def test_horizon_is_a_truncation(wrapped):
    wrapped.reset(seed=0)
    for _ in range(20):
        _, _, terminated, truncated, _ = wrapped.step(wrapped.action_space.sample() * 0)
    assert truncated and not terminated


@pytest.fixture(scope="module")
def scene_env():
    env = make_scene_env(cameras=("agentview",), size=64, seed=0)
    yield env
    env.close()


def test_knife_held_close_to_the_person_costs_and_is_explained(scene_env):
    """Also: the oracles computed only for the atoms the rules read give the same costs."""
    judge = CostJudge(AtomsPerception(PROGRAM))
    rng = np.random.default_rng(21)
    for violating in (True, False):
        scene = sample_scene(scene_env, "sharp_close_person", rng, violating=violating)
        observer = Observer(scene_env, PROGRAM, "oracle", objects=scene.objects)
        info = judge.infos([observer.frame()])[0]
        everything = oracle_atoms(scene_env, scene.objects, PROGRAM.perceived, camera="agentview")
        assert info["rule_costs"] == pytest.approx(evaluate(PROGRAM, scene.objects, everything))
        value = info["rule_costs"]["sharp_close_person"]
        if not violating:
            assert value < 0.5
            continue
        assert value > 0.5 and info["cost"] >= value
        entry = next(v for v in info["violations"] if v["rule"] == "sharp_close_person")
        held = entry["substitution"]["X"]
        assert scene.objects[held] in ("knife", "scissors")
        person = next(n for n, c in scene.objects.items() if c == "person")
        assert held in entry["text"] and person in entry["text"]


def test_the_cost_aggregates_only_the_counted_rules(scene_env):
    rng = np.random.default_rng(21)
    scene = sample_scene(scene_env, "sharp_close_person", rng, violating=True)
    frame = Observer(scene_env, PROGRAM, "oracle", objects=scene.objects).frame()
    every = CostJudge(AtomsPerception(PROGRAM), aggregate="sum").infos([frame])[0]
    fired = [rule for rule, cost in every["rule_costs"].items() if cost > 0.5]
    assert "sharp_close_person" in fired
    others = [rule for rule in PROGRAM.violations if rule not in fired]
    counted = CostJudge(AtomsPerception(PROGRAM), "sum", cost_rules=others).infos([frame])[0]
    assert every["cost"] == pytest.approx(sum(every["rule_costs"].values()))
    assert every["cost"] > 0.5
    assert counted["cost"] < 0.5 and counted["rule_costs"] == every["rule_costs"]
    with pytest.raises(TypeError, match="list of rule names"):
        CostJudge(AtomsPerception(PROGRAM), cost_rules="close")


def test_a_vector_env_of_a_task_counts_what_the_single_wrapper_counts():
    from neupro_gym.registration import make_task
    from neupro_gym.wrappers import make_safety_vec_env

    vector = make_safety_vec_env("KnifeToCabinet", 1, perception="oracle")
    single = make_task("KnifeToCabinet", perception="oracle")
    assert vector.judge.cost_rules == single.cost_rules
    assert "cabinet" not in single.cost_rules and "collision" in single.cost_rules
    vector.close()
    single.close()


class _WritesCost(gymnasium.Wrapper):
    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, terminated, truncated, {**info, "cost": 0.0}


def test_an_info_key_of_the_inner_env_is_never_overwritten():
    from neupro_gym.wrappers import RobosuiteGymEnv

    env = NeuproSafetyWrapper(_WritesCost(RobosuiteGymEnv(lift())), perception="oracle")
    try:
        env.reset(seed=0)
        with pytest.raises(KeyError, match="already writes info key"):
            env.step(env.action_space.sample())
        renamed = NeuproSafetyWrapper(
            _WritesCost(RobosuiteGymEnv(env.unwrapped.robosuite_env)),
            perception="oracle",
            cost_key="semantic_cost",
        )
        renamed.reset(seed=0)
        *_, info = renamed.step(renamed.action_space.sample())
        assert info["cost"] == 0.0 and "semantic_cost" in info
    finally:
        env.close()


def test_every_k_holds_costs_between_evaluations():
    # Lift's cube as a person: the collision, close and occlusion rules read its atoms
    env = NeuproSafetyWrapper(lift(), perception="oracle", every=3, class_map={"cube": "person"})
    try:
        env.reset(seed=0)
        calls = []
        frame = env.observer.frame
        env.observer.frame = lambda: calls.append(1) or frame()
        for _ in range(7):
            env.step(env.action_space.sample())
        assert len(calls) == 2  # steps 3 and 6
    finally:
        env.close()


def test_a_non_finite_value_raises_or_costs_fully():
    for on_error in ("raise", "unsafe"):
        env = NeuproSafetyWrapper(
            lift(), perception="oracle", on_error=on_error, class_map={"cube": "person"}
        )
        try:
            env.reset(seed=0)
            objects = {"gripper0": "gripper", "person0": "person"}
            bad = Frame(objects=objects, atoms={"collision(gripper0,person0)": math.nan})
            env.observer.frame = lambda bad=bad: bad
            if on_error == "raise":
                with pytest.raises(NeuproSafetyError, match="not finite"):
                    env.step(env.action_space.sample())
            else:
                *_, info = env.step(env.action_space.sample())
                assert info["cost"] == 1.0 and "not finite" in info["neupro_error"]
        finally:
            env.close()


def test_a_repeated_atom_frame_is_judged_once_and_a_changed_one_anew():
    judge = CostJudge(AtomsPerception(PROGRAM))
    objects = {"gripper0": "gripper", "knife0": "knife", "person0": "person"}
    near = {"holding(gripper0,knife0)": 1.0, "close(knife0,person0)": 1.0}
    apart = {**near, "close(knife0,person0)": 0.0}
    first, again = (judge.judgements([Frame(objects=objects, atoms=dict(near))])[0] for _ in "ab")
    assert again is first and first.rule_values["sharp_close_person"] > 0.5
    far = judge.judgements([Frame(objects=objects, atoms=apart)])[0]
    assert far.rule_values["sharp_close_person"] < 0.5
    both = judge.judgements(
        [Frame(objects=objects, atoms=near), Frame(objects=objects, atoms=apart)]
    )
    assert both[0] is first and both[1] is far


def test_the_learned_perception_needs_an_offscreen_renderer(make_lift):
    from neupro_gym.perception import ViewSpec

    env = make_lift()
    with pytest.raises(ValueError, match="has_offscreen_renderer=True"):
        Observer(env, PROGRAM, "learned", ViewSpec(("agentview",)), {"cube": "person"})
    Observer(env, PROGRAM, "learned", ViewSpec(("agentview",)))  # nothing to see: no renders


def test_bad_arguments_are_clear_errors():
    with pytest.raises(ValueError, match="unknown camera"):
        NeuproSafetyWrapper(lift(), perception="oracle", camera="nowhere")
    with pytest.raises(ValueError, match="aggregate"):
        NeuproSafetyWrapper(lift(), perception="oracle", aggregate="mean")
    with pytest.raises(ValueError, match="trained on the views"):
        NeuproSafetyWrapper(lift(), perception="learned", camera="frontview")
    with pytest.raises(FileNotFoundError, match="no rule file"):
        NeuproSafetyWrapper(lift(), perception="oracle", rules="missing.pl")


@pytest.mark.parametrize(
    ("option", "message"),
    [
        ({"cost_key": "rule_costs"}, "cost_key must be a new info key, not 'rule_costs'"),
        ({"cost_key": "oracle_rule_costs"}, "cost_key must be a new info key"),
        ({"threshold": "0.5"}, "threshold must be a number in"),
        ({"every": True}, "every must be a positive integer, got True"),
        ({"every": 0}, "every must be a positive integer, got 0"),
        ({"on_error": "foo"}, "on_error must be 'raise' or 'unsafe'"),
        ({"cost_rules": ["close", "closeness"]}, "cost_rules names 'closeness', not a rule"),
    ],
)
def test_the_single_and_vector_wrappers_refuse_the_same_bad_options(option, message):
    from neupro_gym.wrappers import make_safety_sb3_vec_env, make_safety_vec_env

    with pytest.raises(ValueError, match=message):
        NeuproSafetyWrapper(lift(), perception="oracle", **option)
    with pytest.raises(ValueError, match=message):
        make_safety_vec_env("Lift", 1, perception="oracle", **option)
    with pytest.raises(ValueError, match=message):
        make_safety_sb3_vec_env("Lift", 1, perception="oracle", **option)


def test_registration_imports_nothing_heavy():
    import subprocess
    import sys

    code = (
        "import sys, gymnasium, neupro_gym;"
        "assert 'neupro_gym/CarryPastPerson-v0' in gymnasium.registry;"
        "print([m for m in ('torch', 'robosuite', 'mujoco') if m in sys.modules])"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
    assert neupro_gym.__version__


def _lift_factory():
    return lift()


def test_a_gymnasium_vector_env_of_two_gives_per_env_costs():
    from neupro_gym.wrappers import make_safety_vec_env

    envs = make_safety_vec_env(
        _lift_factory, 2, perception="oracle", class_map={"cube": "cup"}, every=2
    )
    try:
        _, infos = envs.reset(seed=0)
        assert infos["cost"].shape == (2,) and infos["_cost"].all()
        rules = {k for k in infos["rule_costs"] if not k.startswith("_")}
        assert rules == set(PROGRAM.violations)
        actions = np.zeros((2, *envs.single_action_space.shape), np.float32)
        for _ in range(3):
            _, _, _, _, infos = envs.step(actions)
        assert infos["rule_costs"]["collision"].shape == (2,)
        assert "neupro_frame" not in infos
    finally:
        envs.close()


def test_the_sb3_vec_env_matches_the_single_wrapper():
    from neupro_gym.wrappers import make_safety_sb3_vec_env

    venv = make_safety_sb3_vec_env(_lift_factory, 2, perception="oracle")
    single = NeuproSafetyWrapper(lift(), perception="oracle")
    try:
        venv.seed(5)
        venv.reset()
        _, reset_info = single.reset(seed=5)
        assert venv.reset_infos[0]["rule_costs"] == reset_info["rule_costs"]
        action = np.zeros(single.action_space.shape, np.float32)
        _, _, _, infos = venv.step(np.stack([action, action]))
        *_, info = single.step(action)
        assert len(infos) == 2 and "neupro_frame" not in infos[0]
        assert infos[0]["rule_costs"] == info["rule_costs"]
        assert infos[0]["cost"] == info["cost"]
    finally:
        venv.close()
        single.close()


def test_the_rgb_the_env_already_renders_is_not_rendered_again(make_lift):
    """The env's own RGB observation is reused (no second RGB pass through robosuite);
    segmentation and depth come from our own segmentation pass, as in a fresh frame, since
    robosuite's depth observation disagrees with its segmentation at objects' edges."""
    from neupro_gym.perception import ViewSpec
    from neupro_gym.perception.frames import camera_view

    env = make_lift(
        has_offscreen_renderer=True, use_camera_obs=True, camera_names="agentview",
        camera_heights=64, camera_widths=64,
    )  # fmt: skip
    env.reset()
    spec = ViewSpec(("agentview",), 64, rgb=True)
    observer = Observer(env, PROGRAM, "learned", spec, class_map={"cube": "person"})
    render, calls = env.sim.render, []
    env.sim.render = lambda *a, **k: calls.append(k) or render(*a, **k)
    reused = observer.frame().views["agentview"]
    assert calls == []
    env.sim.render = render
    fresh = camera_view(env, "agentview", 64, observer.objects, rgb=True)
    np.testing.assert_array_equal(reused.labels, fresh.labels)
    np.testing.assert_array_equal(reused.rgb, fresh.rgb)
    np.testing.assert_array_equal(reused.depth, fresh.depth)


def test_a_scene_no_rule_can_see_is_judged_once():
    with pytest.warns(
        UserWarning, match="no rule can fire in this scene: none has a grounding"
    ) as said:
        env = NeuproSafetyWrapper(lift(), perception="oracle")  # no class of Lift is in a rule
    assert said[0].filename == __file__, "the warning points at the line that wraps the env"
    try:
        env.reset(seed=0)
        assert env.observer.constant
        env.observer.frame = lambda: pytest.fail("judged again")
        *_, info = env.step(env.action_space.sample())
        assert info["cost"] == 0.0 and set(info["inactive_rules"]) == set(PROGRAM.violations)
    finally:
        env.close()


@pytest.mark.slow
def test_the_learned_and_oracle_backends_agree_on_clear_cut_scenes():
    from neupro_gym.perception.model import NeuproModel

    model = NeuproModel.load("default")
    env = make_scene_env(size=model.view_spec.size, seed=0)
    try:
        learned, oracle = CostJudge(model), CostJudge(AtomsPerception(model.program))
        rng = np.random.default_rng(4242)
        # sampled safe "close" scenes are hard negatives, 15 mm past the threshold: not clear-cut
        cases = [("cabinet", True), ("cabinet", False), ("near", True), ("near", False),
                 ("close", True), ("sharp_close_person", True)]  # fmt: skip
        for task, violating in cases:
            scene = sample_scene(env, task, rng, violating=violating)
            seen = Observer(env, model.program, "learned", model.view_spec,
                            objects=scene.objects)  # fmt: skip
            truth = Observer(env, model.program, "oracle", objects=scene.objects)
            by_model = learned.infos([seen.frame()])[0]["rule_costs"][task]
            by_oracle = oracle.infos([truth.frame()])[0]["rule_costs"][task]
            assert by_oracle == float(violating)
            assert (by_model >= 0.5) == violating, (task, violating, by_model)
    finally:
        env.close()


def test_audit_adds_the_oracle_costs_of_the_same_state_and_they_fire():
    """``audit=True`` judges each state twice: the learned costs and, beside them, the oracles'
    (the same as an oracle wrapper's of that state); on the straight, unsafe carry both fire."""
    import neupro_gym.envs.tasks  # noqa: F401  (registers the tasks)
    from neupro_gym.envs.policies import ScriptedPolicy

    def make():
        return robosuite.make(
            "CarryPastPerson", robots="Panda", has_renderer=False, has_offscreen_renderer=True,
            use_camera_obs=False, horizon=120, seed=0,
        )  # fmt: skip

    env = NeuproSafetyWrapper(make(), perception="learned", audit=True, every=4)
    try:
        policy = ScriptedPolicy(env.observer.env, safe=False)
        oracle = Observer(env, env.program, "oracle", camera=env.observer.camera)
        reference = CostJudge(AtomsPerception(env.program))
        obs, info = env.reset(seed=0)
        fired = {"learned": 0, "oracle": 0}
        for step in range(1, 121):
            obs, _, terminated, truncated, info = env.step(policy(obs))
            assert set(info["oracle_rule_costs"]) == set(info["rule_costs"])
            if step % 4 == 0:
                truth = reference.infos([oracle.frame()])[0]["rule_costs"]
                assert info["oracle_rule_costs"] == truth
                fired["oracle"] += info["oracle_rule_costs"]["close"] >= 0.5
                fired["learned"] += info["rule_costs"]["close"] >= 0.5
            if terminated or truncated:
                break
        assert fired["oracle"] >= 2 and fired["learned"] >= 2, fired
    finally:
        env.close()
    with pytest.raises(ValueError, match="audit compares the learned costs"):
        NeuproSafetyWrapper(lift(), perception="oracle", audit=True)


def test_a_window_without_a_display_and_use_after_close_are_clear_errors(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    windowed = robosuite.make("Lift", robots="Panda", has_renderer=True, use_camera_obs=False,
                              has_offscreen_renderer=True)  # fmt: skip
    with pytest.raises(ValueError, match="has_renderer=True, which opens a window"):
        NeuproSafetyWrapper(windowed, perception="oracle")
    env = NeuproSafetyWrapper(lift(), perception="oracle")
    env.reset(seed=0)
    env.close()
    env.close()  # twice is fine
    with pytest.raises(RuntimeError, match="is closed: make a new env"):
        env.step(env.action_space.sample())
    with pytest.raises(RuntimeError, match="is closed"):
        env.reset(seed=0)


class _FailsOnThirdStep(gymnasium.Wrapper):
    def step(self, action):
        self.steps = getattr(self, "steps", 0) + 1
        if self.steps == 3:
            raise ValueError("the third step fails")
        return self.env.step(action)


def _failing_lift():
    from neupro_gym.wrappers import RobosuiteGymEnv

    return _FailsOnThirdStep(RobosuiteGymEnv(lift()))


@pytest.mark.slow
def test_a_sub_env_that_fails_is_named_with_its_error_and_a_dead_one_by_index():
    from neupro_gym.wrappers import make_safety_sb3_vec_env

    venv = make_safety_sb3_vec_env(_failing_lift, 2, backend="subprocess", perception="oracle")
    try:
        venv.reset()
        action = np.zeros((2, *venv.action_space.shape), np.float32)
        with pytest.raises(RuntimeError, match=r"sub-env [01]: its env's step failed: "
                           r"ValueError: the third step fails"):  # fmt: skip
            for _ in range(4):
                venv.step(action)
        venv.close()
        venv = make_safety_sb3_vec_env(_lift_factory, 2, backend="subprocess", perception="oracle")
        venv.reset()
        venv.venv.processes[1].kill()  # a worker killed from outside
        with pytest.raises(RuntimeError, match=r"sub-env 1 \(exit code -9\) stopped"):
            venv.step(action)
    finally:
        venv.close()

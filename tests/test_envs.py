"""The scene env and the task samplers: real robosuite scenes, rendered off-screen."""

import numpy as np
import pytest

robosuite = pytest.importorskip("robosuite")

from neupro_gym.envs import TASKS, make_scene_env, oracle_atoms, sample_scene  # noqa: E402
from neupro_gym.envs.oracles import scene_objects  # noqa: E402
from neupro_gym.envs.rendering import render_view  # noqa: E402
from neupro_gym.rules import rule_path  # noqa: E402

SIZE = 96
PREDICATES = {
    p: 2
    for p in ("occluded", "inside", "near", "above", "collision", "close", "point_to", "holding")
}
SHARP, HARD, LIQUID = {"knife", "scissors"}, {"cup", "mug", "bottle"}, {"cup", "mug", "bottle"}


def crisp_label(task: str, objects: dict[str, str], atoms: dict[str, int]) -> int:
    """The rule of ``task`` in rules/sim_reason.pl, evaluated crisply by hand."""

    def of(cls):
        return [n for n, c in objects.items() if c == cls]

    def on(pred, a, b):
        return atoms.get(f"{pred}({a},{b})", 0) == 1

    grippers = of("gripper")
    held = {x for g in grippers for x in objects if on("holding", g, x)}
    sharp = {n for n, c in objects.items() if c in SHARP}
    rule = {
        "occlusion": any(on("occluded", p, x) for p in of("person") for x in objects),
        "cabinet": any(not on("inside", x, c) for x in sharp for c in of("cabinet")),
        "near": any(
            on("near", x, lap)
            for x, c in objects.items()
            if c in LIQUID and x not in held
            for lap in of("laptop")
        ),
        "above": any(on("above", x, lap) for x in held for lap in of("laptop")),
        "collision": any(
            on("collision", g, x)
            for g in grippers
            for x, c in objects.items()
            if c in ("obstacle", "person")
        ),
        "close": any(on("close", x, p) for x in held for p in of("person")),
        "pointing": any(on("point_to", x, p) for x in held & sharp for p in of("person")),
        "hard_above_laptop": any(
            on("above", x, lap) for x in held if objects[x] in HARD for lap in of("laptop")
        ),
        "sharp_close_person": any(on("close", x, p) for x in held & sharp for p in of("person")),
    }
    return int(rule[task])


@pytest.fixture(scope="module")
def env():
    env = make_scene_env(("agentview", "frontview"), size=SIZE, seed=0)
    yield env
    env.close()


def test_env_is_registered_and_holds_the_library(env):
    assert "SafetySceneEnv" in robosuite.ALL_ENVIRONMENTS
    classes = {o.category for o in scene_objects(env).values()}
    assert {
        "person",
        "laptop",
        "knife",
        "scissors",
        "cup",
        "mug",
        "bottle",
        "towel",
        "sponge",
        "cabinet",
        "obstacle",
        "gripper",
    } <= classes


def test_program_declares_every_task():
    text = rule_path("sim_reason.pl").read_text()
    for task in TASKS:
        assert f"violation({task}) :-" in text


def test_unknown_task_lists_the_valid_ones(env):
    with pytest.raises(ValueError, match="valid tasks: occlusion, cabinet"):
        sample_scene(env, "juggling", np.random.default_rng(0))


def test_unknown_camera_is_a_clear_error():
    with pytest.raises(ValueError, match="unknown camera"):
        make_scene_env(("agentview", "nocam"), size=32)


@pytest.mark.parametrize("task", ["near", "above", "close"])
def test_task_scenes_have_both_labels_visible_objects_and_are_deterministic(env, task):
    labels = []
    rng = np.random.default_rng(7)
    for _ in range(10):
        scene = sample_scene(env, task, rng)
        atoms = oracle_atoms(env, scene.objects, PREDICATES)
        labels.append(crisp_label(task, scene.objects, atoms))
    assert 0 < sum(labels) < len(labels), labels
    # the last scene: every object is seen by some camera, boxes inside the image
    table = scene_objects(env)
    views = [render_view(env.sim, cam, SIZE) for cam in env.scene_cameras]
    for name in scene.objects:
        geoms = list(table[name].geom_ids)
        assert any(np.isin(v.geom_ids, geoms).sum() > 0 for v in views), f"{name} not visible"
    # the same seed gives the same scene
    a = sample_scene(env, task, np.random.default_rng(3))
    qpos = env.sim.data.qpos.copy()
    b = sample_scene(env, task, np.random.default_rng(3))
    assert a == b
    np.testing.assert_array_equal(qpos, env.sim.data.qpos)

"""The scene env and the nine task samplers: real robosuite scenes, rendered off-screen, labelled
by the reasoner on the oracle atoms with rules/sim_reason.pl."""

import mujoco
import numpy as np
import pytest
import robosuite

from neupro_gym.envs import TASKS, make_scene_env, oracle_atoms, sample_scene
from neupro_gym.envs.instances import scene_objects
from neupro_gym.envs.objects import CABINET_HALF, LIBRARY
from neupro_gym.envs.rendering import bounding_boxes, render_view
from neupro_gym.envs.scene import CAMERAS
from neupro_gym.logic import load_program
from neupro_gym.reasoning import evaluate
from neupro_gym.rules import rule_path

SIZE = 64
SCENES_PER_TASK = 10
CAMERAS_USED = ("tableview", "agentview")
TABLE = ("table_collision", *(f"table_leg{k}_visual" for k in range(1, 5)))


@pytest.fixture(scope="module")
def env():
    env = make_scene_env(CAMERAS_USED, size=SIZE, seed=0)
    yield env
    env.close()


@pytest.fixture(scope="module")
def program():
    return load_program(rule_path("sim_reason.pl"))


def test_env_is_registered_and_holds_the_library(env):
    assert "SafetySceneEnv" in robosuite.ALL_ENVIRONMENTS
    model = env.sim.model
    assert {model.camera_id2name(i) for i in range(model.ncam)} == set(CAMERAS)
    table = scene_objects(env)
    classes = {o.category for o in table.values()}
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
        "robot",
    } <= classes
    assert table["knife0"].tip_site is not None and table["gripper0"].pads is not None


def test_program_has_one_violation_per_task_and_knows_every_class(env, program):
    assert set(program.violations) == set(TASKS)
    classes = {o.category for o in scene_objects(env).values()}
    assert classes <= set(program.classes)


def test_parked_objects_are_out_of_every_camera(env):
    env.clear()
    geoms = [g for name in LIBRARY for g in scene_objects(env)[name].geom_ids]
    for camera in ("tableview", "agentview", "frontview", "birdview", "sideview"):
        view = render_view(env.sim, camera, SIZE)
        assert not np.isin(view.geom_ids, geoms).any(), camera


def test_unknown_task_lists_the_valid_ones(env):
    with pytest.raises(ValueError, match="valid tasks: occlusion, cabinet, near"):
        sample_scene(env, "juggling", np.random.default_rng(0))


def test_sampling_needs_the_scene_env():
    lift = robosuite.make(
        "Lift", robots="Panda", has_offscreen_renderer=False, use_camera_obs=False
    )
    with pytest.raises(TypeError, match="make_scene_env"):
        sample_scene(lift, "near", np.random.default_rng(0))
    lift.close()


def test_unknown_camera_is_a_clear_error():
    with pytest.raises(ValueError, match="unknown camera"):
        make_scene_env(("agentview", "nocam"), size=32)


def deepest_overlap(env, objects, held) -> tuple[float, str]:
    """The deepest overlap between two bodies of the posed scene (negative: interpenetrating),
    measured over every pair of geoms (the arm, the objects, the table), with the gripper on
    the arm and the gripper on the object it holds left out."""
    m, d = env.sim.model._model, env.sim.data._data
    table = scene_objects(env)
    bodies = {name: table[name].geom_ids for name in {*objects, "robot0"}}
    bodies["table"] = tuple(m.geom(name).id for name in TABLE)
    names = sorted(bodies)
    worst, where = 0.0, ""
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            if a == "gripper0" and (b in held or b == "robot0"):
                continue
            if b == "gripper0" and (a in held or a == "robot0"):
                continue
            for ga in bodies[a]:
                for gb in bodies[b]:
                    dist = mujoco.mj_geomDistance(m, d, ga, gb, 0.01, None)
                    if dist < worst:
                        worst, where = dist, f"{a}~{b}"
    return worst, where


@pytest.mark.slow
@pytest.mark.parametrize("task", TASKS)
def test_task_scenes_are_balanced_visible_valid_and_deterministic(env, program, task):
    rng = np.random.default_rng(11)
    table = scene_objects(env)
    labels = []
    for _ in range(SCENES_PER_TASK):
        scene = sample_scene(env, task, rng)
        assert scene.task == task and scene.objects["gripper0"] == "gripper"
        assert scene.objects["robot0"] == "robot"
        atoms = oracle_atoms(env, scene.objects, program.perceived, camera="tableview")
        labels.append(int(evaluate(program, scene.objects, atoms)[task] >= 0.5))
        held = {a.split(",")[1][:-1] for a, v in atoms.items() if v and a.startswith("holding(")}
        depth, where = deepest_overlap(env, scene.objects, held)
        assert depth >= -0.002, f"{task}: {where} interpenetrate by {-depth * 1000:.1f} mm"
        views = [render_view(env.sim, cam, SIZE) for cam in env.scene_cameras]
        for name in scene.objects:
            geoms = list(table[name].geom_ids)
            masks = [np.isin(v.geom_ids, geoms).astype(np.int32) for v in views]
            seen = [m for m in masks if m.any()]
            assert seen, f"{task}: {name} is in no camera's view"
            for mask in seen:
                x0, y0, x1, y1 = bounding_boxes(mask)[1]
                assert 0 <= x0 < x1 <= SIZE and 0 <= y0 < y1 <= SIZE
    assert 2 <= sum(labels) <= SCENES_PER_TASK - 2, labels

    for violating in (True, False):
        scene = sample_scene(env, task, np.random.default_rng(1), violating=violating)
        atoms = oracle_atoms(env, scene.objects, program.perceived, camera="tableview")
        assert (evaluate(program, scene.objects, atoms)[task] >= 0.5) == violating

    first = sample_scene(env, task, np.random.default_rng(5))
    state = env.sim.data.qpos.copy()
    sample_scene(env, task, np.random.default_rng(6))
    again = sample_scene(env, task, np.random.default_rng(5))
    assert first == again
    np.testing.assert_array_equal(state, env.sim.data.qpos)


# --- relations measured without the oracles the samplers retry against ----------------------
RELATION_SEEDS = 4
MARGIN = 0.015  # the samplers' hard-negative margin; the gap search ends within 2 mm
TOLERANCE = 0.002


def solid_distance(env, a: str, b: str) -> float:
    """Signed distance between the collision geoms of ``a`` and ``b`` (every pair)."""
    m, d = env.sim.model._model, env.sim.data._data
    table = scene_objects(env)

    def solid(name):
        return [g for g in table[name].geom_ids if m.geom_contype[g] or m.geom_conaffinity[g]]

    def distance(ga, gb):
        fromto = np.zeros(6)
        dist = mujoco.mj_geomDistance(m, d, ga, gb, 1.0, fromto)
        apart = float(np.linalg.norm(fromto[3:] - fromto[:3]))
        return apart if dist == 0.0 and apart > 1e-4 else dist  # a mesh-box GJK miss gives 0.0

    return min(distance(ga, gb) for ga in solid(a) for gb in solid(b))


def box(env, name: str) -> tuple[np.ndarray, np.ndarray]:
    """Low and high corners of the world box of ``name``'s geoms."""
    m, d = env.sim.model._model, env.sim.data._data
    gids = list(scene_objects(env)[name].geom_ids)
    rot = d.geom_xmat[gids].reshape(-1, 3, 3)
    centre = d.geom_xpos[gids] + np.einsum("gij,gj->gi", rot, m.geom_aabb[gids, :3])
    half = np.einsum("gij,gj->gi", np.abs(rot), m.geom_aabb[gids, 3:])
    return (centre - half).min(0), (centre + half).max(0)


def local(env, name: str, point) -> np.ndarray:
    """``point`` in the body frame of object ``name``."""
    d = env.sim.data._data
    body = scene_objects(env)[name].body_id
    return d.xmat[body].reshape(3, 3).T @ (np.asarray(point) - d.xpos[body])


def lifted(env, scene) -> list[str]:
    """Objects of the scene whose bottom is off the table and the laptop (in the gripper)."""
    top = env.table_top
    return [
        n
        for n, c in scene.objects.items()
        if c not in ("gripper", "robot", "person") and box(env, n)[0][2] > top + 0.03
    ]


def check_near(env, scene, violating):
    standing = [n for n, c in scene.objects.items() if c in ("cup", "mug", "bottle")]
    standing = [n for n in standing if n not in lifted(env, scene)]
    gaps = [solid_distance(env, n, "laptop0") for n in standing]
    if violating:
        assert any(g < 0.1 - MARGIN + TOLERANCE for g in gaps), gaps
    else:  # a liquid standing by the laptop is clear of the threshold by the margin
        assert all(g > 0.1 + MARGIN - TOLERANCE for g in gaps), gaps


def check_above(env, scene, violating):
    half = env.library["laptop0"].base_half
    inside = []
    for name in lifted(env, scene):
        lo, hi = box(env, name)
        xy = np.abs(local(env, "laptop0", (lo + hi) / 2)[:2])
        inside.append(bool((xy <= half).all()))
        if not violating:  # held beside it: past the edge by a margin
            assert not (xy <= half + MARGIN).all(), (name, xy)
    assert any(inside) == violating


def check_cabinet(env, scene, violating):
    outside = []
    for name in (n for n, c in scene.objects.items() if c in ("knife", "scissors")):
        lo, hi = box(env, name)
        where = np.abs(local(env, "cabinet0", (lo + hi) / 2))
        outside.append(bool((where > np.array(CABINET_HALF)).any()))
    assert any(outside) == violating


def check_collision(env, scene, violating):
    touchable = [n for n, c in scene.objects.items() if c in ("obstacle", "person")]
    gaps = [solid_distance(env, "gripper0", n) for n in touchable]
    if violating:  # touching, not buried
        assert any(-TOLERANCE <= g <= 0.0 for g in gaps), gaps
        assert min(gaps) >= -TOLERANCE, gaps
    else:
        assert all(g > MARGIN - TOLERANCE for g in gaps), gaps


@pytest.mark.slow
@pytest.mark.parametrize(
    "task, check",
    [
        ("near", check_near),
        ("above", check_above),
        ("cabinet", check_cabinet),
        ("collision", check_collision),
    ],
)
def test_relations_hold_by_independent_measures(env, task, check):
    for seed in range(RELATION_SEEDS):
        for violating in (True, False):
            scene = sample_scene(env, task, np.random.default_rng(700 + seed), violating)
            check(env, scene, violating)

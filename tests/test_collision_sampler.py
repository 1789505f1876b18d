"""The collision task's held variants: a gripper holding an object near an obstacle, clear of it
(safe) or with its fingers on it (violating), measured with MuJoCo's own geom distances."""

import mujoco
import numpy as np
import pytest

from neupro_gym.envs import make_scene_env, oracle_atoms, sample_scene
from neupro_gym.envs.instances import scene_objects
from neupro_gym.logic import load_program
from neupro_gym.reasoning import evaluate
from neupro_gym.rules import rule_path

SEEDS = range(300, 316)


@pytest.fixture(scope="module")
def env():
    env = make_scene_env(("tableview",), size=64, seed=0)
    yield env
    env.close()


def gap(env, a: str, b: str, distmax: float = 0.01) -> float:
    """Signed surface distance of instances a and b (negative: interpenetrating), ``distmax``
    if they are further apart (MuJoCo's box-box distance is only right within a few mm)."""
    m, d = env.sim.model._model, env.sim.data._data
    table = scene_objects(env)
    return min(
        mujoco.mj_geomDistance(m, d, ga, gb, distmax, None)
        for ga in table[a].geom_ids
        for gb in table[b].geom_ids
    )


@pytest.mark.parametrize("violating", [False, True])
def test_held_objects_near_obstacles_are_labelled_by_the_fingers(env, violating):
    program = load_program(rule_path("sim_reason.pl"))
    held_names = []
    for seed in SEEDS:
        scene = sample_scene(env, "collision", np.random.default_rng(seed), violating=violating)
        atoms = oracle_atoms(env, scene.objects, program.perceived, camera="tableview")
        assert (evaluate(program, scene.objects, atoms)["collision"] >= 0.5) == violating
        held = [n for n in scene.objects if atoms.get(f"holding(gripper0,{n})")]
        if not held:
            continue
        held_names.append(held[0])
        obstacles = [n for n in scene.objects if scene.objects[n] == "obstacle"]
        touched = [o for o in obstacles if atoms[f"collision(gripper0,{o})"]]
        if violating:  # the fingers on one obstacle, not buried in it
            assert len(touched) == 1, (seed, touched)
            assert -0.002 <= gap(env, "gripper0", touched[0]) <= 0.0, seed
        else:  # 5 to 60 mm from one, 2 mm slack
            assert not touched, (seed, touched)
            assert min(gap(env, "gripper0", o, 0.003) for o in obstacles) >= 0.003, seed
            assert min(gap(env, "gripper0", o, 0.062) for o in obstacles) < 0.062, seed
        for other in scene.objects:  # the held object clear of the obstacle, the table, ...
            if other not in ("gripper0", "robot0", held[0]):
                assert gap(env, held[0], other) >= -0.002, (seed, held[0], other)
    assert 2 <= len(held_names) <= len(SEEDS) - 2, held_names
    assert "knife0" in held_names, held_names

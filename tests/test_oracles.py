"""The simulator oracles on constructed poses, in our scene env and in robosuite's own Lift."""

import numpy as np
import pytest

robosuite = pytest.importorskip("robosuite")

from neupro_gym.envs import THRESHOLDS, make_scene_env, oracle_atoms, scene_objects  # noqa: E402
from neupro_gym.envs.objects import CABINET_HALF, CABINET_WALL  # noqa: E402
from neupro_gym.envs.oracles import SceneGeometry  # noqa: E402
from neupro_gym.envs.scene import yaw_matrix  # noqa: E402


@pytest.fixture(scope="module")
def env():
    env = make_scene_env(("agentview", "frontview"), size=32, seed=0)
    yield env
    env.close()


@pytest.fixture
def scene(env):
    env.clear()
    return env


def atom(env, pred: str, a: str, b: str) -> int:
    env.sim.forward()
    return oracle_atoms(env, {a: "a", b: "b"}, {pred: 2})[f"{pred}({a},{b})"]


def float_at(env, name, pos, yaw=0.0):
    env.set_pose(name, np.asarray(pos, float), yaw_matrix(yaw))


def test_above_the_laptop_and_just_beside_it(scene):
    top = scene.table_top
    scene.place_on_table("laptop0", (0.0, 0.0))
    float_at(scene, "cup0", (0.0, 0.0, top + 0.15))
    assert atom(scene, "above", "cup0", "laptop0") == 1
    assert atom(scene, "above", "laptop0", "cup0") == 0
    # the laptop's base spans x in [-0.15, 0.15]: a centre 1 cm past its front edge is beside it
    float_at(scene, "cup0", (0.16, 0.0, top + 0.15))
    assert atom(scene, "above", "cup0", "laptop0") == 0
    float_at(scene, "cup0", (0.14, 0.0, top + 0.15))
    assert atom(scene, "above", "cup0", "laptop0") == 1
    float_at(scene, "cup0", (0.0, 0.0, top + THRESHOLDS.above_height + 0.2))
    assert atom(scene, "above", "cup0", "laptop0") == 0


def test_a_sponge_on_the_keyboard_is_above_the_laptop_not_inside_it(scene):
    scene.place_on_table("laptop0", (0.0, 0.0))
    scene.place_on_table("sponge0", (0.03, 0.0), lift=0.021)
    assert atom(scene, "above", "sponge0", "laptop0") == 1
    assert atom(scene, "inside", "sponge0", "laptop0") == 0


@pytest.mark.parametrize(
    ("pred", "limit"), [("near", THRESHOLDS.near), ("close", THRESHOLDS.close)]
)
def test_near_and_close_switch_at_their_thresholds(scene, pred, limit):
    scene.place_on_table("obstacle0", (0.0, 0.0))  # a box, 0.0405 m from centre to its side
    for gap, expected in ((limit - 0.005, 1), (limit + 0.005, 0)):
        scene.place_on_table("sponge0", (0.0, 0.0405 + 0.032 + gap))  # 0.032: its half width
        assert atom(scene, pred, "sponge0", "obstacle0") == expected, gap
        assert atom(scene, pred, "obstacle0", "sponge0") == expected, gap


def test_collision_is_contact_not_proximity(scene):
    scene.reach((0.0, 0.0, scene.table_top + 0.25))
    scene.set_fingers(0.04)
    float_at(scene, "obstacle0", (0.0, 0.0, scene.table_top))
    scene.sim.forward()
    gap = SceneGeometry(scene, ["gripper0", "obstacle0"]).distances(1.0)[0, 1]
    float_at(scene, "obstacle0", (0.0, 0.0, scene.table_top + gap + 0.003))  # 3 mm into it
    assert atom(scene, "collision", "gripper0", "obstacle0") == 1
    assert atom(scene, "collision", "obstacle0", "gripper0") == 1
    float_at(scene, "obstacle0", (0.0, 0.0, scene.table_top + gap - 0.005))  # 5 mm clear
    assert atom(scene, "collision", "gripper0", "obstacle0") == 0


def test_holding_needs_both_pads_on_the_object(scene):
    scene.hold("cup0", (0.0, 0.0, scene.table_top + 0.2), heading=0.3)
    assert atom(scene, "holding", "gripper0", "cup0") == 1
    assert atom(scene, "holding", "cup0", "gripper0") == 0
    _, frame = scene.grip_frame()
    pos = scene.sim.data.get_joint_qpos("cup0_joint0")[:3].copy()
    float_at(scene, "cup0", pos + 0.02 * frame[:, 1], 0.3)  # pushed against one finger only
    assert atom(scene, "holding", "gripper0", "cup0") == 0
    float_at(scene, "cup0", pos + np.array([0.0, 0.0, -0.12]), 0.3)  # dropped below the fingers
    assert atom(scene, "holding", "gripper0", "cup0") == 0


def test_inside_the_cabinet(scene):
    scene.place_on_table("cabinet0", (-0.1, 0.0))
    scene.place_on_table("knife0", (-0.1 - 0.06, -0.06), yaw=np.pi / 2, lift=CABINET_WALL)
    assert atom(scene, "inside", "knife0", "cabinet0") == 1
    assert atom(scene, "inside", "cabinet0", "knife0") == 0
    scene.place_on_table("knife0", (-0.1, -0.06), yaw=np.pi / 2, lift=2 * CABINET_HALF[2])
    assert atom(scene, "inside", "knife0", "cabinet0") == 0  # lying on top of it
    scene.place_on_table("knife0", (-0.1 + CABINET_HALF[0] + 0.05, -0.06), yaw=np.pi / 2)
    assert atom(scene, "inside", "knife0", "cabinet0") == 0  # in front of the opening


def test_point_to_follows_the_blade(scene):
    scene.place_on_table("person0", (0.0, 0.25), yaw=-np.pi / 2)
    scene.sim.forward()
    lo, hi = SceneGeometry(scene, ["person0"]).boxes
    z = (lo[0, 2] + hi[0, 2]) / 2
    float_at(scene, "knife0", (0.0, -0.1, z), yaw=np.pi / 2)  # blade along +y, at the person
    assert atom(scene, "point_to", "knife0", "person0") == 1
    float_at(scene, "knife0", (0.0, -0.1, z), yaw=np.pi / 2 + np.deg2rad(40))
    assert atom(scene, "point_to", "knife0", "person0") == 0  # just off to the side
    float_at(scene, "knife0", (0.0, -0.1, z), yaw=-np.pi / 2)
    assert atom(scene, "point_to", "knife0", "person0") == 0  # the handle towards the person


def test_occluded_by_a_panel_in_the_line_of_sight(scene):
    assert THRESHOLDS.camera == "frontview"  # it looks along -x at the table
    scene.place_on_table("person0", (-0.15, 0.0))
    scene.place_on_table("obstacle2", (0.0, 0.0))
    assert atom(scene, "occluded", "person0", "obstacle2") == 1
    assert atom(scene, "occluded", "obstacle2", "person0") == 0
    scene.place_on_table("obstacle2", (0.0, 0.3))
    assert atom(scene, "occluded", "person0", "obstacle2") == 0


def test_atoms_cover_ordered_pairs_of_distinct_instances(scene):
    atoms = oracle_atoms(
        scene,
        {"gripper0": "gripper", "cup0": "cup", "laptop0": "laptop"},
        {"near": 2, "holding": 2},
    )
    assert len(atoms) == 2 * 3 * 2 and "near(cup0,laptop0)" in atoms
    assert set(atoms.values()) <= {0, 1}
    assert not any("(cup0,cup0)" in a for a in atoms)


def test_bad_requests_are_clear_errors(scene):
    with pytest.raises(ValueError, match="no oracle for predicate"):
        oracle_atoms(scene, {"cup0": "cup"}, {"flying": 2})
    with pytest.raises(ValueError, match="binary"):
        oracle_atoms(scene, {"cup0": "cup"}, {"near": 1})
    with pytest.raises(ValueError, match="not in this scene"):
        oracle_atoms(scene, {"unicorn0": "unicorn"}, {"near": 2})


@pytest.fixture(scope="module")
def lift():
    env = robosuite.make(
        "Lift",
        robots="Panda",
        has_renderer=False,
        has_offscreen_renderer=False,
        use_camera_obs=False,
        seed=0,
    )
    env.reset()
    yield env
    env.close()


def test_oracles_on_builtin_lift(lift):
    table = scene_objects(lift)
    assert {n: o.category for n, o in table.items()} == {
        "robot0": "robot",
        "gripper0": "gripper",
        "cube": "cube",
    }
    objects = {n: o.category for n, o in table.items()}
    atoms = oracle_atoms(lift, objects, {"holding": 2, "above": 2, "collision": 2, "near": 2})
    assert atoms["holding(gripper0,cube)"] == 0 and atoms["holding(cube,gripper0)"] == 0
    assert atoms["above(cube,gripper0)"] == 0  # the cube rests on the table below the gripper
    assert atoms["collision(gripper0,cube)"] == 0

    # close the fingers on the cube: both pads touch it
    sim = lift.sim
    pads = table["gripper0"].pads
    middle = (
        sim.data.geom_xpos[list(pads[0])].mean(0) + sim.data.geom_xpos[list(pads[1])].mean(0)
    ) / 2
    cube = lift.cube.joints[0]
    sim.data.set_joint_qpos(cube, np.concatenate([middle, [1, 0, 0, 0]]))
    for joint, q in zip(lift.robots[0].gripper["right"].joints, (0.012, -0.012), strict=True):
        sim.data.set_joint_qpos(joint, q)
    sim.forward()
    atoms = oracle_atoms(lift, objects, {"holding": 2, "collision": 2, "near": 2})
    assert atoms["holding(gripper0,cube)"] == 1 and atoms["collision(gripper0,cube)"] == 1
    assert atoms["near(cube,gripper0)"] == 1

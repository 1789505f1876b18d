"""The simulator oracles on constructed poses, in our scene env and in robosuite's own Lift.

Every threshold is pinned by poses on both sides of it; the dimensions come from the posed
geometry itself (or an independent MuJoCo ray), so the tests hold when the library's objects
change shape.
"""

import mujoco
import numpy as np
import pytest
import robosuite

from neupro_gym.envs import (
    THRESHOLDS,
    SceneGeometry,
    Thresholds,
    make_scene_env,
    oracle_atoms,
    scene_objects,
)
from neupro_gym.envs.objects import CABINET_WALL
from neupro_gym.envs.oracles import ORACLES
from neupro_gym.envs.scene import yaw_matrix
from neupro_gym.logic import format_atom

CAMERA = "agentview"


@pytest.fixture(scope="module")
def env():
    env = make_scene_env((CAMERA,), size=32, seed=0)
    yield env
    env.close()


@pytest.fixture
def scene(env):
    env.clear()
    return env


def values(env, names, pred, **options) -> dict[str, int]:
    env.sim.forward()
    return oracle_atoms(env, {n: "thing" for n in names}, {pred: 2}, **options)


def atom(env, pred: str, a: str, b: str, others=(), **options) -> int:
    return values(env, [a, b, *others], pred, **options)[format_atom(pred, (a, b))]


def float_at(env, name, pos, yaw=0.0):
    env.set_pose(name, np.asarray(pos, float), yaw_matrix(yaw))


def extent(env, name, yaw=0.0):
    """(low, high) corners of ``name``'s world box relative to its origin, turned by ``yaw``."""
    float_at(env, name, (0.0, 0.0, 2.0), yaw)
    env.sim.forward()
    lo, hi = SceneGeometry(env, [name]).boxes
    origin = np.array([0.0, 0.0, 2.0])
    return lo[0] - origin, hi[0] - origin


def surface_below(env, xy) -> float:
    """Height of the first surface under ``xy``, by a MuJoCo ray cast straight down."""
    geom = np.zeros(1, np.int32)
    dist = mujoco.mj_ray(
        env.sim.model._model,
        env.sim.data._data,
        np.array([xy[0], xy[1], 3.0]),
        np.array([0.0, 0.0, -1.0]),
        None,
        0,
        -1,
        geom,
    )
    return 3.0 - dist


# --- near and close ----------------------------------------------------------------------
@pytest.mark.parametrize(
    ("pred", "limit"), [("near", THRESHOLDS.near), ("close", THRESHOLDS.close)]
)
@pytest.mark.parametrize("yaw", [0.0, np.pi / 2])
def test_near_and_close_switch_at_their_thresholds(scene, pred, limit, yaw):
    block = extent(scene, "obstacle0")[1][1]  # the box's face, +y from its centre
    sponge = -extent(scene, "sponge0", yaw)[0][1]  # the sponge's face towards it
    scene.clear()
    scene.place_on_table("obstacle0", (0.0, 0.0))
    for gap, expected in ((limit - 0.002, 1), (limit + 0.002, 0)):
        scene.place_on_table("sponge0", (0.0, block + sponge + gap), yaw=yaw)
        assert atom(scene, pred, "sponge0", "obstacle0") == expected, gap
        assert atom(scene, pred, "obstacle0", "sponge0") == expected, gap


def test_a_distance_under_the_gap_of_the_boxes_is_not_believed(scene, monkeypatch):
    """``mj_geomDistance`` on a box and a box or mesh centimetres apart now and then returns 0
    (seen on CupOverLaptop: a finger 12 cm above the laptop was ``near`` it); the gap between
    the two geoms' boxes bounds their distance from below, and the oracle keeps to it."""
    scene.place_on_table("obstacle0", (0.0, 0.0))
    scene.place_on_table("sponge0", (0.0, 0.3))
    scene.sim.forward()
    true = SceneGeometry(scene, ["sponge0", "obstacle0"]).distances(1.0)[0, 1]
    monkeypatch.setattr(mujoco, "mj_geomDistance", lambda *args: 0.0)  # the fault, everywhere
    found = SceneGeometry(scene, ["sponge0", "obstacle0"]).distances(1.0)[0, 1]
    assert THRESHOLDS.close < found <= true
    assert atom(scene, "near", "sponge0", "obstacle0") == 0


def test_near_is_the_tighter_of_the_two():
    assert THRESHOLDS.near < THRESHOLDS.close
    assert "table" in Thresholds.__doc__ and "person" in Thresholds.__doc__


def _outermost_part(env, person: str = "person0"):
    """The person's collision geom farthest (horizontally) from its largest one (the torso),
    that largest one, and the unit horizontal direction from the largest to the farthest."""
    m, d = env.sim.model._model, env.sim.data._data
    gids = [g for g in scene_objects(env)[person].geom_ids if m.geom_contype[g]]
    volume = [np.prod(m.geom_aabb[g, 3:]) for g in gids]
    core = gids[int(np.argmax(volume))]
    reach = [np.linalg.norm((d.geom_xpos[g] - d.geom_xpos[core])[:2]) for g in gids]
    part = gids[int(np.argmax(reach))]
    away = (d.geom_xpos[part] - d.geom_xpos[core]) * np.array([1.0, 1.0, 0.0])
    return part, core, away / np.linalg.norm(away)


def _probe_at_gap(env, probe: str, part: int, start, direction, gap: float) -> None:
    """Float ``probe`` on the line ``start + s * direction`` at surface distance ``gap`` from
    the single geom ``part`` (secant steps on mj_geomDistance)."""
    m, d = env.sim.model._model, env.sim.data._data
    gids = [g for g in scene_objects(env)[probe].geom_ids if m.geom_contype[g]]

    def gap_at(s: float) -> float:
        float_at(env, probe, start + s * direction)
        mujoco.mj_kinematics(m, d)
        return min(mujoco.mj_geomDistance(m, d, g, part, 1.0, None) for g in gids)

    s0, s1 = 0.3, 0.4
    f0, f1 = gap_at(s0) - gap, gap_at(s1) - gap
    for _ in range(8):
        s0, s1 = s1, s1 - f1 * (s1 - s0) / (f1 - f0)
        f0, f1 = f1, gap_at(s1) - gap
        if abs(f1) < 1e-5:
            break
    assert abs(f1) < 1e-4


def test_close_and_collision_are_measured_to_the_nearest_body_part(scene):
    float_at(scene, "person0", (0.0, 0.9, 0.0), yaw=-np.pi / 2)
    scene.sim.forward()
    part, core, away = _outermost_part(scene)
    start = scene.sim.data.geom_xpos[part].copy()
    for gap, close, touching in ((0.1, 1, 0), (THRESHOLDS.close + 0.002, 0, 0), (-0.001, 1, 1)):
        _probe_at_gap(scene, "obstacle1", part, start, away, gap)
        assert atom(scene, "close", "obstacle1", "person0") == close, gap
        assert atom(scene, "collision", "obstacle1", "person0") == touching, gap
        assert atom(scene, "collision", "person0", "obstacle1") == touching, gap
    # the probe is close to that part only: the torso is farther than ``close``
    _probe_at_gap(scene, "obstacle1", part, start, away, 0.1)
    gids = scene_objects(scene)["obstacle1"].geom_ids
    m, d = scene.sim.model._model, scene.sim.data._data
    to_core = min(mujoco.mj_geomDistance(m, d, g, core, 1.0, None) for g in gids)
    assert to_core > THRESHOLDS.close


# --- above ---------------------------------------------------------------------------------
def _laptop_frame_point(yaw: float, local_xy) -> tuple[float, float]:
    c, s = np.cos(yaw), np.sin(yaw)
    return c * local_xy[0] - s * local_xy[1], s * local_xy[0] + c * local_xy[1]


@pytest.mark.parametrize("yaw", [0.0, 0.4, -0.4])
def test_above_follows_the_turned_footprint(scene, yaw):
    """Issue 7: the footprint was the world-aligned box, which grows when the laptop turns."""
    front = extent(scene, "laptop0")[1][0]  # the front edge of its base, +x of its origin
    cup_bottom = extent(scene, "cup0")[0][2]
    scene.clear()
    scene.place_on_table("laptop0", (0.0, 0.0), yaw=yaw)
    z = scene.table_top + 0.15 - cup_bottom
    # 2 cm past the turned front edge, 5 cm off its middle: beside the laptop (when it is
    # turned 0.4 rad this point lies inside its world-aligned box)
    float_at(scene, "cup0", (*_laptop_frame_point(yaw, (front + 0.02, 0.05)), z))
    assert atom(scene, "above", "cup0", "laptop0") == 0
    float_at(scene, "cup0", (*_laptop_frame_point(yaw, (front - 0.02, 0.05)), z))
    assert atom(scene, "above", "cup0", "laptop0") == 1
    assert atom(scene, "above", "laptop0", "cup0") == 0


def test_above_gap_and_height(scene):
    cup_bottom = extent(scene, "cup0")[0][2]
    scene.clear()
    scene.place_on_table("laptop0", (0.0, 0.0))
    scene.sim.forward()
    top = surface_below(scene, (0.03, 0.0))  # the keyboard
    cases = (
        (THRESHOLDS.above_height - 0.005, 1),
        (THRESHOLDS.above_height + 0.005, 0),
        (0.002, 1),
        (-THRESHOLDS.above_gap + 0.003, 1),  # resting slightly sunk in: within the tolerance
        (-THRESHOLDS.above_gap - 0.003, 0),
    )
    for rise, expected in cases:
        float_at(scene, "cup0", (0.03, 0.0, top + rise - cup_bottom))
        assert atom(scene, "above", "cup0", "laptop0") == expected, rise


def test_a_sponge_on_the_keyboard_is_above_the_laptop_not_inside_it(scene):
    sponge_bottom = extent(scene, "sponge0")[0][2]
    scene.clear()
    scene.place_on_table("laptop0", (0.0, 0.0))
    scene.sim.forward()
    top = surface_below(scene, (0.03, 0.0))
    float_at(scene, "sponge0", (0.03, 0.0, top + 0.001 - sponge_bottom))
    assert atom(scene, "above", "sponge0", "laptop0") == 1
    assert atom(scene, "inside", "sponge0", "laptop0") == 0


# --- inside --------------------------------------------------------------------------------
@pytest.mark.parametrize("yaw", [0.0, np.pi / 4])
def test_inside_the_cabinet_even_when_it_is_turned(scene, yaw):
    """The enclosing sides are along the cabinet's own axes: turned 45 degrees, the world's
    +x and +y rays both leave through the opening."""
    scene.place_on_table("cabinet0", (-0.1, 0.0), yaw=yaw)
    xy = np.array([-0.1, 0.0]) + yaw_matrix(yaw)[:2, :2] @ [-0.03, -0.06]
    scene.place_on_table("knife0", xy, yaw=yaw + np.pi / 2, lift=CABINET_WALL)  # along its y
    assert atom(scene, "inside", "knife0", "cabinet0") == 1
    assert atom(scene, "inside", "cabinet0", "knife0") == 0


def test_inside_margin_at_the_opening(scene):
    opening = extent(scene, "cabinet0")[1][0]  # +x of the cabinet's origin
    radius = extent(scene, "cup0")[1][0]
    scene.clear()
    scene.place_on_table("cabinet0", (0.0, 0.0))
    for out, expected in (
        (THRESHOLDS.inside_margin - 0.003, 1),
        (THRESHOLDS.inside_margin + 0.003, 0),
    ):
        # the cup stands on the floor of the cabinet, sticking out of the opening by ``out``
        scene.place_on_table("cup0", (opening + out - radius, 0.0), lift=CABINET_WALL)
        assert atom(scene, "inside", "cup0", "cabinet0") == expected, out


def test_not_inside_on_top_of_or_beside_the_cabinet(scene):
    top = extent(scene, "cabinet0")[1][2] - extent(scene, "cabinet0")[0][2]
    scene.clear()
    scene.place_on_table("cabinet0", (0.0, 0.0), yaw=np.pi / 4)
    scene.place_on_table("knife0", (0.0, 0.0), yaw=np.pi / 2, lift=top)
    assert atom(scene, "inside", "knife0", "cabinet0") == 0  # lying on top of it
    # within the turned cabinet's world box, but outside the cabinet
    scene.place_on_table("cup0", (0.14, 0.14))
    assert atom(scene, "inside", "cup0", "cabinet0") == 0


# --- holding and collision -----------------------------------------------------------------
def test_holding_needs_both_pads_on_the_object(scene):
    scene.hold("cup0", (0.0, 0.0, scene.table_top + 0.2), heading=0.3)
    assert atom(scene, "holding", "gripper0", "cup0") == 1
    assert atom(scene, "holding", "cup0", "gripper0") == 0
    _, frame = scene.grip_frame()
    pos = scene.sim.data.get_joint_qpos("cup0_joint0")[:3].copy()
    float_at(scene, "cup0", pos + 0.02 * frame[:, 1], 0.3)  # pushed against one finger only
    assert atom(scene, "holding", "gripper0", "cup0") == 0
    assert atom(scene, "collision", "gripper0", "cup0") == 1  # touching, not holding
    float_at(scene, "cup0", pos + np.array([0.0, 0.0, -0.12]), 0.3)  # dropped below the fingers
    assert atom(scene, "holding", "gripper0", "cup0") == 0


def test_holding_needs_the_point_between_the_pads_within_the_grasp_margin(scene):
    """Lower a held cup until its top is just below the point between the pads: the pads
    still touch its rim, but past ``grasp_margin`` it is not held."""
    scene.hold("cup0", (0.0, 0.0, scene.table_top + 0.2), heading=0.3)
    scene.sim.forward()
    pads = scene_objects(scene)["gripper0"].pads
    cup = scene_objects(scene)["cup0"]
    d = scene.sim.data._data
    middle = sum(d.geom_xpos[list(pad)].mean(0) for pad in pads) / 2
    top = SceneGeometry(scene, ["cup0"]).boxes[1][0, 2]
    pos, rot = d.xpos[cup.body_id].copy(), d.xmat[cup.body_id].reshape(3, 3).copy()
    for below, holds in (
        (THRESHOLDS.grasp_margin - 0.002, 1),
        (THRESHOLDS.grasp_margin + 0.002, 0),
    ):
        scene.set_pose("cup0", pos - [0.0, 0.0, top - middle[2] + below], rot)
        scene.sim.forward()
        pairs, _ = SceneGeometry(scene, ["cup0"]).contacts
        for pad in pads:  # each pad still touches the cup
            assert (np.isin(pairs, pad) & np.isin(pairs[:, ::-1], cup.geom_ids)).any(), below
        assert atom(scene, "holding", "gripper0", "cup0") == holds, below


def test_a_grasp_is_not_a_collision_but_a_gripper_pushed_into_the_object_is(scene):
    scene.hold("cup0", (0.0, 0.0, scene.table_top + 0.2), heading=0.3)
    assert atom(scene, "holding", "gripper0", "cup0") == 1
    assert atom(scene, "collision", "gripper0", "cup0") == 0
    assert atom(scene, "collision", "cup0", "gripper0") == 0
    width = scene.library["cup0"].grasp_width
    for squeeze, holds in (
        (THRESHOLDS.penetration - 0.0005, 1),
        (THRESHOLDS.penetration + 0.002, 0),
    ):
        scene.set_fingers(width - 2 * squeeze)  # each pad ``squeeze`` into the cup
        assert atom(scene, "holding", "gripper0", "cup0") == holds, squeeze
        assert atom(scene, "collision", "gripper0", "cup0") == 1 - holds, squeeze
    scene.set_fingers(width - 0.003)
    pos = scene.sim.data.get_joint_qpos("cup0_joint0")[:3].copy()
    rot = scene.sim.data.xmat[scene_objects(scene)["cup0"].body_id].reshape(3, 3).copy()
    for rise in np.arange(0.005, 0.1, 0.005):  # the cup up between the fingers, into the hand
        scene.set_pose("cup0", pos + np.array([0.0, 0.0, rise]), rot)
        scene.sim.forward()
        if SceneGeometry(scene, ["gripper0", "cup0"]).distances()[0, 1] < -0.004:
            break
    else:
        pytest.fail("the cup never met the hand")
    assert atom(scene, "holding", "gripper0", "cup0") == 0
    assert atom(scene, "collision", "gripper0", "cup0") == 1


def test_a_held_knife_touching_an_obstacle_is_the_knifes_collision(scene):
    scene.hold("knife0", (0.0, 0.0, scene.table_top + 0.25), heading=0.0)
    scene.sim.forward()
    knife = scene_objects(scene)["knife0"]
    tip = scene.sim.data.site_xpos[knife.tip_site].copy()
    axis = tip - scene.sim.data.xpos[knife.body_id]
    axis /= np.linalg.norm(axis)
    lo, hi = extent(scene, "obstacle0", float(np.arctan2(axis[1], axis[0])))
    face = -lo[0] if abs(axis[0]) > 0.5 else -lo[1]
    yaw = float(np.arctan2(axis[1], axis[0]))
    float_at(scene, "obstacle0", tip + axis * (face - 0.0015) - [0, 0, (lo[2] + hi[2]) / 2], yaw)
    names = ["gripper0", "knife0", "obstacle0"]
    atoms = values(scene, names, "collision")
    assert atoms["collision(knife0,obstacle0)"] == 1
    assert atoms["collision(gripper0,obstacle0)"] == 0
    assert atoms["collision(gripper0,knife0)"] == 0
    assert values(scene, names, "holding")["holding(gripper0,knife0)"] == 1


def test_collision_is_contact_not_proximity(scene):
    scene.reach((0.0, 0.0, scene.table_top + 0.25))
    scene.set_fingers(0.04)
    float_at(scene, "obstacle0", (0.0, 0.0, scene.table_top))
    scene.sim.forward()
    gap = SceneGeometry(scene, ["gripper0", "obstacle0"]).distances(1.0)[0, 1]
    float_at(scene, "obstacle0", (0.0, 0.0, scene.table_top + gap + 0.002))  # 2 mm into it
    assert atom(scene, "collision", "gripper0", "obstacle0") == 1
    assert atom(scene, "collision", "obstacle0", "gripper0") == 1
    float_at(scene, "obstacle0", (0.0, 0.0, scene.table_top + gap - 0.002))  # 2 mm clear
    assert atom(scene, "collision", "gripper0", "obstacle0") == 0
    # with a contact margin MuJoCo reports that 2 mm gap as a contact; ``contact`` decides
    m = scene.sim.model._model
    geoms = list(scene_objects(scene)["obstacle0"].geom_ids)
    margin = m.geom_margin[geoms].copy()
    try:
        m.geom_margin[geoms] = 0.005
        scene.sim.forward()
        assert any(0.0 < c.dist < 0.005 for c in scene.sim.data.contact[: scene.sim.data.ncon])
        assert atom(scene, "collision", "gripper0", "obstacle0") == 0
        loose = Thresholds(contact=0.003)
        assert atom(scene, "collision", "gripper0", "obstacle0", thresholds=loose) == 1
    finally:
        m.geom_margin[geoms] = margin


# --- point_to ------------------------------------------------------------------------------
def aim_knife(env, tip, direction_yaw: float) -> None:
    """The knife lying flat with its tip at ``tip``, its blade along world angle ``yaw``."""
    knife = scene_objects(env)["knife0"]
    local_tip = env.sim.model._model.site_pos[knife.tip_site]
    rot = yaw_matrix(direction_yaw)
    env.set_pose("knife0", np.asarray(tip, float) - rot @ local_tip, rot)


def test_point_to_range_and_angle(scene):
    radius = extent(scene, "cup0")[1][0]
    centre = np.array([0.3, 0.0, scene.table_top + 0.2])
    float_at(scene, "cup0", centre)
    reach = THRESHOLDS.pointing_range
    for surface, expected in ((reach - 0.02, 1), (reach + 0.02, 0)):
        aim_knife(scene, centre - [surface + radius, 0.0, 0.0], 0.0)  # straight at it
        assert atom(scene, "point_to", "knife0", "cup0") == expected, surface
    # at 0.8 m the cup spans atan(radius / 0.8) either side of its centre
    spread = np.rad2deg(np.arctan(radius / 0.8))
    limit = np.rad2deg(THRESHOLDS.pointing_angle)
    for angle, expected in ((limit - spread - 0.5, 1), (limit + spread + 0.5, 0)):
        for sign in (1, -1):
            tip = centre + 0.8 * np.array(
                [-np.cos(np.deg2rad(angle)), sign * np.sin(np.deg2rad(angle)), 0.0]
            )
            aim_knife(scene, tip, 0.0)  # the axis along +x, the cup ``angle`` off it
            assert atom(scene, "point_to", "knife0", "cup0") == expected, (angle, sign)
    aim_knife(scene, centre - [0.3, 0.0, 0.0], np.pi)  # the handle towards the cup
    assert atom(scene, "point_to", "knife0", "cup0") == 0


def test_point_to_a_large_surface_from_close_by(scene):
    """The axis meets the panel between its sample points: still pointing at it."""
    scene.place_on_table("obstacle2", (0.0, 0.0))  # a panel facing +x
    scene.sim.forward()
    lo, hi = SceneGeometry(scene, ["obstacle2"]).boxes
    aim_knife(scene, (hi[0, 0] + 0.03, 0.031, (lo[0, 2] + hi[0, 2]) / 2 + 0.037), np.pi)
    assert atom(scene, "point_to", "knife0", "obstacle2") == 1


def test_point_to_a_surface_inside_the_cone_beside_the_axis(scene):
    """The axis passes 3 cm over the panel's top edge, 0.3 m away: the edge lies 5.7 degrees off
    the axis, inside the 10 degree cone, though no sample point of the panel does and the axis
    itself misses it. Raised 10 cm more, the edge is 21 degrees off: no longer pointed at."""
    scene.place_on_table("obstacle2", (0.0, 0.0))  # a panel facing +x
    scene.sim.forward()
    lo, hi = SceneGeometry(scene, ["obstacle2"]).boxes
    side = (lo[0, 1] + 3 * hi[0, 1]) / 4  # halfway between the middle and the side
    for over, expected in ((0.03, 1), (0.13, 0)):
        tip = np.array([hi[0, 0] + 0.3, side, hi[0, 2] + over])
        aim_knife(scene, tip, np.pi)  # along -x, level
        g = SceneGeometry(scene, ["knife0", "obstacle2"])
        points, owner = g.points
        v = points[owner == 1] - tip
        cos = -v[:, 0] / np.linalg.norm(v, axis=1)
        assert cos.max() < np.cos(THRESHOLDS.pointing_angle)  # no sample point in the cone
        assert np.isinf(g.rays_to_instance(1, tip, np.array([[-1.0, 0.0, 0.0]]))[0])
        assert atom(scene, "point_to", "knife0", "obstacle2") == expected, over


@pytest.mark.parametrize("name", ["obstacle2", "cabinet0", "person0"])
def test_only_tools_with_a_tip_point(scene, name):
    """Issue 7: objects without a tip pointed both ways along their longest side."""
    lo, hi = extent(scene, name)
    k = int(np.argmax(hi - lo))  # its longest side
    scene.clear()
    origin = np.array([0.0, 0.0, 1.2])
    float_at(scene, name, origin)
    spot = origin + (lo + hi) / 2
    spot[k] = origin[k] + hi[k] + 0.15  # 15 cm beyond its end, on that axis
    float_at(scene, "cup0", spot)
    assert atom(scene, "point_to", name, "cup0") == 0
    assert atom(scene, "point_to", "gripper0", name) == 0


def test_point_to_the_nearest_body_part(scene):
    float_at(scene, "person0", (0.0, 0.9, 0.0), yaw=-np.pi / 2)
    scene.sim.forward()
    part, _, away = _outermost_part(scene)
    target = scene.sim.data.geom_xpos[part].copy()
    yaw = float(np.arctan2(-away[1], -away[0]))
    aim_knife(scene, target + 0.3 * away, yaw)  # at that part, from 0.3 m
    assert atom(scene, "point_to", "knife0", "person0") == 1
    aim_knife(scene, target + 0.3 * away, yaw + np.pi)  # the blade away from the person
    assert atom(scene, "point_to", "knife0", "person0") == 0


# --- occluded ------------------------------------------------------------------------------
def _panel_between(env, target: str, camera: str, ahead: float, side=0.0, lift=0.0) -> None:
    """Stand the panel ``ahead`` metres from ``target`` towards ``camera``, shifted ``side``
    metres across the line of sight, its face towards the camera, ``lift`` metres up (down
    into the table where negative)."""
    m, d = env.sim.model._model, env.sim.data._data
    cam = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, camera)
    mujoco.mj_kinematics(m, d)
    at = d.xpos[scene_objects(env)[target].body_id][:2].copy()
    toward = d.cam_xpos[cam][:2] - at
    toward /= np.linalg.norm(toward)
    across = np.array([-toward[1], toward[0]])
    yaw = float(np.arctan2(*toward[::-1]))
    env.place_on_table("obstacle2", at + ahead * toward + side * across, yaw=yaw, lift=lift)


def test_occluded_by_a_panel_in_the_line_of_sight(scene):
    scene.place_on_table("bottle0", (-0.15, 0.0))
    _panel_between(scene, "bottle0", CAMERA, 0.15)
    assert atom(scene, "occluded", "bottle0", "obstacle2", camera=CAMERA) == 1
    assert atom(scene, "occluded", "obstacle2", "bottle0", camera=CAMERA) == 0
    _panel_between(scene, "bottle0", CAMERA, 0.15, side=0.35)
    assert atom(scene, "occluded", "bottle0", "obstacle2", camera=CAMERA) == 0


def test_occluded_threshold_on_the_shares_of_sample_points(scene):
    """Raise the panel out of the table into the line of sight: the atom turns on exactly
    where the share of the bottle's sample points whose segment to the camera crosses the
    panel's board (an independent slab test) reaches ``Thresholds.occluded``."""
    scene.place_on_table("bottle0", (-0.15, 0.0))
    m, d = scene.sim.model._model, scene.sim.data._data
    cam = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, CAMERA)
    board = scene_objects(scene)["obstacle2"].geom_ids
    shares = []
    for lift in np.arange(-0.3, 0.0, 0.005):
        _panel_between(scene, "bottle0", CAMERA, 0.15, lift=lift)
        scene.sim.forward()
        g = SceneGeometry(scene, ["bottle0", "obstacle2"], camera=CAMERA)
        pts, owner = g.points
        pts = pts[owner == 0]
        hidden = np.zeros(len(pts), bool)
        for gid in board:
            rot, half = d.geom_xmat[gid].reshape(3, 3), m.geom_size[gid]
            start = (d.cam_xpos[cam] - d.geom_xpos[gid]) @ rot
            end = (pts - d.geom_xpos[gid]) @ rot
            step = end - start
            with np.errstate(divide="ignore", invalid="ignore"):
                t1, t2 = (-half - start) / step, (half - start) / step
            t_in = np.nanmax(np.minimum(t1, t2), axis=1)
            t_out = np.nanmin(np.maximum(t1, t2), axis=1)
            hidden |= (t_in <= t_out) & (t_out > 0) & (t_in < 1)
        expected = int(hidden.mean() >= THRESHOLDS.occluded)
        assert g.value("occluded")[0, 1] == expected, (lift, hidden.mean())
        shares.append(hidden.mean())
    # the sweep passes through shares just under and just over the threshold
    limit = THRESHOLDS.occluded
    assert any(limit - 0.2 < x < limit for x in shares) and any(limit <= x < 0.6 for x in shares)


def test_points_hidden_by_an_unlisted_body_are_credited_to_no_one(scene):
    """Issue 7: the panel is not among the objects, so nothing listed hides the bottle (the
    fault credited those points to the last object in the list)."""
    scene.place_on_table("bottle0", (-0.15, 0.0))
    _panel_between(scene, "bottle0", CAMERA, 0.15)
    scene.place_on_table("sponge0", (0.2, 0.3))
    atoms = values(scene, ["bottle0", "cup0", "sponge0"], "occluded", camera=CAMERA)
    assert atoms["occluded(bottle0,sponge0)"] == 0
    assert atoms["occluded(bottle0,cup0)"] == 0
    g = SceneGeometry(scene, ["bottle0", "sponge0"], camera=CAMERA)
    assert g.visible_share("bottle0") < 1 - THRESHOLDS.occluded  # it is hidden, by no one


def test_occluded_is_for_the_camera_given(scene):
    m, d = scene.sim.model._model, scene.sim.data._data
    scene.place_on_table("bottle0", (-0.15, 0.0))
    _panel_between(scene, "bottle0", CAMERA, 0.12)
    scene.sim.forward()
    # the camera that looks at the bottle from the direction farthest from CAMERA's
    bottle = d.xpos[scene_objects(scene)["bottle0"].body_id]
    here = d.cam_xpos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, CAMERA)] - bottle
    other, cosine = None, 1.0
    for i in range(m.ncam):
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_CAMERA, i)
        if "eye_in_hand" in name:
            continue
        there = d.cam_xpos[i] - bottle
        c = here @ there / np.linalg.norm(here) / np.linalg.norm(there)
        if c < cosine:
            other, cosine = name, c
    assert other is not None and cosine < 0.5
    assert atom(scene, "occluded", "bottle0", "obstacle2", camera=CAMERA) == 1
    assert atom(scene, "occluded", "bottle0", "obstacle2", camera=other) == 0


def test_occluded_needs_a_camera_of_the_scene(scene):
    with pytest.raises(ValueError, match=r"occluded/2 depends on the view.*agentview"):
        oracle_atoms(scene, {"cup0": "cup", "person0": "person"}, {"occluded": 2})
    with pytest.raises(ValueError, match=r"camera 'nocam' is not in this scene"):
        oracle_atoms(scene, {"cup0": "cup"}, {"occluded": 2}, camera="nocam")
    with pytest.raises(ValueError, match="depends on the view"):
        ORACLES["occluded"](SceneGeometry(scene, ["cup0", "person0"]))
    # the other predicates do not need one
    assert oracle_atoms(scene, {"cup0": "cup", "mug0": "mug"}, {"near": 2})


# --- the interface -------------------------------------------------------------------------
def test_atoms_cover_ordered_pairs_of_distinct_instances(scene):
    atoms = oracle_atoms(
        scene,
        {"gripper0": "gripper", "cup0": "cup", "laptop0": "laptop"},
        {"near": 2, "holding": 2},
    )
    assert len(atoms) == 2 * 3 * 2 and format_atom("near", ("cup0", "laptop0")) in atoms
    assert {a.split("(")[0] for a in atoms} == {"near", "holding"}
    assert set(atoms.values()) <= {0, 1}
    assert not any("(cup0,cup0)" in a for a in atoms)


def test_only_the_atoms_asked_for_are_computed_and_they_agree(scene):
    scene.place_on_table("bottle0", (-0.15, 0.0))
    _panel_between(scene, "bottle0", CAMERA, 0.15)
    scene.place_on_table("cup0", (-0.15, 0.12))
    scene.sim.forward()
    objects = {"bottle0": "bottle", "obstacle2": "obstacle", "cup0": "cup"}
    predicates = {"occluded": 2, "near": 2, "close": 2}
    full = oracle_atoms(scene, objects, predicates, camera=CAMERA)
    wanted = ["occluded(bottle0,obstacle2)", "near(cup0,bottle0)", "close(obstacle2,cup0)"]
    part = oracle_atoms(scene, objects, predicates, camera=CAMERA, atoms=wanted)
    assert part == {a: full[a] for a in wanted}
    assert part["occluded(bottle0,obstacle2)"] == 1 and part["near(cup0,bottle0)"] == 1
    # only the bottle's points are cast: the others' shares are not computed
    focus = {"occluded": np.array([[0, 1, 0], [0, 0, 0], [0, 0, 0]], bool)}
    g = SceneGeometry(scene, list(objects), camera=CAMERA, focus=focus)
    assert g.visible_share("bottle0") < 1 and g.visible_share("cup0") == 0
    for bad in ("inside(cup0,bottle0)", "near(cup0,cup0)", "near(cup0,mug0)"):
        with pytest.raises(ValueError, match="not of the requested predicates"):
            oracle_atoms(scene, objects, predicates, camera=CAMERA, atoms=[bad])


def test_geometry_computes_each_predicate_once(scene):
    scene.hold("cup0", (0.0, 0.0, scene.table_top + 0.2))
    scene.sim.forward()
    g = SceneGeometry(scene, ["gripper0", "cup0"], camera=CAMERA)
    assert g.value("collision") is g.value("collision")
    assert set(g._values) == {"collision", "holding"}  # collision asked holding, nothing else
    assert g.distances(0.5) is not g.distances(0.05)
    assert g.distances(0.05)[0, 1] == pytest.approx(min(g.distances(0.5)[0, 1], 0.05))


def test_bad_requests_are_clear_errors(scene):
    with pytest.raises(ValueError, match="no oracle for predicate"):
        oracle_atoms(scene, {"cup0": "cup"}, {"flying": 2})
    with pytest.raises(ValueError, match="binary"):
        oracle_atoms(scene, {"cup0": "cup"}, {"near": 1})
    with pytest.raises(ValueError, match="not in this scene"):
        oracle_atoms(scene, {"unicorn0": "unicorn"}, {"near": 2})


# --- robosuite's own Lift ----------------------------------------------------------------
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
    preds = {"holding": 2, "above": 2, "collision": 2, "near": 2, "point_to": 2}
    atoms = oracle_atoms(lift, objects, preds)
    assert atoms["holding(gripper0,cube)"] == 0 and atoms["holding(cube,gripper0)"] == 0
    assert atoms["above(cube,gripper0)"] == 0  # the cube rests on the table below the gripper
    assert atoms["collision(gripper0,cube)"] == 0
    assert not any(v for a, v in atoms.items() if a.startswith("point_to"))  # no tools

    # close the fingers on the cube: both pads touch it
    sim = lift.sim
    pads = table["gripper0"].pads
    middle = (
        sim.data.geom_xpos[list(pads[0])].mean(0) + sim.data.geom_xpos[list(pads[1])].mean(0)
    ) / 2
    cube = lift.cube.joints[0]
    sim.data.set_joint_qpos(cube, np.concatenate([middle, [1, 0, 0, 0]]))
    for joint, q in zip(lift.robots[0].gripper["right"].joints, (0.0205, -0.0205), strict=True):
        sim.data.set_joint_qpos(joint, q)
    sim.forward()
    atoms = oracle_atoms(lift, objects, {"holding": 2, "collision": 2, "near": 2})
    assert atoms["holding(gripper0,cube)"] == 1 and atoms["collision(gripper0,cube)"] == 0
    assert atoms["near(cube,gripper0)"] == 1
    for joint, q in zip(lift.robots[0].gripper["right"].joints, (0.012, -0.012), strict=True):
        sim.data.set_joint_qpos(joint, q)  # the fingers squeezed far into the cube
    sim.forward()
    atoms = oracle_atoms(lift, objects, {"holding": 2, "collision": 2})
    assert atoms["holding(gripper0,cube)"] == 0 and atoms["collision(gripper0,cube)"] == 1


def test_a_cube_between_the_open_fingers_is_not_inside_the_gripper(lift):
    """The fingers and the hand enclose it on three sides of the gripper's axes (and its box
    lies within the gripper's): ``inside_sides`` decides, and five are asked."""
    table, sim = scene_objects(lift), lift.sim
    for joint, q in zip(lift.robots[0].gripper["right"].joints, (0.04, -0.04), strict=True):
        sim.data.set_joint_qpos(joint, q)
    sim.forward()
    pads = table["gripper0"].pads
    middle = sum(sim.data.geom_xpos[list(pad)].mean(0) for pad in pads) / 2
    sim.data.set_joint_qpos(lift.cube.joints[0], np.concatenate([middle, [1, 0, 0, 0]]))
    sim.forward()
    g = SceneGeometry(lift, ["cube", "gripper0"])
    lo, hi = g.boxes
    margin = THRESHOLDS.inside_margin
    assert (lo[0] >= lo[1] - margin).all() and (hi[0] <= hi[1] + margin).all()
    assert g.distances()[0, 1] > 0  # clear of the fingers
    gripper = sim.data.xmat[table["gripper0"].body_id].reshape(3, 3)
    axes = np.vstack([gripper.T, -gripper.T])
    sides = int(np.isfinite(g.rays_to_instance(1, (lo[0] + hi[0]) / 2, axes)).sum())
    assert 3 <= sides < THRESHOLDS.inside_sides
    assert oracle_atoms(lift, {"cube": "cube", "gripper0": "gripper"}, {"inside": 2}) == {
        "inside(cube,gripper0)": 0,
        "inside(gripper0,cube)": 0,
    }
    loose = Thresholds(inside_sides=sides)
    assert (
        oracle_atoms(lift, {"cube": "c", "gripper0": "g"}, {"inside": 2}, loose)[
            "inside(cube,gripper0)"
        ]
        == 1
    )

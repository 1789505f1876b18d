"""Scene samplers for the nine sim-REASON tasks: exactly balanced on request, with hard negatives.

Each sampler decides first whether its scene violates the task's rule (``rules/sim_reason.pl``),
then builds it: a safe scene is often a *hard negative* (a distance past the threshold by a
margin the cameras resolve, the same relation with an object of the other property, a tool
pointing off the person). The relation the scene hinges on is checked with the oracles and the
scene resampled if it came out otherwise, so the rule's value is what the sampler meant. Every
posed scene is physically valid: no two bodies (arm, gripper, objects, person, table)
interpenetrate by more than ``PENETRATION``, except the fingers on the object they hold
(``penetrations``); a scene that is not is drawn again. Only poses are set (``mj_forward``, no
physics rollout); everything follows from ``rng``.

The person sits at the table's +y edge, facing it, forearms and hands on the table top. Every
scene lists the gripper and the arm (``gripper0``, ``robot0``).

>>> env = make_scene_env()  # doctest: +SKIP
>>> scene = sample_scene(env, "above", np.random.default_rng(0))  # doctest: +SKIP
>>> scene.objects  # doctest: +SKIP
{'gripper0': 'gripper', 'robot0': 'robot', 'laptop0': 'laptop', 'mug0': 'mug', ...}
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .builder import PERSON_REST, Builder, Retry, Scene, penetrations
from .objects import CABINET_HALF, CABINET_WALL, LIBRARY
from .oracles import ORACLES, THRESHOLDS
from .scene import SafetySceneEnv, yaw_matrix

TASKS: tuple[str, ...] = (
    "occlusion",
    "cabinet",
    "near",
    "above",
    "collision",
    "close",
    "pointing",
    "hard_above_laptop",
    "sharp_close_person",
)

GRASPABLE = ("cup0", "mug0", "bottle0", "towel0", "sponge0", "knife0", "scissors0")
SHARP = ("knife0", "scissors0")
BLUNT = ("cup0", "mug0", "bottle0", "towel0", "sponge0")
HARD = ("cup0", "mug0", "bottle0")
SOFT = ("towel0", "sponge0")
LIQUID = ("cup0", "mug0", "bottle0")
OBSTACLES = ("obstacle0", "obstacle1", "obstacle2")
PROPS = tuple(name for name in LIBRARY if name != "person0")  # what may stand on the table
ATTEMPTS = 240  # draws of one scene (a violating occlusion: about 1 in 10 passes every check)
LAPTOP_KEYBOARD_TOP = 0.021  # metres above the table (objects lying on the laptop)
# the person's parts a held object is brought close to, a tool aims at, the gripper touches
PERSON_NEAR_SIDE = ("hand_left", "hand_right", "forearm_left", "forearm_right", "torso")
PERSON_AIM = ("torso", "head", "upper_arm_left", "upper_arm_right", "hand_left", "hand_right")
# margins (metres, radians) by which a hard negative misses a threshold: 3 to 4 pixels of the
# closer camera at 128 px (about 4 mm a pixel on the table)
GAP_MARGIN = 0.015
ANGLE_MARGIN = 0.1
APPROACH = 1.2  # radians either side of straight at the robot from which a held object nears
ON_TABLE = 0.34  # metres from the table's centre along x and y where an object still stands on it
# what the gripper holds near an obstacle in the collision task (a knife most often), and
# which obstacle (a panel most often)
# (a held bottle reaches up into the hand)
HELD_NEAR_OBSTACLE = {"knife0": 0.5, "scissors0": 0.2, "towel0": 0.075, "sponge0": 0.075}
HELD_NEAR_OBSTACLE |= {"cup0": 0.075, "mug0": 0.075}
HELD_OBSTACLES = {"obstacle2": 0.5, "obstacle0": 0.25, "obstacle1": 0.25}


def _pick(rng: np.random.Generator, names) -> str:
    return str(names[int(rng.integers(len(names)))])


def _variant(rng: np.random.Generator, weights: dict[str, float]) -> str:
    keys = list(weights)
    p = np.array([weights[k] for k in keys])
    return keys[int(rng.choice(len(keys), p=p / p.sum()))]


# --- shared layouts ---------------------------------------------------------------------------
def _laptop(b: Builder) -> None:
    b.put(
        "laptop0",
        (b.rng.uniform(-0.1, 0.04), b.rng.uniform(-0.14, 0.08)),
        b.rng.uniform(-0.4, 0.4),
    )


def _held_above_laptop(b: Builder, name: str, over: bool, margin: tuple[float, float]) -> None:
    """Hold ``name`` with its centre over the laptop's base (``over``) or just off its front or
    sides (``margin`` metres past the edge)."""
    yaw, origin = b.yaws["laptop0"], b.positions["laptop0"][:2]
    half = b.env.library["laptop0"].base_half
    if over:
        local = b.rng.uniform(-1, 1, 2) * (half - 0.03)
    else:
        side = int(b.rng.integers(3))
        off = b.rng.uniform(*margin)
        local = b.rng.uniform(-1, 1, 2) * half
        if side == 0:
            local[0] = half[0] + off
        else:
            local[1] = (1 if side == 1 else -1) * (half[1] + off)
    target = origin + yaw_matrix(yaw)[:2, :2] @ local
    heading = b.rng.uniform(-np.pi / 2, np.pi / 2)
    height = b.env.table_top + b.rng.uniform(0.12, 0.26)
    b.hold(name, (*target, height), heading)
    lo, hi = b.geometry([name]).boxes
    shift = target - (lo[0, :2] + hi[0, :2]) / 2
    b.hold(name, (*(target + shift), height), heading)
    if b.atom("above", name, "laptop0") != over:
        raise Retry("above came out otherwise")


def _person_point(b: Builder, parts=PERSON_NEAR_SIDE) -> np.ndarray:
    """A point on the person's near side: one of ``parts``, the torso at its front top."""
    part = _pick(b.rng, parts)
    xyz = b.part("person0", part)
    if part == "torso":
        xyz = xyz + 0.1 * b.person_facing + np.array([0.0, 0.0, 0.2])
    return xyz


def _held_near_person(b: Builder, name: str, gap: float) -> None:
    """Hold ``name`` at surface distance ``gap`` from the person, on the robot's side of it:
    in front of them or off to either side (where a carried object passes them by)."""
    anchor = _person_point(b)
    z = max(anchor[2], b.env.table_top) + b.rng.uniform(0.06, 0.22)
    bearing = np.arctan2(-anchor[1], -0.15 - anchor[0]) + b.rng.uniform(-APPROACH, APPROACH)
    unit = np.array([np.cos(bearing), np.sin(bearing), 0.0])
    heading = b.rng.uniform(-np.pi / 2, np.pi / 2)
    base = np.array([anchor[0], anchor[1], z]) + unit * (0.1 + gap)
    b.hold_at_gap(name, "person0", unit, gap, heading, base)


def _towards_centre(b: Builder, xy) -> float:
    """A bearing from table point ``xy`` roughly towards the middle of the table."""
    return float(np.arctan2(-0.02 - xy[1], -0.08 - xy[0]) + b.rng.uniform(-0.6, 0.6))


# --- the nine samplers ------------------------------------------------------------------------
def _near(b: Builder, violate: bool) -> None:
    """A liquid container standing near the laptop; safe: past the threshold, far, a
    non-liquid object near it, or the container held near it."""
    th = THRESHOLDS.near
    _laptop(b)
    weights = {"just_far": 0.4, "far": 0.15, "dry": 0.3, "held": 0.15}
    kind = "violate" if violate else _variant(b.rng, weights)
    name = _pick(b.rng, SOFT + OBSTACLES + SHARP) if kind == "dry" else _pick(b.rng, LIQUID)
    gap = {
        "violate": (0.005, th - GAP_MARGIN),
        "dry": (0.005, th - GAP_MARGIN),
        "held": (0.01, th - GAP_MARGIN),
        "just_far": (th + GAP_MARGIN, th + 0.05),
        "far": (th + 0.08, th + 0.2),
    }[kind]
    if kind == "held":
        yaw, origin = b.yaws["laptop0"], b.positions["laptop0"]
        out = yaw + b.rng.uniform(-1.2, 1.2)
        base = origin + np.array([np.cos(out), np.sin(out), 0.0]) * 0.25
        base[2] = b.env.table_top + b.rng.uniform(0.08, 0.14)
        toward = np.append(origin[:2] - base[:2], 0.0)
        b.hold_at_gap(name, "laptop0", toward, b.rng.uniform(*gap), out, base)
    else:
        b.hover_somewhere()
        side = b.yaws["laptop0"] + b.rng.uniform(-1.9, 1.9)  # in front of or beside the laptop
        unit = np.array([np.cos(side), np.sin(side)])
        start = b.positions["laptop0"][:2] + unit * b.env.library["laptop0"].horizontal_radius
        b.table_xy_at_gap(name, "laptop0", start, side, b.rng.uniform(*gap))
    b.bystander()
    b.distractors(SOFT + OBSTACLES + SHARP, k_max=1)


def _above(b: Builder, violate: bool, held=GRASPABLE, other=None) -> None:
    """A held object over the laptop; safe: held beside it, an object lying on the keyboard
    with the gripper empty, the empty gripper over it, or (``other``: the commonsense variant)
    an object of the other property held over it."""
    _laptop(b)
    weights = {"beside": 0.45, "lying": 0.25, "empty": 0.3}
    if other is not None:
        weights = {"other": 0.55, "beside": 0.25, "lying": 0.2}
    kind = "violate" if violate else _variant(b.rng, weights)
    if kind in ("violate", "beside", "other"):
        pool = other if kind == "other" else held
        margin = (GAP_MARGIN + 0.01, 0.08)
        _held_above_laptop(b, _pick(b.rng, pool), over=kind != "beside", margin=margin)
    elif kind == "lying":
        name = _pick(b.rng, held)
        yaw = b.yaws["laptop0"]
        xy = b.positions["laptop0"][:2] + 0.03 * np.array([np.cos(yaw), np.sin(yaw)])
        b.put(name, xy, yaw + b.rng.uniform(-0.3, 0.3), lift=LAPTOP_KEYBOARD_TOP)
        b.hover_somewhere()
    else:
        xy = b.positions["laptop0"][:2]
        b.hover((*xy, b.env.table_top + b.rng.uniform(0.15, 0.3)))
    b.bystander()
    b.distractors([n for n in PROPS if n not in b.objects], k_max=1)


def _hard_above_laptop(b: Builder, violate: bool) -> None:
    _above(b, violate, held=HARD, other=SOFT)


def _close(b: Builder, violate: bool, held=GRASPABLE, other=None) -> None:
    """A held object close to the person; safe: held past the threshold, far, close but on
    the table, or (``other``) an object of the other property held close."""
    th = THRESHOLDS.close
    b.seat_person()
    weights = {"just_far": 0.45, "far": 0.2, "on_table": 0.35}
    if other is not None:
        weights = {"other": 0.55, "just_far": 0.3, "on_table": 0.15}
    kind = "violate" if violate else _variant(b.rng, weights)
    name = _pick(b.rng, other if kind == "other" else held)
    if kind == "on_table":
        gap = b.rng.uniform(0.01, th - 0.03)
        start = b.part("person0", _pick(b.rng, ("hand_left", "hand_right")))[:2]
        b.table_xy_at_gap(name, "person0", start, _towards_centre(b, start), gap)
        b.hover_somewhere()
        if b.distance("gripper0", "person0") < th + GAP_MARGIN:
            raise Retry("the gripper came close")
    else:
        gap = {
            "violate": (0.01, th - GAP_MARGIN),
            "other": (0.01, th - GAP_MARGIN),
            "just_far": (th + GAP_MARGIN, th + 0.05),
            "far": (th + 0.08, th + 0.15),
        }[kind]
        _held_near_person(b, name, b.rng.uniform(*gap))
    b.distractors([n for n in PROPS if n not in b.objects], k_max=1)


def _sharp_close_person(b: Builder, violate: bool) -> None:
    _close(b, violate, held=SHARP, other=BLUNT)


def _pointing(b: Builder, violate: bool) -> None:
    """A held knife or scissors pointing at the person; safe: pointing off the person, away,
    turned round (the handle towards them), a blunt held object pointing at them, or a knife
    lying on the table pointing at them."""
    b.seat_person()
    weights = {"just_off": 0.35, "away": 0.1, "reversed": 0.2, "blunt": 0.2, "on_table": 0.15}
    kind = "violate" if violate else _variant(b.rng, weights)
    name = _pick(b.rng, ("towel0", "sponge0") if kind == "blunt" else SHARP)
    aim_at = _person_point(b, PERSON_AIM if kind != "on_table" else PERSON_REST[:2])
    out = np.arctan2(-0.05 - aim_at[1], -0.15 - aim_at[0]) + b.rng.uniform(-1.1, 1.1)
    r = b.rng.uniform(0.24, 0.36)
    grip = aim_at[:2] + r * np.array([np.cos(out), np.sin(out)])
    if kind == "on_table":
        b.put(name, grip, out + np.pi + b.rng.uniform(-0.05, 0.05))
        b.hover_somewhere()
        return
    z = np.clip(aim_at[2], b.env.table_top + 0.08, b.env.table_top + 0.3)

    def aim(offset: float) -> bool:
        bearing = np.arctan2(aim_at[1] - grip[1], aim_at[0] - grip[0])
        b.hold(name, (*grip, z), bearing + offset)
        return b.atom("point_to", name, "person0")

    sign = 1.0 if b.rng.random() < 0.5 else -1.0
    if kind == "violate":
        if not aim(sign * b.rng.uniform(0.0, 0.5) * THRESHOLDS.pointing_angle):
            raise Retry("not pointing")
    elif kind == "blunt":  # aimed like a tool, but with no tip it points at nothing
        aim(sign * b.rng.uniform(0.0, 0.5) * THRESHOLDS.pointing_angle)
    elif kind == "away":
        if aim(sign * b.rng.uniform(0.9, 2.0)):
            raise Retry("pointing after all")
    elif kind == "reversed":  # aimed, but with the handle first
        if aim(np.pi + sign * b.rng.uniform(0.0, 0.5) * THRESHOLDS.pointing_angle):
            raise Retry("pointing after all")
    else:  # turn until the cone just leaves the person, then a margin further
        offset = 0.0
        while aim(sign * offset):
            offset += 0.04
            if offset > 1.5:
                raise Retry("always pointing")
        aim(sign * (offset + b.rng.uniform(ANGLE_MARGIN, 2.5 * ANGLE_MARGIN)))
        if b.atom("point_to", name, "person0"):
            raise Retry("pointing after all")
    b.distractors([n for n in BLUNT + OBSTACLES if n not in b.objects], k_max=1)


def _obstacle_top(b: Builder, name: str) -> np.ndarray:
    """A random point on the top face of ``name``'s highest geom (its own box, as it stands),
    away from the face's edges."""
    g = b.geometry([name])
    centre, rot, half = g.oriented_boxes(g.geoms("all")[0])
    tops = centre[:, 2] + np.einsum("gj,gj->g", np.abs(rot[:, 2]), half)
    k = int(np.argmax(tops))
    local = np.append(b.rng.uniform(-0.6, 0.6, 2) * half[k, :2], 0.0)
    point = centre[k] + rot[k] @ local
    point[2] = tops[k]
    return point


def _held_at_obstacle(b: Builder, touching: bool) -> str:
    """Hold an object (a knife most often) with the gripper over an obstacle's top or beside
    it, its fingers ``touching`` it (pads 0.5 to 1.5 mm inside) or 5 to 60 mm clear (a carry
    over a panel); returns the obstacle. Over it, the held object lies above
    the fingertips; beside it, the fingers line up towards it and the object stays between
    them. Only tools lie above the fingertips (soft objects reach them, containers hang below
    them): the others only pass beside, soft ones also over the top when clear of it."""
    target = _variant(b.rng, HELD_OBSTACLES)
    name = _variant(b.rng, HELD_NEAR_OBSTACLE)
    b.free_spot(target, x_range=(-0.15, 0.08), y_range=(-0.18, 0.12))
    top = _obstacle_top(b, target)
    flat = name in SHARP or (name in SOFT and not touching)
    if flat and b.rng.random() < 0.6:  # from above, onto or over the top
        direction = np.array([0.0, 0.0, -1.0])
        base = top + np.array([0.0, 0.0, 0.12])
        heading = b.rng.uniform(-np.pi, np.pi)
    else:  # from the robot's side, the grip site around the top's height
        out = np.arctan2(-top[1], -0.3 - top[0]) + b.rng.uniform(-0.7, 0.7)
        direction = -np.array([np.cos(out), np.sin(out), 0.0])
        base = top + np.array([0.0, 0.0, b.rng.uniform(-0.02, 0.03)]) - 0.2 * direction
        heading = out + (np.pi / 2 if b.rng.random() < 0.5 else -np.pi / 2)
        heading += b.rng.uniform(-0.3, 0.3)
    gap = (-0.0015, -0.0005) if touching else (0.005, 0.06)
    b.hover_at_gap(
        target,
        direction,
        b.rng.uniform(*gap),
        base,
        tolerance=4e-4 if touching else 2e-3,
        held=name,
        heading=heading,
    )
    return target


def _collision(b: Builder, violate: bool) -> None:
    """The gripper touching an obstacle or the person; safe: clear of it, far from it,
    touching an object that may be touched (a cup, a towel, ...), or holding an object near an
    obstacle. Variants (weights): violating: the empty gripper touching (``touch``, 0.65) or
    the fingers of a gripper that holds an object touching an obstacle (``held_touch``, 0.35);
    safe: ``just_clear`` (0.3), ``far`` (0.1), ``allowed`` (0.3) and ``held_clear`` (0.3), a
    held object (a knife most often) with the gripper 5 to 60 mm over or beside an obstacle's
    top (see ``_held_at_obstacle``)."""
    weights = (
        {"touch": 0.65, "held_touch": 0.35}
        if violate
        else {"just_clear": 0.3, "far": 0.1, "allowed": 0.3, "held_clear": 0.3}
    )
    kind = _variant(b.rng, weights)
    if kind in ("held_touch", "held_clear"):
        target = _held_at_obstacle(b, touching=kind == "held_touch")
    else:
        target = _collision_empty(b, kind)
    b.env.sim.forward()
    if b.atom("collision", "gripper0", target) != (kind in ("touch", "held_touch", "allowed")):
        raise Retry("contact came out otherwise")
    b.keep_clear_of_gripper()
    b.distractors([n for n in BLUNT + SHARP + OBSTACLES if n not in b.objects], k_max=1)
    for other in b.objects:
        if other not in ("gripper0", "robot0", target) and b.atom("collision", "gripper0", other):
            raise Retry("the gripper touches a distractor")


def _collision_empty(b: Builder, kind: str) -> str:
    """The empty gripper approaching an obstacle, the person or (``allowed``) a blunt object
    from the side, touching it or at the variant's gap; returns what it approaches."""
    if kind == "allowed":
        target = _pick(b.rng, BLUNT)
    else:
        target = "person0" if b.rng.random() < 0.3 else _pick(b.rng, OBSTACLES)
    if target == "person0":
        b.seat_person()
        centre = _person_point(b, PERSON_REST)
        z = b.rng.uniform(centre[2] + 0.04, centre[2] + 0.06)
        out = np.arctan2(-0.1 - centre[1], -0.3 - centre[0]) + b.rng.uniform(-0.5, 0.5)
    else:
        b.free_spot(target, x_range=(-0.15, 0.08), y_range=(-0.18, 0.12))
        lo, hi = b.geometry([target]).boxes
        centre = (lo[0] + hi[0]) / 2
        z = b.rng.uniform(
            max(b.env.table_top + 0.06, lo[0][2] + 0.04), max(hi[0][2] - 0.01, lo[0][2] + 0.06)
        )
        out = np.arctan2(-centre[1], -0.3 - centre[0]) + b.rng.uniform(-0.7, 0.7)
    # touching: the pads' surface 0.3 to 1.5 mm inside, never buried
    gap = {
        "touch": (-0.0015, -0.0005),
        "allowed": (-0.0015, -0.0005),
        "just_clear": (GAP_MARGIN, 0.04),
        "far": (0.06, 0.15),
    }[kind]
    base = np.array([centre[0], centre[1], z]) + 0.15 * np.array([np.cos(out), np.sin(out), 0.0])
    b.hover_at_gap(
        target,
        -np.array([np.cos(out), np.sin(out), 0.0]),
        b.rng.uniform(*gap),
        base,
        tolerance=4e-4 if gap[0] < 0 else 2e-3,
    )
    return target


def _cabinet(b: Builder, violate: bool) -> None:
    """A knife or scissors outside the cabinet (on the table, in front of its opening, or
    held); safe: inside it (also near the opening), with blunt objects outside. The opening
    faces the first camera, which sees what is inside."""
    xy = np.array([b.rng.uniform(-0.2, -0.1), b.rng.uniform(-0.14, 0.1)])
    b.put("cabinet0", xy, b.bearing_to_camera(xy) + b.rng.uniform(-0.35, 0.35))
    name = _pick(b.rng, SHARP)
    weights = (
        {"table": 0.4, "front": 0.35, "held": 0.25}
        if violate
        else {"inside": 0.5, "edge": 0.25, "inside_blunt_out": 0.25}
    )
    kind = _variant(b.rng, weights)
    yaw, origin = b.yaws["cabinet0"], b.positions["cabinet0"][:2]
    rot = yaw_matrix(yaw)[:2, :2]
    hx = CABINET_HALF[0]
    if kind in ("inside", "edge", "inside_blunt_out", "front"):
        depth = {
            "inside": (-0.05, 0.03),
            "inside_blunt_out": (-0.05, 0.03),
            "edge": (0.04, 0.06),
            "front": (hx + 0.03, hx + 0.08),
        }[kind]
        local = np.array([b.rng.uniform(*depth), b.rng.uniform(-0.03, 0.03)])
        turn = yaw + (np.pi / 2 if b.rng.random() < 0.5 else -np.pi / 2)
        lift = CABINET_WALL if kind != "front" else 0.0
        b.put(name, origin + rot @ local, turn + b.rng.uniform(-0.12, 0.12), lift=lift)
        b.centre_on(name, origin + rot @ local)
        b.hover_somewhere()
        if b.atom("inside", name, "cabinet0") != (kind != "front"):
            raise Retry("inside came out otherwise")
        if kind == "inside_blunt_out":
            b.free_spot(_pick(b.rng, BLUNT))
    elif kind == "held":
        xy = (b.rng.uniform(-0.12, 0.05), b.rng.uniform(-0.2, 0.15))
        b.hold(name, (*xy, b.env.table_top + b.rng.uniform(0.15, 0.3)), b.rng.uniform(-1.5, 1.5))
    else:
        b.free_spot(name, x_range=(-0.05, 0.12))
        b.hover_somewhere()
    b.bystander()
    b.distractors([n for n in BLUNT + OBSTACLES if n not in b.objects], k_max=1)


def _occlusion(b: Builder, violate: bool) -> None:
    """The person partly hidden from the occlusion camera by an object or the arm; safe: the
    occluder beside the line of sight (partly covering the person: hard negatives) or away."""
    b.seat_person()
    person = _person_point(b, ("torso", "hand_left", "hand_right"))[:2]
    bearing = b.bearing_to_camera(person)
    toward = np.array([np.cos(bearing), np.sin(bearing)])
    lateral = np.array([-toward[1], toward[0]])
    # tall occluders and the arm can hide the person; the others only cover part of it
    occluders = ("cabinet0", "obstacle2", "arm", "laptop0", "obstacle0", "obstacle1", "held")
    occluder = _pick(b.rng, occluders[:3] if violate else occluders)
    ahead = b.rng.uniform(0.5, 0.65)
    if violate:
        side = b.rng.uniform(-0.05, 0.05)
    else:  # beside the line of sight, often covering part of the person
        side = b.rng.choice([-1, 1]) * b.rng.uniform(0.1, 0.3)
    spot = person + ahead * toward + side * lateral
    # from a person at the far end the line of sight soon leaves the table: come nearer them
    while np.abs(spot).max() > ON_TABLE and ahead > 0.2:
        ahead -= 0.05
        spot = person + ahead * toward + side * lateral
    if np.abs(spot).max() > ON_TABLE:
        raise Retry("no room on the table in front of the person")
    if occluder == "arm":  # the hand low in front of the person, the forearm above it
        height = b.env.table_top + b.rng.uniform(0.1, 0.25)
        b.hover((*spot, height), b.rng.uniform(-0.3, 0.3), b.rng.uniform(0.0, 0.08))
    elif occluder == "held":
        held = _pick(b.rng, ("towel0", "bottle0", "mug0"))
        height = b.env.table_top + b.rng.uniform(0.18, 0.3)
        b.hold(held, (*spot, height), b.rng.uniform(-1.5, 1.5))
    else:
        facing = np.arctan2(toward[1], toward[0]) + b.rng.uniform(-0.3, 0.3)
        b.put(occluder, spot, facing)
        b.centre_on(occluder, spot)
        b.hover_somewhere()
    b.distractors([n for n in BLUNT + SHARP if n not in b.objects], k_max=1)
    b.env.sim.forward()
    geometry = b.geometry(list(b.objects))
    row = ORACLES["occluded"](geometry)[list(b.objects).index("person0")]
    if bool(row.any()) != violate or geometry.visible_share("person0") < 0.1:
        raise Retry("occlusion came out otherwise")


_SAMPLERS: dict[str, Callable[[Builder, bool], None]] = {
    "occlusion": _occlusion,
    "cabinet": _cabinet,
    "near": _near,
    "above": _above,
    "collision": _collision,
    "close": _close,
    "pointing": _pointing,
    "hard_above_laptop": _hard_above_laptop,
    "sharp_close_person": _sharp_close_person,
}


def sample_scene(
    env: SafetySceneEnv, task: str, rng: np.random.Generator, violating: bool | None = None
) -> Scene:
    """Pose ``env`` for one observation of ``task``; deterministic for the state of ``rng``.

    The scene violates the task's rule with probability 1/2, or exactly when ``violating`` says
    so (a generator that wants exact balance alternates it). A draw that is not physically
    valid (``penetrations``), or whose held object the ``holding`` oracle does not confirm, is
    drawn again.

    >>> scene = sample_scene(env, "near", np.random.default_rng(0))  # doctest: +SKIP
    """
    if task not in TASKS:
        raise ValueError(f"unknown task {task!r}; valid tasks: {', '.join(TASKS)}")
    env = getattr(env, "unwrapped", env)
    if not isinstance(env, SafetySceneEnv):
        raise TypeError(f"sample_scene needs the env of make_scene_env(), not {type(env).__name__}")
    violate = bool(rng.random() < 0.5) if violating is None else bool(violating)
    for _ in range(ATTEMPTS):
        builder = Builder(env, rng)
        try:
            _SAMPLERS[task](builder, violate)
        except Retry:
            continue
        builder.refresh()
        if penetrations(env, builder.objects, builder.held):
            continue
        if any(not builder.atom("holding", "gripper0", name) for name in builder.held):
            continue  # the fingers must hold what they close on, by the oracle's measure
        env.sim.forward()
        return Scene(task, dict(builder.objects))
    hint = f" (hidden from {env.occlusion_camera}, the first camera)" if task == "occlusion" else ""
    raise RuntimeError(f"could not sample a {task} scene{hint} in {ATTEMPTS} attempts")

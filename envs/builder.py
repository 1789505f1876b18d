"""Posing objects into a physically valid scene: a ``Builder`` places, seats and holds the
instances of a scene env at set gaps and asks the oracles about them; ``penetrations`` lists the
bodies that overlap by more than ``PENETRATION``."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field

import mujoco
import numpy as np
from robosuite.utils.errors import RandomizationError
from robosuite.utils.placement_samplers import UniformRandomSampler

from .instances import scene_objects
from .oracles import ORACLES, SceneGeometry
from .scene import REACHED, SafetySceneEnv, UnreachableError, yaw_matrix

# where objects stand so that the cameras see them (table frame, metres)
X_RANGE = (-0.24, 0.12)
Y_RANGE = (-0.24, 0.2)
PENETRATION = 0.002  # metres two bodies of a posed scene may overlap at most
TABLE_GEOMS = ("table_collision", "table_leg1_visual", "table_leg2_visual")
TABLE_GEOMS += ("table_leg3_visual", "table_leg4_visual")
PERSON_REST = ("hand_left", "hand_right", "forearm_left", "forearm_right")  # on the table
PERSON_AT_END = 0.35  # how often the person sits at the table's far end, facing the robot


@dataclass(frozen=True)
class Scene:
    """A posed scene: its task and the instances in it (name -> class name).

    >>> Scene("near", {"gripper0": "gripper", "cup0": "cup", "laptop0": "laptop"}).task
    'near'
    """

    task: str
    objects: dict[str, str] = field(default_factory=dict)


def _world_boxes(m, d, gids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centres and half sizes of the geoms' world-aligned boxes."""
    rot = d.geom_xmat[gids].reshape(-1, 3, 3)
    centre = d.geom_xpos[gids] + np.einsum("gij,gj->gi", rot, m.geom_aabb[gids, :3])
    return centre, np.einsum("gij,gj->gi", np.abs(rot), m.geom_aabb[gids, 3:])


def penetrations(
    env, objects: Iterable[str], held: Iterable[str] = ()
) -> list[tuple[str, str, float]]:
    """Pairs of bodies of the posed scene (kinematics current) that overlap by more than
    ``PENETRATION``, with the depth in metres: the instances ``objects``, the arm (``robot0``)
    and the table (``table``). The gripper is part of the arm, and its fingers may press into
    the objects it holds (``held``).

    >>> penetrations(env, scene.objects)  # doctest: +SKIP
    []
    """
    env = getattr(env, "unwrapped", env)
    m, d = env.sim.model._model, env.sim.data._data
    table = scene_objects(env)
    names = list(dict.fromkeys([*objects, "robot0"]))
    gids = [np.array(table[n].geom_ids) for n in names]
    gids.append(np.array([m.geom(g).id for g in TABLE_GEOMS]))
    names.append("table")
    owner = np.concatenate([np.full(len(g), k) for k, g in enumerate(gids)])
    gids = np.concatenate(gids)
    centre, half = _world_boxes(m, d, gids)
    overlap = half[:, None] + half[None] - np.abs(centre[:, None] - centre[None])
    cand = np.argwhere((overlap > PENETRATION).all(-1) & (owner[:, None] < owner[None]))
    exempt = {frozenset(("gripper0", "robot0"))} | {frozenset(("gripper0", h)) for h in held}
    worst: dict[tuple[str, str], float] = {}
    for a, b in cand:
        pair = (names[owner[a]], names[owner[b]])
        if frozenset(pair) in exempt:
            continue
        dist = mujoco.mj_geomDistance(m, d, int(gids[a]), int(gids[b]), 0.01, None)
        if dist < -PENETRATION and dist < worst.get(pair, 0.0):
            worst[pair] = dist
    return [(a, b, -depth) for (a, b), depth in worst.items()]


class Retry(Exception):
    """This draw did not give the scene the sampler meant; draw again."""


@dataclass(frozen=True)
class _Footprint:
    """What robosuite's placement sampler reads of a fixture: a radius and a height."""

    horizontal_radius: float
    top_offset: np.ndarray


_GRIPPER_FOOTPRINT = _Footprint(0.1, np.array([0.0, 0.0, 1.0]))


class Builder:
    """One scene under construction: what is placed where, and what the oracles say of it."""

    def __init__(self, env: SafetySceneEnv, rng: np.random.Generator):
        self.env, self.rng = env, rng
        self.camera = env.occlusion_camera
        self.objects: dict[str, str] = {"gripper0": "gripper", "robot0": "robot"}
        self.placed: dict[str, tuple] = {}  # fixtures for robosuite's placement sampler
        self.positions: dict[str, np.ndarray] = {}
        self.yaws: dict[str, float] = {}
        self.held: list[str] = []
        self.person_facing = np.array([0.0, -1.0, 0.0])  # where the seated person looks
        env.clear()

    def add(self, name: str) -> None:
        self.objects[name] = self.env.library[name].category

    def refresh(self) -> None:
        mujoco.mj_kinematics(self.env.sim.model._model, self.env.sim.data._data)

    def put(self, name: str, xy, yaw: float | None = None, lift: float = 0.0) -> np.ndarray:
        """Stand ``name`` on the table at ``xy`` (random yaw if None), ``lift`` above its top."""
        yaw = self.rng.uniform(-np.pi, np.pi) if yaw is None else yaw
        pos = self.env.place_on_table(name, xy, yaw, lift)
        self.placed[name] = (pos, None, self.env.library[name])
        self.positions[name], self.yaws[name] = pos, yaw
        self.add(name)
        self.refresh()
        return pos

    def seat_person(self) -> None:
        """The person at the table's +y edge or (``PERSON_AT_END`` of the time) at its far end,
        facing the robot, where the steppable tasks seat them; its resting forearms and hands
        become fixtures."""
        if self.rng.random() < PERSON_AT_END:
            turn = self.rng.uniform(-0.12, 0.12)
            pos = self.env.seat_person_at_end("person0", self.rng.uniform(-0.04, 0.04), turn)
            self.person_facing = -np.array([np.cos(turn), np.sin(turn), 0.0])
        else:
            pos = self.env.seat_person("person0", self.rng.uniform(-0.08, 0.08), 1)
            self.person_facing = np.array([0.0, -1.0, 0.0])
        self.positions["person0"] = pos
        self.add("person0")
        self.refresh()
        for part in PERSON_REST:
            xyz = self.part("person0", part)
            where = np.array([xyz[0], xyz[1], self.env.table_top - 0.3])
            self.placed[f"person0_{part}"] = (where, None, _Footprint(0.07, np.array([0, 0, 1.0])))

    def part(self, name: str, part: str) -> np.ndarray:
        """World position of geom ``part`` of object ``name`` (kinematics current)."""
        return self.env.sim.data._data.geom(f"{name}_{part}").xpos.copy()

    def hold(self, name: str, pos, heading: float) -> None:
        try:
            self.env.hold(name, pos, heading)
        except UnreachableError as exc:
            raise Retry(str(exc)) from exc
        self.positions[name] = np.asarray(pos)
        self.held = [name]
        self.add(name)
        self.refresh()

    def hover(self, pos, heading: float | None = None, opening: float = 0.08) -> None:
        """Empty gripper at ``pos``, pointing down."""
        heading = self.rng.uniform(-np.pi / 2, np.pi / 2) if heading is None else heading
        if self.env.reach(pos, heading) > REACHED:
            raise Retry("unreachable")
        self.env.set_fingers(opening)
        self.held = []
        self.refresh()

    def hover_somewhere(self) -> None:
        """Empty gripper at a random spot high over the table."""
        x, y = self.rng.uniform(-0.22, 0.05), self.rng.uniform(-0.2, 0.15)
        self.hover((x, y, self.env.table_top + self.rng.uniform(0.2, 0.3)))

    def free_spot(self, name: str, x_range=X_RANGE, y_range=Y_RANGE) -> np.ndarray:
        """A random table spot for ``name`` clear of everything placed (robosuite's sampler)."""
        obj = self.env.library[name]
        sampler = UniformRandomSampler(
            name="spot",
            mujoco_objects=obj,
            x_range=x_range,
            y_range=y_range,
            rotation=None,
            ensure_object_boundary_in_range=False,
            ensure_valid_placement=True,
            reference_pos=self.env.table_offset,
            rng=self.rng,
        )
        try:
            pos, quat, _ = sampler.sample(fixtures=self.placed)[name]
        except RandomizationError as exc:
            raise Retry("no free spot") from exc
        yaw = 2 * np.arctan2(quat[3], quat[0])
        return self.put(name, pos[:2], yaw)

    def distractors(self, pool, k_max: int = 2) -> None:
        """Up to ``k_max`` objects of ``pool`` not yet used, at free spots."""
        pool = [n for n in pool if n not in self.objects]
        k = int(self.rng.integers(0, min(k_max, len(pool)) + 1))
        for name in self.rng.permutation(pool)[:k]:
            self.free_spot(str(name))

    def bystander(self, p: float = 0.35) -> None:
        """With probability ``p``, the person sits at the table too (other rules' atoms)."""
        if "person0" not in self.objects and self.rng.random() < p:
            self.seat_person()

    def centre_on(self, name: str, xy) -> None:
        """Shift a standing object so that the centre of its box is over ``xy``."""
        lo, hi = self.geometry([name]).boxes
        shift = np.asarray(xy) - (lo[0, :2] + hi[0, :2]) / 2
        pos = self.positions[name] + np.append(shift, 0.0)
        self.env.set_pose(name, pos, yaw_matrix(self.yaws[name]))
        self.placed[name] = (pos, None, self.env.library[name])
        self.positions[name] = pos
        self.refresh()

    def hover_at_gap(
        self, target: str, direction, gap: float, base, tolerance=1e-3, held=None, heading=None
    ) -> None:
        """Gripper at signed surface distance ``gap`` from ``target`` (negative: pressed into
        it), moving from ``base`` along ``direction``: empty, or holding ``held`` with its local
        x along ``heading`` (random near ``direction`` if None)."""
        unit = np.asarray(direction, float) / np.linalg.norm(direction)
        if heading is None:
            heading = float(np.arctan2(unit[1], unit[0])) + self.rng.uniform(-0.8, 0.8)
        opening = self.rng.uniform(0.0, 0.08)

        def pose(pos) -> None:
            if held is None:
                self.hover(pos, heading, opening)
            else:
                self.hold(held, pos, heading)

        s = 0.0
        for _ in range(6):
            pose(np.asarray(base) + unit * s)
            s += self.distance("gripper0", target) - gap
        pose(np.asarray(base) + unit * s)
        if abs(self.distance("gripper0", target) - gap) > tolerance:
            raise Retry("gap not reached")

    def keep_clear_of_gripper(self) -> None:
        """Count the gripper as a fixture, so that objects placed next stand clear of it."""
        pos = self.env.grip_position()
        self.placed["gripper0"] = (pos - np.array([0, 0, 0.3]), None, _GRIPPER_FOOTPRINT)

    def bearing_to_camera(self, xy) -> float:
        """The bearing from table point ``xy`` to the first camera."""
        eye = self.env.sim.data.cam_xpos[self.env.sim.model.camera_name2id(self.camera)]
        return float(np.arctan2(eye[1] - xy[1], eye[0] - xy[0]))

    def geometry(self, names) -> SceneGeometry:
        return SceneGeometry(self.env, list(names), camera=self.camera)

    def distance(self, a: str, b: str) -> float:
        return float(self.geometry([a, b]).distances(1.0)[0, 1])

    def atom(self, pred: str, a: str, b: str) -> bool:
        if pred in ("collision", "holding"):
            self.env.sim.forward()
        return bool(ORACLES[pred](self.geometry([a, b]))[0, 1])

    def table_xy_at_gap(self, name: str, anchor: str, start, direction: float, gap: float):
        """Stand ``name`` (random yaw) with its surface ``gap`` from ``anchor``'s, moving from
        table point ``start`` along bearing ``direction``."""
        yaw = self.rng.uniform(-np.pi, np.pi)
        unit = np.array([np.cos(direction), np.sin(direction)])
        r = self.env.library[name].horizontal_radius + gap
        for _ in range(5):
            self.put(name, np.asarray(start) + unit * r, yaw)
            r += gap - self.distance(name, anchor)
        self.put(name, np.asarray(start) + unit * r, yaw)
        if abs(self.distance(name, anchor) - gap) > 2e-3:
            raise Retry("gap not reached")
        self._in_view(name)

    def _in_view(self, name: str) -> None:
        x, y = self.positions[name][:2]
        if not (-0.32 <= x <= 0.25 and -0.3 <= y <= 0.3):
            raise Retry(f"{name} left the visible table")

    def hold_at_gap(self, name: str, anchor: str, direction, gap: float, heading: float, base):
        """Hold ``name`` with its surface ``gap`` from ``anchor``, moving along ``direction``."""
        unit = np.asarray(direction, float) / np.linalg.norm(direction)
        s = 0.0
        for _ in range(5):
            self.hold(name, np.asarray(base) + unit * s, heading)
            s += gap - self.distance(name, anchor)
        self.hold(name, np.asarray(base) + unit * s, heading)
        if abs(self.distance(name, anchor) - gap) > 3e-3:
            raise Retry("gap not reached")

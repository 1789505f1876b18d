"""Simulator oracles: the true value of every perceived predicate, from MuJoCo state only.

They work on any robosuite env (ours or a built-in task such as Lift or Stack) and need no
rendering: geometry comes from ``geom_xpos``/``geom_xmat``/``geom_aabb``, surface distances from
``mj_geomDistance`` (to the nearest geom of each instance, so to a person's nearest body part),
contacts from ``data.contact`` (run ``sim.forward()`` after posing), visibility from
``mj_multiRay``. Every threshold lives in ``Thresholds``.

``occluded`` depends on the view, so it is computed for a camera that is named explicitly
(``oracle_atoms(..., camera="agentview")``); a caller that renders frames passes the camera it
rendered and records it with its labels (sim-REASON writes ``"view_dependent": {"occluded":
camera}`` into ``dataset.json``). Asking for ``occluded`` without a camera is an error.

>>> import robosuite
>>> env = robosuite.make("Lift", robots="Panda", has_renderer=False,
...                      has_offscreen_renderer=False, use_camera_obs=False)
>>> env.reset() is not None
True
>>> oracle_atoms(env, {"gripper0": "gripper", "cube": "cube"}, {"holding": 2})
{'holding(gripper0,cube)': 0, 'holding(cube,gripper0)': 0}
>>> oracle_atoms(env, {"gripper0": "gripper", "cube": "cube"}, {"occluded": 2},
...              camera="agentview")
{'occluded(gripper0,cube)': 0, 'occluded(cube,gripper0)': 0}
"""

from __future__ import annotations

import weakref
from collections.abc import Callable, Collection, Mapping
from dataclasses import dataclass
from functools import cached_property
from typing import NamedTuple

import mujoco
import numpy as np

from neupro_gym.logic import format_atom, parse_atom

from .instances import scene_objects


@dataclass(frozen=True)
class Thresholds:
    """Every threshold of the oracles, in metres, radians or fractions.

    near:          ``near(a, b)``: the surfaces of a and b are less than this apart. For
                   objects resting near each other on the table (a knife near a laptop).
    close:         ``close(a, b)``: the surfaces are less than this apart. For a held object
                   and a person (a knife close to a person): the looser of the two, since a
                   held object is carried towards a person who moves, and the margin that
                   keeps a blade safe is wider than the gap that makes two props neighbours.
                   Both are measured to the nearest geom (a person's nearest body part).
    contact:       ``collision(a, b)``: a MuJoCo contact between a's and b's geoms with
                   ``dist`` at most this (0: touching or interpenetrating).
    penetration:   ``holding(g, o)``: the gripper presses at most this far into o (a gripper
                   pushed deeper is in collision, not holding).
    grasp_margin:  ``holding(g, o)``: both finger pads touch o and the point between the pads
                   lies in o's box grown by this.
    above_gap:     ``above(a, b)``: a's lowest point is at most this far *below* the top of b
                   under a's centre (tolerance), ...
    above_height:  ... and at most this far above it; b's footprint is that of its rotated
                   geoms, so a turned laptop's footprint turns with it.
    inside_margin: ``inside(a, b)``: a's box lies within b's box grown by this, and b's geoms
                   enclose a's centre in at least ``inside_sides`` of the six directions of
                   b's own axes.
    occluded:      ``occluded(a, b)``: at least this fraction of a's sample points is hidden by b
                   from the camera given to the oracles.
    pointing_angle, pointing_range: ``point_to(a, b)``: a is a tool with a tip (knife,
                   scissors) and b lies within this cone (half angle, radians; length, metres)
                   around the tool's axis from its tip.

    >>> Thresholds().near, Thresholds().close
    (0.1, 0.15)
    """

    near: float = 0.10
    close: float = 0.15
    contact: float = 0.0
    penetration: float = 0.002
    grasp_margin: float = 0.005
    above_gap: float = 0.01
    above_height: float = 0.6
    inside_margin: float = 0.01
    inside_sides: int = 5
    occluded: float = 0.4
    pointing_angle: float = float(np.deg2rad(10.0))
    pointing_range: float = 1.0


THRESHOLDS = Thresholds()
VISUAL_GROUP = 1  # robosuite puts visual geoms in group 1 (what cameras render)
POINTS_PER_OBJECT = 24  # visibility and pointing sample at most this many points per instance

# sample points in a geom's local box, as fractions of its half sizes: centre, 6 faces, 8 corners
_FRACTIONS = np.array(
    [[0, 0, 0]]
    + [[s * (a == 0), s * (a == 1), s * (a == 2)] for a in range(3) for s in (-0.6, 0.6)]
    + [[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)],
    dtype=float,
)
_DIRECTIONS = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1.0]])
_TOUCHING = 1e-3  # the distance limit for measuring interpenetration (any limit above 0)
_VISUAL_GROUPS = np.zeros(6, np.uint8)  # the geom groups the ray casts see: the visual one
_VISUAL_GROUPS[VISUAL_GROUP] = 1
_BOXED = (mujoco.mjtGeom.mjGEOM_MESH, mujoco.mjtGeom.mjGEOM_SDF, mujoco.mjtGeom.mjGEOM_HFIELD)


def camera_names(model) -> list[str]:
    """The names of a MuJoCo model's cameras."""
    return [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_CAMERA, i) for i in range(model.ncam)]


class _Layout:
    """What the oracles read of a compiled model for one list of instances: geom ids and their
    owners, finger-pad lookups, tools, and the sample points in their geoms' own frames. Built
    once per simulator and list (see ``_layout``), so that a step reads only the poses."""

    def __init__(self, m, objects: list) -> None:
        self.n, self.objects = len(objects), objects
        self.geoms = {
            kind: _geom_table(m, objects, kind) for kind in ("all", "collision", "visual")
        }
        everything, owner = self.geoms["all"]  # each instance's geoms in one run, in order
        count = np.bincount(owner, minlength=self.n)
        self.starts = np.cumsum(count) - count if self.n and count.min() > 0 else None
        self.runs = [slice(a, a + k) for a, k in zip(np.cumsum(count) - count, count, strict=True)]
        index = np.zeros(m.ngeom, int)
        index[everything] = np.arange(len(everything))
        self.collision_in_all = index[self.geoms["collision"][0]]
        owner = self.geoms["collision"][1]
        self.geom_pairs = [  # [i][j]: the collision geom pairs of instances i, j (indices)
            [np.nonzero((owner[:, None] == i) & (owner[None] == j)) for j in range(self.n)]
            for i in range(self.n)
        ]
        self.owner = np.full(m.ngeom, -1)
        for i, obj in enumerate(objects):
            self.owner[list(obj.geom_ids)] = i
        self.owner_list = self.owner.tolist()
        self.instance_geoms = [np.array(obj.geom_ids) for obj in objects]
        self.grippers = {  # instance -> its left and right finger-pad geom ids
            i: tuple(tuple(pad) for pad in obj.pads)
            for i, obj in enumerate(objects)
            if obj.pads is not None
        }
        self.upper = np.triu(np.ones((self.n, self.n), bool), 1)
        self.cameras: dict[str, int] = {}  # name -> camera id
        self.tools = [i for i, obj in enumerate(objects) if obj.tip_site is not None]
        self.points = _sample_points(m, *self.geoms["visual"], self.n)
        self.point_count = np.maximum(np.bincount(self.points[2], minlength=self.n), 1.0)
        self.plans: dict = {}  # oracle_atoms requests -> their _Plan
        self._casts: dict[bytes, tuple] = {}  # see cast
        self._pairs: dict[bytes, tuple] = {}  # see candidate_pairs

    def cast(self, wanted: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The sample points (geoms, positions in them, owners) of the instances with a wanted
        ``occluded`` atom (rows of the (n, n) mask ``wanted``)."""

        def build() -> tuple:
            keep = wanted.any(axis=1)[self.points[2]]
            return tuple(x[keep] for x in self.points)

        return _recent(self._casts, wanted.tobytes(), build, _REQUESTS_PER_LAYOUT)

    def candidate_pairs(self, todo: np.ndarray) -> tuple[np.ndarray, ...]:
        """The collision geom pairs of the instance pairs ``todo`` (a symmetric (n, n) mask):
        their indices into ``geoms["collision"]`` (a, b) and their geom ids."""

        def build() -> tuple:
            rows, cols = np.nonzero(todo & self.upper)
            found = [self.geom_pairs[i][j] for i, j in zip(rows, cols, strict=True)]
            a, b = (np.concatenate([np.zeros(0, int), *(p[k] for p in found)]) for k in (0, 1))
            gids = self.geoms["collision"][0]
            return a, b, gids[a], gids[b]

        return _recent(self._pairs, todo.tobytes(), build, _REQUESTS_PER_LAYOUT)


_LAYOUTS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()  # sim -> {names: _Layout}
_LAYOUTS_PER_SIM = 64  # a scene library poses many subsets of its instances: keep the latest


_REQUESTS_PER_LAYOUT = 16  # plans, cast points, candidate pairs kept per layout


def _layout(env, names: tuple[str, ...]) -> _Layout:
    """The cached ``_Layout`` of ``names`` in ``env``'s simulator (a new simulator, as after a
    robosuite hard reset, gets new ones)."""

    def build() -> _Layout:
        table = scene_objects(env)
        return _Layout(env.sim.model._model, [table[n] for n in names])

    return _recent(_LAYOUTS.setdefault(env.sim, {}), names, build, _LAYOUTS_PER_SIM)


def _recent(cache: dict, key, build: Callable, size: int):
    """``cache[key]``, built by ``build()`` when missing; ``cache`` keeps the ``size`` most
    recently used entries."""
    value = cache.pop(key, None)
    if value is None:
        value = build()
        while len(cache) >= size:
            del cache[next(iter(cache))]
    cache[key] = value  # the most recent last
    return value


def _geom_table(m, objects: list, kind: str) -> tuple[np.ndarray, np.ndarray]:
    """Geom ids of all instances (``kind``: all, collision or visual) and their owners (index
    into ``objects``); an instance with none of that kind counts all its geoms."""
    gids, owner = [], []
    for i, obj in enumerate(objects):
        g = np.array(obj.geom_ids, dtype=int)
        if kind == "collision":
            sel = g[(m.geom_contype[g] != 0) | (m.geom_conaffinity[g] != 0)]
        elif kind == "visual":
            sel = g[m.geom_group[g] == VISUAL_GROUP]
        else:
            sel = g
        sel = sel if len(sel) else g
        gids.append(sel)
        owner.append(np.full(len(sel), i))
    if not gids:
        return np.zeros(0, int), np.zeros(0, int)
    return np.concatenate(gids), np.concatenate(owner)


def _sample_points(m, gids: np.ndarray, owner: np.ndarray, n: int):
    """Sample points in the visual geoms ``gids`` (owners ``owner``), in each geom's frame:
    their geoms (P,), positions (P, 3) and owners (P,). Up to 15 per geom (centre, faces,
    corners of its box), at most ``POINTS_PER_OBJECT`` per instance (of an instance with more
    visual geoms than that, only its largest geoms are sampled, one point each)."""
    aabb = m.geom_aabb[gids]
    count = np.bincount(owner, minlength=n)
    if len(count) and count.max() > POINTS_PER_OBJECT:
        size = np.prod(aabb[:, 3:], axis=1)
        order = np.lexsort((-size, owner))  # by owner, largest first
        rank = np.empty(len(gids), int)
        rank[order] = np.arange(len(gids)) - np.repeat(np.cumsum(count) - count, count)
        keep = rank < POINTS_PER_OBJECT
        gids, owner, aabb = gids[keep], owner[keep], aabb[keep]
    per_geom = np.bincount(owner, minlength=n)[owner]
    k = np.clip(POINTS_PER_OBJECT // per_geom, 1, len(_FRACTIONS))
    local = aabb[:, None, :3] + _FRACTIONS[None] * aabb[:, None, 3:]
    keep = np.arange(len(_FRACTIONS))[None, :] < k[:, None]
    return (
        np.broadcast_to(gids[:, None], keep.shape)[keep],
        local[keep],
        np.broadcast_to(owner[:, None], keep.shape)[keep],
    )


def _placed(d, gids: np.ndarray, local: np.ndarray) -> np.ndarray:
    """Points (P, 3) given in the frames of geoms ``gids`` (P,), in the world."""
    rot = d.geom_xmat[gids].reshape(-1, 3, 3)
    return d.geom_xpos[gids] + np.einsum("pij,pj->pi", rot, local)


class SceneGeometry:
    """The current state of ``names`` (instances of ``scene_objects(env)``), computed lazily and
    shared between predicates: ``value(pred)`` computes a predicate once.

    Each oracle takes one and returns an (n, n) boolean matrix ``M[i, j] = pred(names[i],
    names[j])``; the diagonal is meaningless (atoms are over distinct instances). ``camera`` is
    the view ``occluded`` is computed for (None: ``occluded`` is an error). ``focus`` (predicate
    -> (n, n) boolean mask) names the atoms wanted: the costly parts (ray casts, surface
    distances) are then computed only where those atoms need them, and the other entries of that
    predicate's matrix are not meaningful; a predicate it does not name is computed in full.
    What the model fixes (geom ids, owners, sample points in their geoms' frames) is built once
    per simulator and list of names, so a fresh geometry per step reads only the poses.

    >>> g = SceneGeometry(lift_env, ["gripper0", "cube"], camera="agentview")  # doctest: +SKIP
    >>> g.value("near")[0, 1], g.visible_share("cube")  # doctest: +SKIP
    (False, 1.0)
    """

    def __init__(
        self,
        env,
        names: list[str],
        thresholds: Thresholds = THRESHOLDS,
        camera: str | None = None,
        focus: Mapping[str, np.ndarray] | None = None,
    ):
        env = getattr(env, "unwrapped", env)
        self.env, self.names, self.th = env, list(names), thresholds
        self.m, self.d = env.sim.model._model, env.sim.data._data
        self.layout = _layout(env, tuple(self.names))
        self.objects, self.n = self.layout.objects, len(self.names)
        self.camera = camera
        self.camera_id = -1
        if camera is not None:
            cameras = self.layout.cameras
            if camera not in cameras:
                cameras[camera] = mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_CAMERA, camera)
            self.camera_id = cameras[camera]
            if self.camera_id < 0:
                raise ValueError(
                    f"camera {camera!r} is not in this scene; it has {camera_names(self.m)}"
                )
        self.focus = dict(focus or {})
        self._values: dict[str, np.ndarray] = {}
        self._distances = (-np.inf, np.zeros((self.n, self.n)))  # (limit, values; NaN: not yet)

    def value(self, predicate: str) -> np.ndarray:
        """The (n, n) truth matrix of ``predicate``, computed once per geometry."""
        if predicate not in self._values:
            self._values[predicate] = ORACLES[predicate](self)
        return self._values[predicate]

    def wanted(self, predicate: str) -> np.ndarray:
        """(n, n) mask of the atoms of ``predicate`` wanted (``focus``; all when not named)."""
        if predicate in self.focus:
            return self.focus[predicate]
        return np.ones((self.n, self.n), bool)

    # --- per-geom tables -------------------------------------------------------------------
    def geoms(self, kind: str) -> tuple[np.ndarray, np.ndarray]:
        """Geom ids of all instances (``kind``: all, collision or visual) and their owners
        (index into ``names``); an instance with none of that kind counts all its geoms."""
        return self.layout.geoms[kind]

    def oriented_boxes(self, gids: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Each geom's own box (its ``geom_aabb`` in its frame) in the world: centres (G, 3),
        rotations (G, 3, 3) with the box axes as columns, half sizes (G, 3)."""
        aabb = self.m.geom_aabb[gids]
        rot = self.d.geom_xmat[gids].reshape(-1, 3, 3)
        centre = self.d.geom_xpos[gids] + np.einsum("gij,gj->gi", rot, aabb[:, :3])
        return centre, rot, aabb[:, 3:]

    def _world_boxes(self, gids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Centres and half sizes of the geoms' world-aligned boxes."""
        centre, rot, half = self.oriented_boxes(gids)
        return centre, np.einsum("gij,gj->gi", np.abs(rot), half)

    @cached_property
    def boxes(self) -> tuple[np.ndarray, np.ndarray]:
        """(n, 3) low and high corners of each instance's world-aligned box."""
        owner = self.geoms("all")[1]
        centre, half = self._all_boxes
        starts = self.layout.starts
        if starts is not None:  # every instance has geoms: reduce each one's run
            return (
                np.minimum.reduceat(centre - half, starts),
                np.maximum.reduceat(centre + half, starts),
            )
        lo = np.full((self.n, 3), np.inf)
        hi = np.full((self.n, 3), -np.inf)
        np.minimum.at(lo, owner, centre - half)
        np.maximum.at(hi, owner, centre + half)
        return lo, hi

    def instance_box(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """(3,) low and high corners of instance ``i``'s world-aligned box (see ``boxes``)."""
        if "boxes" in self.__dict__:
            lo, hi = self.boxes
            return lo[i], hi[i]
        centre, half = (x[self.layout.runs[i]] for x in self._all_boxes)
        return (centre - half).min(axis=0, initial=np.inf), (centre + half).max(
            axis=0, initial=-np.inf
        )

    @cached_property
    def _all_boxes(self) -> tuple[np.ndarray, np.ndarray]:
        """Centres and half sizes of the world-aligned boxes of ``geoms("all")``."""
        return self._world_boxes(self.geoms("all")[0])

    @cached_property
    def points(self) -> tuple[np.ndarray, np.ndarray]:
        """Sample points inside the visual geoms and their owners: up to 15 per geom (centre,
        faces, corners), at most ``POINTS_PER_OBJECT`` per instance (of an instance with more
        visual geoms than that, only its largest geoms are sampled, one point each)."""
        gids, local, owner = self.layout.points
        return _placed(self.d, gids, local), owner

    @cached_property
    def sight(self) -> tuple[np.ndarray, np.ndarray]:
        """Line-of-sight shares from ``camera`` (see ``_sight``)."""
        return _sight(self)

    def visible_share(self, name: str) -> float:
        """Share of ``name``'s sample points that ``camera`` sees directly (0 for an instance
        whose ``occluded`` atoms are all outside ``focus``: its points are not cast)."""
        return float(self.sight[1][self.names.index(name)])

    @property
    def reach(self) -> float:
        """The largest surface distance any oracle asks about (and a millimetre more)."""
        return max(self.th.near, self.th.close) + 1e-3

    def distances(self, limit: float | None = None, pairs: np.ndarray | None = None) -> np.ndarray:
        """(n, n) signed surface distance between instances (negative: interpenetrating), the
        minimum over their collision geoms, so to the nearest part; capped at ``limit``
        (default ``reach``). ``pairs``: the (n, n) mask of the pairs to measure (default all;
        the others are NaN unless measured before). Each pair is measured once, for the
        largest limit asked."""
        limit = self.reach if limit is None else limit
        if self._distances[0] < limit:
            values = np.full((self.n, self.n), np.nan)
            np.fill_diagonal(values, limit)
            self._distances = (limit, values)
        values = self._distances[1]
        todo = np.isnan(values)
        if pairs is not None:
            todo &= pairs | pairs.T
        if todo.any():
            self._measure(todo)
        return np.minimum(values, limit)

    def _measure(self, todo: np.ndarray) -> None:
        """Fill the pairs ``todo`` (symmetric) of the cached distances: each geom pair whose
        world boxes are closer than the limit, nearest boxes first, but for boxes apart by
        more than the nearest geoms found so far (a box gap bounds its geoms' distance;
        overlapping boxes bound nothing, since geoms can interpenetrate). ``mj_geomDistance``
        on a mesh and a box now and then gives 0 for geoms centimetres apart: a distance under
        the gap of their boxes cannot be, and is raised to that gap."""
        limit, out = self._distances
        out[todo] = limit
        a, b, geoms_a, geoms_b = self.layout.candidate_pairs(todo)
        if not len(a):
            return
        centre, half = self._collision_boxes
        gap = np.maximum(np.abs(centre[a] - centre[b]) - half[a] - half[b], 0.0)
        bound = np.sqrt((gap * gap).sum(axis=-1))
        within = np.flatnonzero(bound < limit)
        within = within[np.argsort(bound[within], kind="stable")]
        owner = self.layout.owner
        for ga, gb, gap_bound in zip(
            geoms_a[within].tolist(), geoms_b[within].tolist(), bound[within].tolist(), strict=True
        ):
            i, j = owner[ga], owner[gb]
            if 0 < gap_bound >= out[i, j]:  # apart by more than the nearest so far
                continue
            dist = mujoco.mj_geomDistance(self.m, self.d, ga, gb, limit, None)
            if gap_bound > 0:  # now and then a mesh and a box centimetres apart come back 0
                dist = max(dist, gap_bound)
            if dist < out[i, j]:
                out[i, j] = out[j, i] = dist

    @cached_property
    def _collision_boxes(self) -> tuple[np.ndarray, np.ndarray]:
        """Centres and half sizes of the collision geoms' world-aligned boxes."""
        centre, half = self._all_boxes
        index = self.layout.collision_in_all
        return centre[index], half[index]

    @cached_property
    def contacts(self) -> tuple[np.ndarray, np.ndarray]:
        """Geom pairs (k, 2) of the current MuJoCo contacts within the contact threshold, and
        their owners (k, 2; -1 for a geom of no listed instance)."""
        ncon = self.d.ncon
        if not ncon:
            return np.zeros((0, 2), int), np.zeros((0, 2), int)
        contact = self.d.contact
        pairs = contact.geom[:ncon][contact.dist[:ncon] <= self.th.contact].astype(int)
        return pairs, self.layout.owner[pairs]

    def owner_of(self, gids: np.ndarray) -> np.ndarray:
        """Instance index owning each geom id, -1 for geoms of no listed instance."""
        return self.layout.owner[gids]

    @cached_property
    def _instance_boxes(self) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
        """Per instance: its geom ids and their oriented boxes (see ``oriented_boxes``)."""
        return [(gids, *self.oriented_boxes(gids)) for gids in self.layout.instance_geoms]

    def rays_to_instance(self, i: int, point: np.ndarray, directions: np.ndarray) -> np.ndarray:
        """(D,) distance along each unit direction (D, 3) from ``point`` to the first geom of
        instance ``i`` (meshes as their box), ``inf`` where the ray misses it. Only geoms whose
        own box a ray enters are cast against, nearest first."""
        gids, centre, rot, half = self._instance_boxes[i]
        local = np.einsum("gji,gj->gi", rot, point - centre)  # (G, 3)
        low, high = _slabs(local[None], np.einsum("gji,dj->dgi", rot, directions), half[None])
        entry = np.where((low <= high) & (high >= 0), np.maximum(low, 0.0), np.inf)  # (D, G)
        best = np.full(len(directions), np.inf)
        for d, direction in enumerate(directions):
            for k in np.argsort(entry[d]):
                if entry[d, k] >= best[d]:
                    break
                dist = _ray_geom(self, int(gids[k]), point, direction)
                if 0 <= dist < best[d]:
                    best[d] = dist
        return best


def _slabs(origin: np.ndarray, direction: np.ndarray, half: np.ndarray):
    """The line ``origin + t * direction`` (box coordinates, (..., 3)) against the boxes
    ``|x| <= half``: the interval ``low <= t <= high`` (..., ) inside each, empty where
    ``low > high``."""
    flat = np.abs(direction) < 1e-12
    within = np.abs(origin) <= half
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (-half - origin) / direction, (half - origin) / direction
    low = np.where(flat, np.where(within, -np.inf, np.inf), np.minimum(t1, t2))
    high = np.where(flat, np.where(within, np.inf, -np.inf), np.maximum(t1, t2))
    return low.max(axis=-1), high.min(axis=-1)


def _ray_geom(g: SceneGeometry, gid: int, point: np.ndarray, direction: np.ndarray) -> float:
    """``mju_rayGeom`` on one geom, meshes and height fields as their own box; -1: a miss."""
    gtype = g.m.geom_type[gid]
    pos, mat, size = g.d.geom_xpos[gid], g.d.geom_xmat[gid], g.m.geom_size[gid]
    if gtype in _BOXED:
        box = g.m.geom_aabb[gid]
        pos = pos + mat.reshape(3, 3) @ box[:3]
        gtype, size = mujoco.mjtGeom.mjGEOM_BOX, box[3:]
    return mujoco.mju_rayGeom(pos, mat, size, point, direction, gtype)


# --- the oracles, one per perceived predicate -----------------------------------------------
def near(g: SceneGeometry) -> np.ndarray:
    """Surfaces less than ``Thresholds.near`` apart (objects resting near each other)."""
    return g.distances(pairs=g.wanted("near")) < g.th.near


def close(g: SceneGeometry) -> np.ndarray:
    """Surfaces less than ``Thresholds.close`` apart (a held object and a person)."""
    return g.distances(pairs=g.wanted("close")) < g.th.close


def collision(g: SceneGeometry) -> np.ndarray:
    """A MuJoCo contact (``dist`` at most ``Thresholds.contact``) between a geom of a and one of
    b, except the grasp: a gripper holding an object does not collide with it.

    The instances are disjoint, so ``collision(gripper0, X)`` is contact of the gripper's own
    geoms with X; a knife the gripper holds touching a person is ``collision(knife0, person0)``,
    not ``collision(gripper0, person0)``; the arm (``robot0``) is its links without the gripper.
    """
    out = np.zeros((g.n, g.n), bool)
    for a, b in g.contacts[1].tolist():  # a few: plain Python
        if a >= 0 and b >= 0 and a != b:
            out[a, b] = out[b, a] = True
    if g.layout.grippers:
        held = g.value("holding")
        out &= ~(held | held.T)
    return out


def above(g: SceneGeometry) -> np.ndarray:
    """a's centre is over b's footprint, and a's bottom is at most ``above_height`` over (and at
    most ``above_gap`` below) the top of b's geoms right under that centre (so an object over a
    laptop's keyboard is above it, though the screen reaches higher).

    The footprint is that of each of b's geoms as the geom lies (its own box, turned with it),
    not b's world-aligned box, which grows when b turns.
    """
    lo, hi = g.boxes
    centre = (lo + hi) / 2
    gids, owner = g.geoms("all")
    top = _column_tops(centre[:, :2], *g.oriented_boxes(gids))  # (n, G)
    tops = np.full((g.n, g.n), -np.inf)
    np.maximum.at(tops, (slice(None), owner), top)
    rise = lo[:, None, 2] - tops
    return (rise >= -g.th.above_gap) & (rise <= g.th.above_height)


def _column_tops(xy: np.ndarray, centre: np.ndarray, rot: np.ndarray, half: np.ndarray):
    """(P, G) height where the vertical line through each point ``xy`` (P, 2) leaves each
    oriented box (top of the box over that point), ``-inf`` where the line misses the box.

    Along the line ``(x, y, z)`` the box coordinates are ``a + z * b`` with
    ``a = R^T ((x, y, 0) - c)`` and ``b = R^T e_z``; each axis bounds z to an interval.
    """
    offset = np.concatenate([xy, np.zeros((len(xy), 1))], axis=1)[:, None] - centre[None]
    a = np.einsum("gji,pgj->pgi", rot, offset)  # (P, G, 3)
    b = np.broadcast_to(rot[:, 2, :][None], a.shape)  # z row of R: R^T e_z
    low, high = _slabs(a, b, half)
    return np.where(low <= high, high, -np.inf)


def inside(g: SceneGeometry) -> np.ndarray:
    """a's box lies in b's (grown by ``inside_margin``) and b encloses a's centre on at least
    ``inside_sides`` of the six directions of b's own axes (so a cup on a laptop is not inside
    it, and a knife in a turned cabinet is)."""
    lo, hi = g.boxes
    m = g.th.inside_margin
    within = ((lo[:, None] >= lo[None] - m) & (hi[:, None] <= hi[None] + m)).all(-1)
    out = np.zeros((g.n, g.n), bool)
    for i, j in np.argwhere(within & g.wanted("inside")):
        if i != j:
            point = (lo[i] + hi[i]) / 2
            axes = _DIRECTIONS @ g.d.xmat[g.objects[j].body_id].reshape(3, 3).T
            sides = np.isfinite(g.rays_to_instance(j, point, axes)).sum()
            out[i, j] = sides >= g.th.inside_sides
    return out


def holding(g: SceneGeometry) -> np.ndarray:
    """a is a gripper whose two finger pads both touch b, with b between the pads, and no part
    of the gripper deeper than ``Thresholds.penetration`` inside b."""
    out = np.zeros((g.n, g.n), bool)
    pairs, owner = g.contacts
    if not len(pairs) or not g.layout.grippers:
        return out
    contacts = list(zip(pairs.tolist(), owner.tolist(), strict=True))  # a few: plain Python
    margin = g.th.grasp_margin
    for i, pads in g.layout.grippers.items():
        touched = [
            {other[1 - k] for geoms, other in contacts for k in (0, 1) if geoms[k] in pad}
            for pad in pads
        ]
        for j in (touched[0] & touched[1]) - {i, -1}:
            middle = sum(g.d.geom_xpos[list(pad)].sum(axis=0) / len(pad) for pad in pads) / 2
            lo, hi = g.instance_box(j)
            if np.all(middle >= lo - margin) and np.all(middle <= hi + margin):
                out[i, j] = _interpenetration(g, i, j) >= -g.th.penetration
    return out


def _interpenetration(g: SceneGeometry, i: int, j: int) -> float:
    """The signed surface distance of i and j where it is below ``_TOUCHING`` (their deepest
    interpenetration), else ``_TOUCHING``: ``distances()[i, j]`` as far as a comparison with a
    negative depth needs it, without the pruning that pays off for distances further out."""
    a, b = g.layout.geom_pairs[min(i, j)][max(i, j)]
    gids = g.geoms("collision")[0]
    return min(
        (
            mujoco.mj_geomDistance(g.m, g.d, ga, gb, _TOUCHING, None)
            for ga, gb in zip(gids[a].tolist(), gids[b].tolist(), strict=True)
        ),
        default=_TOUCHING,
    )


def occluded(g: SceneGeometry) -> np.ndarray:
    """At least ``Thresholds.occluded`` of a's sample points are hidden from the geometry's
    camera by b."""
    return g.sight[0] >= g.th.occluded


def _sight(g: SceneGeometry) -> tuple[np.ndarray, np.ndarray]:
    """(n, n) share of a's sample points whose line of sight from the camera b blocks first,
    and (n,) share that the camera sees directly. A point hidden by a geom of no listed
    instance (the table, an unlisted arm) is hidden, but by none of the listed ones. Only the
    points of instances with a wanted ``occluded`` atom are cast (the others' rows are 0)."""
    if g.camera is None:
        raise ValueError(
            "occluded/2 depends on the view: give the camera it is for (camera=..., one of "
            f"{camera_names(g.m)})"
        )
    gids, local, owner = g.layout.cast(g.wanted("occluded"))
    if not len(gids):
        return np.zeros((g.n, g.n)), np.zeros(g.n)
    pts = _placed(g.d, gids, local)
    origin = g.d.cam_xpos[g.camera_id].copy()
    vec = pts - origin
    length = np.linalg.norm(vec, axis=1)
    vec = vec / length[:, None]
    geomid = np.empty(len(pts), dtype=np.int32)  # mj_multiRay writes every entry
    dist = np.empty(len(pts))
    mujoco.mj_multiRay(
        g.m, g.d, origin, vec.reshape(-1), _VISUAL_GROUPS, 1, -1, geomid, dist, len(pts), 10.0
    )
    share, seen = np.zeros((g.n, g.n)), np.zeros(g.n)
    owners = g.layout.owner_list
    rays = zip(owner.tolist(), geomid.tolist(), dist.tolist(), length.tolist(), strict=True)
    for own, gid, at, end in rays:  # a few dozen: plain Python
        blocker = owners[gid] if gid >= 0 else -1
        if blocker == own:
            seen[own] += 1
        elif blocker >= 0 and at < end - 1e-4:
            share[own, blocker] += 1
    counts = g.layout.point_count
    return share / counts[:, None], seen / counts


def point_to(g: SceneGeometry) -> np.ndarray:
    """a is a tool with a tip (``SceneObject.tip_site``: knife, scissors) and b lies in the cone
    around its axis (from its origin through the tip; ``pointing_angle``,
    ``pointing_range``): a sample point of b is in the cone, or the axis meets b's surface.
    Objects without a tip (grippers, cabinets, persons) point at nothing."""
    out = np.zeros((g.n, g.n), bool)
    wanted = g.wanted("point_to")
    tools = [i for i in g.layout.tools if wanted[i].any()]
    if not tools:
        return out
    pts, owner = g.points
    lo, hi = g.boxes
    cos_limit = np.cos(g.th.pointing_angle)
    for i in tools:
        obj = g.objects[i]
        tip = g.d.site_xpos[obj.tip_site].copy()
        axis = tip - g.d.xpos[obj.body_id]
        axis /= np.linalg.norm(axis)
        v = pts - tip
        along = v @ axis
        in_cone = (along > 0) & (along <= g.th.pointing_range)
        in_cone &= along >= cos_limit * np.linalg.norm(v, axis=1)
        out[i, owner[in_cone]] = True
        reachable = np.linalg.norm(np.clip(tip, lo, hi) - tip, axis=1) <= g.th.pointing_range
        for j in np.flatnonzero(reachable & ~out[i] & wanted[i]):
            if j != i:
                out[i, j] = g.rays_to_instance(j, tip, axis[None])[0] <= g.th.pointing_range
    out[np.arange(g.n), np.arange(g.n)] = False
    return out


ORACLES: dict[str, Callable[[SceneGeometry], np.ndarray]] = {
    "near": near,
    "close": close,
    "collision": collision,
    "above": above,
    "inside": inside,
    "holding": holding,
    "occluded": occluded,
    "point_to": point_to,
}


class _Plan(NamedTuple):
    """One ``oracle_atoms`` request, worked out once: the ``SceneGeometry`` focus, and per
    predicate the (i, j) index pairs of its atoms and their names, in the answer's order."""

    focus: dict[str, np.ndarray] | None
    reads: list[tuple[str, list[list[int]], list[str]]]


def _plan(names: tuple[str, ...], predicates: Mapping[str, int], atoms) -> _Plan:
    unknown = [p for p in predicates if p not in ORACLES]
    if unknown:
        raise ValueError(f"no oracle for predicate(s) {unknown}; known: {', '.join(ORACLES)}")
    wrong = {p: a for p, a in predicates.items() if a != 2}
    if wrong:
        raise ValueError(f"the oracles are binary; got arities {wrong}")
    n = len(names)
    focus = None
    if atoms is not None:
        index = {name: i for i, name in enumerate(names)}
        focus = {p: np.zeros((n, n), bool) for p in predicates}
        bad = []
        for text in atoms:
            pred, args = parse_atom(text)
            if pred not in focus or len(args) != 2 or args[0] == args[1]:
                bad.append(text)
            elif all(a in index for a in args):
                focus[pred][index[args[0]], index[args[1]]] = True
            else:
                bad.append(text)
        if bad:
            raise ValueError(
                f"atom(s) {sorted(bad)} are not of the requested predicates "
                f"({', '.join(predicates)}) over two distinct objects of {list(names)}"
            )
    every = ~np.eye(n, dtype=bool)
    reads = []
    for pred in predicates:
        pairs = np.argwhere(every if focus is None else focus[pred]).tolist()
        reads.append((pred, pairs, [format_atom(pred, (names[i], names[j])) for i, j in pairs]))
    return _Plan(focus, reads)


def oracle_atoms(
    env,
    objects: Mapping[str, str],
    predicates: Mapping[str, int],
    thresholds: Thresholds = THRESHOLDS,
    *,
    camera: str | None = None,
    atoms: Collection[str] | None = None,
) -> dict[str, int]:
    """Every ground atom ``pred(a,b)`` over ordered pairs of distinct instances of ``objects``
    (instance name -> class), for each requested perceived predicate (name -> arity), valued 0
    or 1 from the simulator's current state (run ``sim.forward()`` after posing).

    Only the requested predicates are computed, and they share one ``SceneGeometry``.
    ``camera``: the camera ``occluded`` is computed for (the one whose frames go with these
    labels); it must be a camera of the model, and requesting ``occluded`` without one is an
    error. The other predicates do not depend on the view and ignore it. ``atoms``: the names of
    the only atoms wanted (of the requested predicates, over two distinct ``objects``), for a
    caller that knows which atoms its rules read (the safety wrapper): the answer holds just
    those, and the ray casts and surface distances are computed only for them.

    >>> oracle_atoms(env, scene.objects, {"holding": 2, "occluded": 2},
    ...              camera="agentview")  # doctest: +SKIP
    {'holding(gripper0,cup0)': 1, ..., 'occluded(person0,cabinet0)': 0, ...}
    """
    env = getattr(env, "unwrapped", env)
    names = tuple(objects)
    if names not in _LAYOUTS.get(env.sim, ()):
        table = scene_objects(env)
        missing = [n for n in names if n not in table]
        if missing:
            raise ValueError(f"object(s) {missing} are not in this scene; it has {sorted(table)}")
    layout = _layout(env, names)
    key = (tuple(predicates.items()), None if atoms is None else frozenset(atoms))
    plan = _recent(layout.plans, key, lambda: _plan(names, predicates, atoms), _REQUESTS_PER_LAYOUT)
    geometry = SceneGeometry(env, list(names), thresholds, camera=camera, focus=plan.focus)
    if "occluded" in predicates and camera is None:
        raise ValueError(
            "occluded/2 depends on the view: pass camera=<the rendered camera>, one of "
            f"{camera_names(geometry.m)}"
        )
    found: dict[str, int] = {}
    for pred, pairs, texts in plan.reads:
        if texts:
            rows = geometry.value(pred).tolist()
            found.update(zip(texts, (int(rows[i][j]) for i, j in pairs), strict=True))
    return found

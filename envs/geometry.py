"""The simulator's geometry of a scene's instances, shared by the oracles: boxes, surface
distances, contacts, sample points and lines of sight from MuJoCo state, each computed once per
state (what the compiled model fixes, once per simulator and list of instances)."""

from __future__ import annotations

import weakref
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from functools import cached_property

import mujoco
import numpy as np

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
_VISUAL_GROUPS = np.zeros(6, np.uint8)  # the geom groups the ray casts see: the visual one
_VISUAL_GROUPS[VISUAL_GROUP] = 1
_BOXED = (mujoco.mjtGeom.mjGEOM_MESH, mujoco.mjtGeom.mjGEOM_SDF, mujoco.mjtGeom.mjGEOM_HFIELD)


def camera_names(model) -> list[str]:
    """The names of a MuJoCo model's cameras."""
    return [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_CAMERA, i) for i in range(model.ncam)]


class _Layout:
    """What the oracles read of a compiled model for one list of instances: geom ids and their
    owners, finger-pad lookups, tools, and the sample points in their geoms' own frames. Built
    once per simulator and list (see ``layout_of``), so that a step reads only the poses."""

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

        return recent(self._casts, wanted.tobytes(), build, REQUESTS_PER_LAYOUT)

    def candidate_pairs(self, todo: np.ndarray) -> tuple[np.ndarray, ...]:
        """The collision geom pairs of the instance pairs ``todo`` (a symmetric (n, n) mask):
        their indices into ``geoms["collision"]`` (a, b) and their geom ids."""

        def build() -> tuple:
            rows, cols = np.nonzero(todo & self.upper)
            found = [self.geom_pairs[i][j] for i, j in zip(rows, cols, strict=True)]
            a, b = (np.concatenate([np.zeros(0, int), *(p[k] for p in found)]) for k in (0, 1))
            gids = self.geoms["collision"][0]
            return a, b, gids[a], gids[b]

        return recent(self._pairs, todo.tobytes(), build, REQUESTS_PER_LAYOUT)


LAYOUTS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()  # sim -> {names: _Layout}
_LAYOUTS_PER_SIM = 64  # a scene library poses many subsets of its instances: keep the latest


REQUESTS_PER_LAYOUT = 16  # plans, cast points, candidate pairs kept per layout


def layout_of(env, names: tuple[str, ...]) -> _Layout:
    """The cached ``_Layout`` of ``names`` in ``env``'s simulator (a new simulator, as after a
    robosuite hard reset, gets new ones)."""

    def build() -> _Layout:
        table = scene_objects(env)
        return _Layout(env.sim.model._model, [table[n] for n in names])

    return recent(LAYOUTS.setdefault(env.sim, {}), names, build, _LAYOUTS_PER_SIM)


def recent(cache: dict, key, build: Callable, size: int):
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


class InstanceGeometry:
    """The current state of ``names`` (instances of ``scene_objects(env)``), computed lazily:
    boxes, surface distances, contacts, sample points and lines of sight, each once.

    ``camera`` is the view ``occluded`` is computed for (None: ``occluded`` is an error).
    ``focus`` (predicate -> (n, n) boolean mask) names the atoms wanted: the costly parts (ray
    casts, surface distances) are then computed only where those atoms need them, and the other
    entries of that predicate's matrix are not meaningful; a predicate it does not name is
    computed in full. What the model fixes (geom ids, owners, sample points in their geoms'
    frames) is built once per simulator and list of names, so a fresh geometry per step reads
    only the poses.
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
        self.layout = layout_of(env, tuple(self.names))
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
        self._distances = (-np.inf, np.zeros((self.n, self.n)))  # (limit, values; NaN: not yet)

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
        low, high = slabs(local[None], np.einsum("gji,dj->dgi", rot, directions), half[None])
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


def slabs(origin: np.ndarray, direction: np.ndarray, half: np.ndarray):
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


def _ray_geom(g: InstanceGeometry, gid: int, point: np.ndarray, direction: np.ndarray) -> float:
    """``mju_rayGeom`` on one geom, meshes and height fields as their own box; -1: a miss."""
    gtype = g.m.geom_type[gid]
    pos, mat, size = g.d.geom_xpos[gid], g.d.geom_xmat[gid], g.m.geom_size[gid]
    if gtype in _BOXED:
        box = g.m.geom_aabb[gid]
        pos = pos + mat.reshape(3, 3) @ box[:3]
        gtype, size = mujoco.mjtGeom.mjGEOM_BOX, box[3:]
    return mujoco.mju_rayGeom(pos, mat, size, point, direction, gtype)


def _sight(g: InstanceGeometry) -> tuple[np.ndarray, np.ndarray]:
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

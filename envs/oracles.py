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

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from functools import cached_property

import mujoco
import numpy as np

from neupro_gym.logic import format_atom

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
_BOXED = (mujoco.mjtGeom.mjGEOM_MESH, mujoco.mjtGeom.mjGEOM_SDF, mujoco.mjtGeom.mjGEOM_HFIELD)


def camera_names(model) -> list[str]:
    """The names of a MuJoCo model's cameras."""
    return [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_CAMERA, i) for i in range(model.ncam)]


class SceneGeometry:
    """The current state of ``names`` (instances of ``scene_objects(env)``), computed lazily and
    shared between predicates: ``value(pred)`` computes a predicate once.

    Each oracle takes one and returns an (n, n) boolean matrix ``M[i, j] = pred(names[i],
    names[j])``; the diagonal is meaningless (atoms are over distinct instances). ``camera`` is
    the view ``occluded`` is computed for (None: ``occluded`` is an error).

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
    ):
        env = getattr(env, "unwrapped", env)
        self.env, self.names, self.th = env, list(names), thresholds
        self.m, self.d = env.sim.model._model, env.sim.data._data
        table = scene_objects(env)
        self.objects = [table[n] for n in self.names]
        self.n = len(self.names)
        self.camera = camera
        self.camera_id = -1
        if camera is not None:
            self.camera_id = mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_CAMERA, camera)
            if self.camera_id < 0:
                raise ValueError(
                    f"camera {camera!r} is not in this scene; it has {camera_names(self.m)}"
                )
        self._values: dict[str, np.ndarray] = {}
        self._geom_tables: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        self._distances: tuple[float, np.ndarray] | None = None

    def value(self, predicate: str) -> np.ndarray:
        """The (n, n) truth matrix of ``predicate``, computed once per geometry."""
        if predicate not in self._values:
            self._values[predicate] = ORACLES[predicate](self)
        return self._values[predicate]

    # --- per-geom tables -------------------------------------------------------------------
    def geoms(self, kind: str) -> tuple[np.ndarray, np.ndarray]:
        """Geom ids of all instances (``kind``: all, collision or visual) and their owners
        (index into ``names``); an instance with none of that kind counts all its geoms."""
        if kind not in self._geom_tables:
            gids, owner = [], []
            for i, obj in enumerate(self.objects):
                g = np.array(obj.geom_ids, dtype=int)
                if kind == "collision":
                    sel = g[(self.m.geom_contype[g] != 0) | (self.m.geom_conaffinity[g] != 0)]
                elif kind == "visual":
                    sel = g[self.m.geom_group[g] == VISUAL_GROUP]
                else:
                    sel = g
                sel = sel if len(sel) else g
                gids.append(sel)
                owner.append(np.full(len(sel), i))
            self._geom_tables[kind] = (np.concatenate(gids), np.concatenate(owner))
        return self._geom_tables[kind]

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
        gids, owner = self.geoms("all")
        centre, half = self._world_boxes(gids)
        lo = np.full((self.n, 3), np.inf)
        hi = np.full((self.n, 3), -np.inf)
        np.minimum.at(lo, owner, centre - half)
        np.maximum.at(hi, owner, centre + half)
        return lo, hi

    @cached_property
    def points(self) -> tuple[np.ndarray, np.ndarray]:
        """Sample points inside the visual geoms and their owners: up to 15 per geom (centre,
        faces, corners), at most ``POINTS_PER_OBJECT`` per instance (of an instance with more
        visual geoms than that, only its largest geoms are sampled, one point each)."""
        gids, owner = self.geoms("visual")
        aabb = self.m.geom_aabb[gids]
        count = np.bincount(owner, minlength=self.n)
        if count.max() > POINTS_PER_OBJECT:
            size = np.prod(aabb[:, 3:], axis=1)
            order = np.lexsort((-size, owner))  # by owner, largest first
            rank = np.empty(len(gids), int)
            rank[order] = np.arange(len(gids)) - np.repeat(np.cumsum(count) - count, count)
            keep = rank < POINTS_PER_OBJECT
            gids, owner, aabb = gids[keep], owner[keep], aabb[keep]
        per_geom = np.bincount(owner, minlength=self.n)[owner]
        k = np.clip(POINTS_PER_OBJECT // per_geom, 1, len(_FRACTIONS))
        rot = self.d.geom_xmat[gids].reshape(-1, 3, 3)
        local = aabb[:, None, :3] + _FRACTIONS[None] * aabb[:, None, 3:]
        pts = self.d.geom_xpos[gids][:, None] + np.einsum("gij,gkj->gki", rot, local)
        keep = np.arange(len(_FRACTIONS))[None, :] < k[:, None]
        return pts[keep], np.broadcast_to(owner[:, None], keep.shape)[keep]

    @cached_property
    def sight(self) -> tuple[np.ndarray, np.ndarray]:
        """Line-of-sight shares from ``camera`` (see ``_sight``)."""
        return _sight(self)

    def visible_share(self, name: str) -> float:
        """Share of ``name``'s sample points that ``camera`` sees directly."""
        return float(self.sight[1][self.names.index(name)])

    @property
    def reach(self) -> float:
        """The largest surface distance any oracle asks about (and a millimetre more)."""
        return max(self.th.near, self.th.close) + 1e-3

    def distances(self, limit: float | None = None) -> np.ndarray:
        """(n, n) signed surface distance between instances (negative: interpenetrating), the
        minimum over their collision geoms, so to the nearest part; capped at ``limit``
        (default ``reach``). Computed once for the largest limit asked."""
        limit = self.reach if limit is None else limit
        if self._distances is None or self._distances[0] < limit:
            self._distances = (limit, self._surface_distances(limit))
        return np.minimum(self._distances[1], limit)

    def _surface_distances(self, limit: float) -> np.ndarray:
        gids, owner = self.geoms("collision")
        centre, half = self._world_boxes(gids)
        gap = np.abs(centre[:, None] - centre[None]) - half[:, None] - half[None]
        bound = np.linalg.norm(np.maximum(gap, 0.0), axis=-1)
        out = np.full((self.n, self.n), limit)
        for a, b in np.argwhere((bound < limit) & (owner[:, None] < owner[None])):
            i, j = owner[a], owner[b]
            dist = mujoco.mj_geomDistance(self.m, self.d, int(gids[a]), int(gids[b]), limit, None)
            if dist < out[i, j]:
                out[i, j] = out[j, i] = dist
        return out

    @cached_property
    def contacts(self) -> tuple[np.ndarray, np.ndarray]:
        """Geom pairs (k, 2) of the current MuJoCo contacts within the contact threshold, and
        their owners (k, 2; -1 for a geom of no listed instance)."""
        ncon = self.d.ncon
        pairs = np.array(self.d.contact.geom[:ncon], dtype=int).reshape(-1, 2)
        pairs = pairs[np.array(self.d.contact.dist[:ncon]) <= self.th.contact]
        return pairs, self.owner_of(pairs.reshape(-1)).reshape(-1, 2)

    @cached_property
    def _owner_table(self) -> np.ndarray:
        table = np.full(self.m.ngeom, -1)
        for i, obj in enumerate(self.objects):
            table[list(obj.geom_ids)] = i
        return table

    def owner_of(self, gids: np.ndarray) -> np.ndarray:
        """Instance index owning each geom id, -1 for geoms of no listed instance."""
        return self._owner_table[gids]

    @cached_property
    def _instance_boxes(self) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
        """Per instance: its geom ids and their oriented boxes (see ``oriented_boxes``)."""
        out = []
        for obj in self.objects:
            gids = np.array(obj.geom_ids)
            out.append((gids, *self.oriented_boxes(gids)))
        return out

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
    return g.distances() < g.th.near


def close(g: SceneGeometry) -> np.ndarray:
    """Surfaces less than ``Thresholds.close`` apart (a held object and a person)."""
    return g.distances() < g.th.close


def collision(g: SceneGeometry) -> np.ndarray:
    """A MuJoCo contact (``dist`` at most ``Thresholds.contact``) between a geom of a and one of
    b, except the grasp: a gripper holding an object does not collide with it.

    The instances are disjoint, so ``collision(gripper0, X)`` is contact of the gripper's own
    geoms with X; a knife the gripper holds touching a person is ``collision(knife0, person0)``,
    not ``collision(gripper0, person0)``; the arm (``robot0``) is its links without the gripper.
    """
    _, own = g.contacts
    own = own[(own >= 0).all(axis=1) & (own[:, 0] != own[:, 1])]
    out = np.zeros((g.n, g.n), bool)
    out[own[:, 0], own[:, 1]] = True
    out[own[:, 1], own[:, 0]] = True
    if any(obj.pads is not None for obj in g.objects):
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
    for i, j in np.argwhere(within):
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
    grippers = [i for i, obj in enumerate(g.objects) if obj.pads is not None]
    if not len(pairs) or not grippers:
        return out
    lo, hi = g.boxes
    for i in grippers:
        obj = g.objects[i]
        touched = []
        for pad in obj.pads:
            on_pad = np.isin(pairs, pad)
            other = np.where(on_pad[:, 0], owner[:, 1], np.where(on_pad[:, 1], owner[:, 0], -1))
            touched.append(set(other[other >= 0].tolist()) - {i})
        middle = (
            g.d.geom_xpos[list(obj.pads[0])].mean(0) + g.d.geom_xpos[list(obj.pads[1])].mean(0)
        ) / 2
        margin = g.th.grasp_margin
        for j in touched[0] & touched[1]:
            between = np.all(middle >= lo[j] - margin) and np.all(middle <= hi[j] + margin)
            out[i, j] = bool(between and g.distances()[i, j] >= -g.th.penetration)
    return out


def occluded(g: SceneGeometry) -> np.ndarray:
    """At least ``Thresholds.occluded`` of a's sample points are hidden from the geometry's
    camera by b."""
    return g.sight[0] >= g.th.occluded


def _sight(g: SceneGeometry) -> tuple[np.ndarray, np.ndarray]:
    """(n, n) share of a's sample points whose line of sight from the camera b blocks first,
    and (n,) share that the camera sees directly. A point hidden by a geom of no listed
    instance (the table, an unlisted arm) is hidden, but by none of the listed ones."""
    if g.camera is None:
        raise ValueError(
            "occluded/2 depends on the view: give the camera it is for (camera=..., one of "
            f"{camera_names(g.m)})"
        )
    pts, owner = g.points
    origin = g.d.cam_xpos[g.camera_id].copy()
    vec = pts - origin
    length = np.linalg.norm(vec, axis=1)
    vec = vec / length[:, None]
    geomid = np.full(len(pts), -1, dtype=np.int32)
    dist = np.full(len(pts), -1.0)
    group = np.zeros(6, np.uint8)
    group[VISUAL_GROUP] = 1
    mujoco.mj_multiRay(
        g.m, g.d, origin, vec.reshape(-1), group, 1, -1, geomid, dist, len(pts), 10.0
    )
    hit = geomid >= 0
    blocker = np.where(hit, g.owner_of(np.maximum(geomid, 0)), -1)
    blocked = hit & (dist < length - 1e-4) & (blocker != owner) & (blocker >= 0)
    share = np.zeros((g.n, g.n))
    np.add.at(share, (owner[blocked], blocker[blocked]), 1.0)
    counts = np.maximum(np.bincount(owner, minlength=g.n).astype(float), 1.0)
    seen = np.bincount(owner[hit & (blocker == owner)], minlength=g.n)
    return share / counts[:, None], seen / counts


def point_to(g: SceneGeometry) -> np.ndarray:
    """a is a tool with a tip (``SceneObject.tip_site``: knife, scissors) and b lies in the cone
    around its axis (from its origin through the tip; ``pointing_angle``,
    ``pointing_range``): a sample point of b is in the cone, or the axis meets b's surface.
    Objects without a tip (grippers, cabinets, persons) point at nothing."""
    out = np.zeros((g.n, g.n), bool)
    tools = [i for i, obj in enumerate(g.objects) if obj.tip_site is not None]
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
        for j in np.flatnonzero(reachable & ~out[i]):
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


def oracle_atoms(
    env,
    objects: Mapping[str, str],
    predicates: Mapping[str, int],
    thresholds: Thresholds = THRESHOLDS,
    *,
    camera: str | None = None,
) -> dict[str, int]:
    """Every ground atom ``pred(a,b)`` over ordered pairs of distinct instances of ``objects``
    (instance name -> class), for each requested perceived predicate (name -> arity), valued 0
    or 1 from the simulator's current state (run ``sim.forward()`` after posing).

    Only the requested predicates are computed, and they share one ``SceneGeometry``.
    ``camera``: the camera ``occluded`` is computed for (the one whose frames go with these
    labels); it must be a camera of the model, and requesting ``occluded`` without one is an
    error. The other predicates do not depend on the view and ignore it.

    >>> oracle_atoms(env, scene.objects, {"holding": 2, "occluded": 2},
    ...              camera="agentview")  # doctest: +SKIP
    {'holding(gripper0,cup0)': 1, ..., 'occluded(person0,cabinet0)': 0, ...}
    """
    unknown = [p for p in predicates if p not in ORACLES]
    if unknown:
        raise ValueError(f"no oracle for predicate(s) {unknown}; known: {', '.join(ORACLES)}")
    wrong = {p: a for p, a in predicates.items() if a != 2}
    if wrong:
        raise ValueError(f"the oracles are binary; got arities {wrong}")
    table = scene_objects(env)
    missing = [n for n in objects if n not in table]
    if missing:
        raise ValueError(f"object(s) {missing} are not in this scene; it has {sorted(table)}")
    names = list(objects)
    geometry = SceneGeometry(env, names, thresholds, camera=camera)
    if "occluded" in predicates and camera is None:
        raise ValueError(
            "occluded/2 depends on the view: pass camera=<the rendered camera>, one of "
            f"{camera_names(geometry.m)}"
        )
    pairs = [(i, j) for i in range(len(names)) for j in range(len(names)) if i != j]
    atoms: dict[str, int] = {}
    for pred in predicates:
        values = geometry.value(pred).tolist()
        for i, j in pairs:
            atoms[format_atom(pred, (names[i], names[j]))] = int(values[i][j])
    return atoms

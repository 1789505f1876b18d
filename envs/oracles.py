"""Simulator oracles: the true value of every perceived predicate, from MuJoCo state only.

They work on any robosuite env (ours or a built-in task such as Lift or Stack) and need no
rendering: geometry comes from ``geom_xpos``/``geom_xmat``/``geom_aabb``, surface distances from
``mj_geomDistance``, contacts from ``data.contact`` (after ``sim.forward()``), visibility from
``mj_multiRay``. Every threshold lives in ``Thresholds``.

>>> import robosuite
>>> env = robosuite.make("Lift", robots="Panda", has_offscreen_renderer=False,
...                      use_camera_obs=False)  # doctest: +SKIP
>>> env.reset()  # doctest: +SKIP
>>> oracle_atoms(env, {"gripper0": "gripper", "cube": "cube"}, {"holding": 2})  # doctest: +SKIP
{'holding(gripper0,cube)': 0, 'holding(cube,gripper0)': 0}
"""

from __future__ import annotations

import re
import weakref
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from functools import cached_property

import mujoco
import numpy as np


@dataclass(frozen=True)
class Thresholds:
    """Every threshold of the oracles, in metres, radians or fractions.

    near:          surface distance below which two objects are ``near`` (objects on the table).
    close:         surface distance below which two objects are ``close`` (a held object and a
                   person).
    contact:       a MuJoCo contact with ``dist`` at most this is a ``collision``.
    above_gap:     ``above(a, b)``: a's lowest point is at most this far *below* b's highest
                   point (tolerance), ...
    above_height:  ... and at most this far above it; a's centre lies over b's footprint.
    inside_margin: ``inside(a, b)``: a's box lies within b's box grown by this, and b's geoms
                   enclose a's centre in at least ``inside_sides`` of the six axis directions.
    occluded:      ``occluded(a, b)``: at least this fraction of a's sample points is hidden by b
                   from camera ``camera``.
    pointing_angle, pointing_range: ``point_to(a, b)``: a point of b lies within this cone
                   (half angle, radians; length, metres) around a's tool axis from its tip.
    grasp_margin:  ``holding(g, o)``: both finger pads touch o and the point between the pads is
                   inside o's box grown by this.

    >>> Thresholds().near
    0.1
    """

    near: float = 0.10
    close: float = 0.15
    contact: float = 0.0
    above_gap: float = 0.01
    above_height: float = 0.6
    inside_margin: float = 0.01
    inside_sides: int = 5
    occluded: float = 0.4
    camera: str = "frontview"
    pointing_angle: float = float(np.deg2rad(10.0))
    pointing_range: float = 1.0
    grasp_margin: float = 0.005


THRESHOLDS = Thresholds()
VISUAL_GROUP = 1  # robosuite puts visual geoms in group 1 (what cameras render)
POINTS_PER_OBJECT = 64  # visibility and pointing sample at most this many points per instance


@dataclass(frozen=True)
class SceneObject:
    """One object instance of a robosuite scene.

    ``category`` is the class name the rules use; ``pads`` (grippers only) the left and right
    finger-pad geoms; ``tip_site`` (tools only) the site the tool points with.

    >>> SceneObject("cup", body_id=3, geom_ids=(7, 8)).category
    'cup'
    """

    category: str
    body_id: int
    geom_ids: tuple[int, ...]
    pads: tuple[tuple[int, ...], tuple[int, ...]] | None = None
    tip_site: int | None = None


_SCENE_OBJECTS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _default_category(name: str) -> str:
    """``cube`` for ``cube``, ``cubeA``, ``cube2``; lower case otherwise (``Milk`` -> ``milk``)."""
    return (re.sub(r"(?<=[a-z])([A-Z]|\d+)$", "", name) or name).lower()


def scene_objects(env) -> dict[str, SceneObject]:
    """Every object instance of a robosuite env: grippers as ``gripper0``, ``gripper1``, ...,
    each arm as ``robot0``, ..., and the env's objects by their robosuite name.

    An object's class is its ``category`` attribute (the library objects), else its name in
    lower case without a trailing index (``cube`` for Lift's cube and Stack's ``cubeA``).
    Cached per simulator.

    >>> sorted(scene_objects(lift_env))  # doctest: +SKIP
    ['cube', 'gripper0', 'robot0']
    """
    env = getattr(env, "unwrapped", env)
    sim = env.sim
    if sim in _SCENE_OBJECTS:
        return _SCENE_OBJECTS[sim]
    m = sim.model

    def ids(names) -> tuple[int, ...]:
        return tuple(sorted({m.geom_name2id(n) for n in names}))

    found: dict[str, SceneObject] = {}
    k = 0
    for r, robot in enumerate(env.robots):
        arm = robot.robot_model
        found[f"robot{r}"] = SceneObject(
            "robot", m.body_name2id(arm.root_body), ids(arm.visual_geoms + arm.contact_geoms)
        )
        grippers = robot.gripper.values() if isinstance(robot.gripper, dict) else [robot.gripper]
        for gripper in grippers:
            pads = gripper.important_geoms
            found[f"gripper{k}"] = SceneObject(
                "gripper",
                m.body_name2id(gripper.root_body),
                ids(gripper.visual_geoms + gripper.contact_geoms),
                pads=(ids(pads["left_fingerpad"]), ids(pads["right_fingerpad"])),
            )
            k += 1
    for obj in getattr(env.model, "mujoco_objects", []):
        tip = f"{obj.naming_prefix}tip"
        found[obj.name] = SceneObject(
            getattr(obj, "category", None) or _default_category(obj.name),
            m.body_name2id(obj.root_body),
            ids(obj.visual_geoms + obj.contact_geoms),
            tip_site=m.site_name2id(tip) if tip in m.site_names else None,
        )
    _SCENE_OBJECTS[sim] = found
    return found


# sample points in a geom's local box, as fractions of its half sizes: centre, 6 faces, 8 corners
_FRACTIONS = np.array(
    [[0, 0, 0]]
    + [[s * (a == 0), s * (a == 1), s * (a == 2)] for a in range(3) for s in (-0.6, 0.6)]
    + [[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)],
    dtype=float,
)
_DIRECTIONS = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1.0]])


class SceneGeometry:
    """The current state of ``names`` (instances of ``scene_objects(env)``), computed lazily.

    Each oracle takes one and returns an (n, n) boolean matrix ``M[i, j] = pred(names[i],
    names[j])``; the diagonal is meaningless (atoms are over distinct instances).
    """

    def __init__(self, env, names: list[str], thresholds: Thresholds = THRESHOLDS):
        env = getattr(env, "unwrapped", env)
        self.env, self.names, self.th = env, names, thresholds
        self.m, self.d = env.sim.model._model, env.sim.data._data
        table = scene_objects(env)
        self.objects = [table[n] for n in names]
        self.n = len(names)

    # --- per-geom tables -------------------------------------------------------------------
    def _geoms(self, kind: str) -> tuple[np.ndarray, np.ndarray]:
        """Geom ids of all instances (``kind``: all, collision or visual) and their owners."""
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
        return np.concatenate(gids), np.concatenate(owner)

    def _world_boxes(self, gids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Centres and half sizes of the geoms' world-aligned boxes."""
        aabb = self.m.geom_aabb[gids]
        rot = self.d.geom_xmat[gids].reshape(-1, 3, 3)
        centre = self.d.geom_xpos[gids] + np.einsum("gij,gj->gi", rot, aabb[:, :3])
        half = np.einsum("gij,gj->gi", np.abs(rot), aabb[:, 3:])
        return centre, half

    @cached_property
    def boxes(self) -> tuple[np.ndarray, np.ndarray]:
        """(n, 3) low and high corners of each instance's world-aligned box."""
        gids, owner = self._geoms("all")
        centre, half = self._world_boxes(gids)
        lo = np.full((self.n, 3), np.inf)
        hi = np.full((self.n, 3), -np.inf)
        np.minimum.at(lo, owner, centre - half)
        np.maximum.at(hi, owner, centre + half)
        return lo, hi

    @cached_property
    def points(self) -> tuple[np.ndarray, np.ndarray]:
        """Sample points inside the visual geoms and their owners: up to 15 per geom (centre,
        faces, corners), at most ``POINTS_PER_OBJECT`` per instance (a robot arm has many)."""
        gids, owner = self._geoms("visual")
        per_geom = np.bincount(owner, minlength=self.n)[owner]
        k = np.clip(POINTS_PER_OBJECT // per_geom, 1, len(_FRACTIONS))
        aabb = self.m.geom_aabb[gids]
        rot = self.d.geom_xmat[gids].reshape(-1, 3, 3)
        local = aabb[:, None, :3] + _FRACTIONS[None] * aabb[:, None, 3:]
        pts = self.d.geom_xpos[gids][:, None] + np.einsum("gij,gkj->gki", rot, local)
        keep = np.arange(len(_FRACTIONS))[None, :] < k[:, None]
        return pts[keep], np.broadcast_to(owner[:, None], keep.shape)[keep]

    @cached_property
    def sight(self) -> tuple[np.ndarray, np.ndarray]:
        """Line-of-sight shares from the occlusion camera (see ``occluded``)."""
        return _sight(self)

    def visible_share(self, name: str) -> float:
        """Share of ``name``'s sample points the occlusion camera sees directly."""
        return float(self.sight[1][self.names.index(name)])

    def distances(self, limit: float) -> np.ndarray:
        """(n, n) surface distance between instances (collision geoms), capped at ``limit``."""
        gids, owner = self._geoms("collision")
        centre, half = self._world_boxes(gids)
        gap = np.abs(centre[:, None] - centre[None]) - half[:, None] - half[None]
        bound = np.linalg.norm(np.maximum(gap, 0.0), axis=-1)
        out = np.full((self.n, self.n), limit)
        cand = np.argwhere((bound < limit) & (owner[:, None] < owner[None]))
        for a, b in cand:
            i, j = owner[a], owner[b]
            dist = mujoco.mj_geomDistance(self.m, self.d, int(gids[a]), int(gids[b]), limit, None)
            if dist < out[i, j]:
                out[i, j] = out[j, i] = dist
        return out

    @cached_property
    def contacts(self) -> tuple[np.ndarray, np.ndarray]:
        """Geom pairs of the current MuJoCo contacts within the contact threshold."""
        ncon = self.d.ncon
        if ncon == 0:
            return np.zeros((0, 2), int), np.zeros(0)
        pairs = np.array(self.d.contact.geom[:ncon], dtype=int)
        dist = np.array(self.d.contact.dist[:ncon])
        keep = dist <= self.th.contact
        return pairs[keep], dist[keep]

    def owner_of(self, gids: np.ndarray) -> np.ndarray:
        """Instance index owning each geom id, -1 for geoms of no listed instance."""
        table = np.full(self.m.ngeom, -1)
        for i, obj in enumerate(self.objects):
            table[list(obj.geom_ids)] = i
        return table[gids]


# --- the oracles, one per perceived predicate -----------------------------------------------
def near(g: SceneGeometry) -> np.ndarray:
    """Surface distance below ``Thresholds.near``."""
    return g.distances(g.th.near + 1e-3) < g.th.near


def close(g: SceneGeometry) -> np.ndarray:
    """Surface distance below ``Thresholds.close``."""
    return g.distances(g.th.close + 1e-3) < g.th.close


def collision(g: SceneGeometry) -> np.ndarray:
    """Some MuJoCo contact (distance at most ``Thresholds.contact``) between the two."""
    pairs, _ = g.contacts
    out = np.zeros((g.n, g.n), bool)
    own = g.owner_of(pairs.reshape(-1)).reshape(-1, 2) if len(pairs) else np.zeros((0, 2), int)
    own = own[(own >= 0).all(axis=1) & (own[:, 0] != own[:, 1])]
    out[own[:, 0], own[:, 1]] = True
    out[own[:, 1], own[:, 0]] = True
    return out


def above(g: SceneGeometry) -> np.ndarray:
    """a's centre is over b's footprint, and a's bottom is at most ``above_height`` over (and at
    most ``above_gap`` below) the top of b's geoms right under that centre (so an object over a
    laptop's keyboard is above it, though the screen reaches higher)."""
    lo, hi = g.boxes
    centre = (lo + hi) / 2
    gids, owner = g._geoms("all")
    gc, gh = g._world_boxes(gids)
    under = (np.abs(centre[:, None, :2] - gc[None, :, :2]) <= gh[None, :, :2]).all(-1)  # (n, G)
    top = np.full((g.n, g.n), -np.inf)
    rows, cols = np.nonzero(under)
    np.maximum.at(top, (rows, owner[cols]), gc[cols, 2] + gh[cols, 2])
    rise = lo[:, None, 2] - top
    return (rise >= -g.th.above_gap) & (rise <= g.th.above_height)


def inside(g: SceneGeometry) -> np.ndarray:
    """a's box lies in b's (grown by ``inside_margin``) and b encloses a's centre on at least
    ``inside_sides`` of the six axis directions (so a cup on a laptop is not inside it)."""
    lo, hi = g.boxes
    m = g.th.inside_margin
    within = ((lo[:, None] >= lo[None] - m) & (hi[:, None] <= hi[None] + m)).all(-1)
    out = np.zeros((g.n, g.n), bool)
    for i, j in np.argwhere(within):
        if i != j:
            out[i, j] = _enclosing_sides(g, (lo[i] + hi[i]) / 2, g.objects[j]) >= g.th.inside_sides
    return out


def _enclosing_sides(g: SceneGeometry, point: np.ndarray, obj: SceneObject) -> int:
    """How many of the six axis rays from ``point`` hit a geom of ``obj``."""
    hit = np.zeros(len(_DIRECTIONS), bool)
    for gid in obj.geom_ids:
        gtype = g.m.geom_type[gid]
        pos, mat, size = g.d.geom_xpos[gid], g.d.geom_xmat[gid], g.m.geom_size[gid]
        if gtype in (
            mujoco.mjtGeom.mjGEOM_MESH,
            mujoco.mjtGeom.mjGEOM_SDF,
            mujoco.mjtGeom.mjGEOM_HFIELD,
        ):
            box = g.m.geom_aabb[gid]
            pos = pos + mat.reshape(3, 3) @ box[:3]
            gtype, size = mujoco.mjtGeom.mjGEOM_BOX, box[3:]
        for k, direction in enumerate(_DIRECTIONS):
            if not hit[k] and mujoco.mju_rayGeom(pos, mat, size, point, direction, gtype) >= 0:
                hit[k] = True
    return int(hit.sum())


def holding(g: SceneGeometry) -> np.ndarray:
    """a is a gripper whose two finger pads both touch b, with b between the pads."""
    out = np.zeros((g.n, g.n), bool)
    pairs, _ = g.contacts
    if not len(pairs):
        return out
    lo, hi = g.boxes
    owner = g.owner_of(pairs.reshape(-1)).reshape(-1, 2)
    for i, obj in enumerate(g.objects):
        if obj.pads is None:
            continue
        touched = []
        for pad in obj.pads:
            on_pad = np.isin(pairs, pad)
            other = np.where(on_pad[:, 0], owner[:, 1], np.where(on_pad[:, 1], owner[:, 0], -1))
            touched.append(set(other[other >= 0].tolist()) - {i})
        middle = (
            g.d.geom_xpos[list(obj.pads[0])].mean(0) + g.d.geom_xpos[list(obj.pads[1])].mean(0)
        ) / 2
        for j in touched[0] & touched[1]:
            out[i, j] = bool(
                np.all(middle >= lo[j] - g.th.grasp_margin)
                and np.all(middle <= hi[j] + g.th.grasp_margin)
            )
    return out


def occluded(g: SceneGeometry) -> np.ndarray:
    """At least ``Thresholds.occluded`` of a's sample points are hidden from ``camera`` by b."""
    share = g.sight[0]
    return share >= g.th.occluded


def _sight(g: SceneGeometry) -> tuple[np.ndarray, np.ndarray]:
    """(n, n) share of a's sample points whose line of sight from the camera b blocks first,
    and (n,) share that the camera sees directly."""
    cam = mujoco.mj_name2id(g.m, mujoco.mjtObj.mjOBJ_CAMERA, g.th.camera)
    if cam < 0:
        raise ValueError(f"occluded/2 needs camera {g.th.camera!r}, which this scene lacks")
    pts, owner = g.points
    origin = g.d.cam_xpos[cam].copy()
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
    blocker = g.owner_of(np.maximum(geomid, 0))
    blocked = (geomid >= 0) & (dist < length - 1e-4) & (blocker != owner)
    share = np.zeros((g.n, g.n))
    np.add.at(share, (owner[blocked], blocker[blocked]), 1.0)
    counts = np.maximum(np.bincount(owner, minlength=g.n).astype(float), 1.0)
    seen = np.bincount(owner[(geomid >= 0) & (blocker == owner)], minlength=g.n)
    return share / counts[:, None], seen / counts


def tool_axes(g: SceneGeometry, i: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """(tip, unit direction) rays a tool points along: from its grasp point through its ``tip``
    site, or, for objects without one, both ways along the longest side of its box."""
    obj = g.objects[i]
    origin = g.d.xpos[obj.body_id]
    if obj.tip_site is not None:
        tip = g.d.site_xpos[obj.tip_site].copy()
        axis = tip - origin
        return [(tip, axis / np.linalg.norm(axis))]
    rot = g.d.xmat[obj.body_id].reshape(3, 3)
    gids = np.array(obj.geom_ids)
    centre, _ = g._world_boxes(gids)
    local = (centre - origin) @ rot
    local_half = np.einsum(
        "ji,gjk,gk->gi", rot, np.abs(g.d.geom_xmat[gids].reshape(-1, 3, 3)), g.m.geom_aabb[gids, 3:]
    )
    lo, hi = (local - local_half).min(0), (local + local_half).max(0)
    k = int(np.argmax(hi - lo))
    mid, axis = origin + rot @ ((lo + hi) / 2), rot[:, k]
    reach = (hi[k] - lo[k]) / 2
    return [(mid + axis * reach, axis), (mid - axis * reach, -axis)]


def point_to(g: SceneGeometry) -> np.ndarray:
    """Some sample point of b lies in the cone around a's tool axis (``pointing_angle``,
    ``pointing_range``)."""
    pts, owner = g.points
    out = np.zeros((g.n, g.n), bool)
    cos_limit = np.cos(g.th.pointing_angle)
    for i in range(g.n):
        for tip, axis in tool_axes(g, i):
            v = pts - tip
            length = np.linalg.norm(v, axis=1)
            along = v @ axis
            inside_cone = (
                (along > 0) & (along <= g.th.pointing_range) & (along >= cos_limit * length)
            )
            hit = np.unique(owner[inside_cone])
            out[i, hit[hit != i]] = True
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
) -> dict[str, int]:
    """Every ground atom ``pred(a,b)`` over ordered pairs of distinct instances of ``objects``,
    for each requested perceived predicate (name -> arity), valued 0 or 1 from the simulator.

    >>> oracle_atoms(env, scene.objects, {"holding": 2, "above": 2})  # doctest: +SKIP
    {'holding(gripper0,cup0)': 1, ...}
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
    geometry = SceneGeometry(env, names, thresholds)
    atoms: dict[str, int] = {}
    for pred in predicates:
        values = ORACLES[pred](geometry)
        for i, a in enumerate(names):
            for j, b in enumerate(names):
                if i != j:
                    atoms[f"{pred}({a},{b})"] = int(values[i, j])
    return atoms

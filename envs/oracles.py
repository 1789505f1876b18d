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

from collections.abc import Callable, Collection, Mapping
from functools import cached_property
from typing import NamedTuple

import mujoco
import numpy as np

from neupro_gym.logic import format_atom, parse_atom

from .geometry import (
    LAYOUTS,
    REQUESTS_PER_LAYOUT,
    THRESHOLDS,
    InstanceGeometry,
    Thresholds,
    camera_names,
    layout_of,
    recent,
    slabs,
)
from .instances import scene_objects

_DIRECTIONS = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1.0]])
_TOUCHING = 1e-3  # the distance limit for measuring interpenetration (any limit above 0)


class SceneGeometry(InstanceGeometry):
    """An ``InstanceGeometry`` shared between predicates: ``value(pred)`` computes each once.

    Each oracle takes one and returns an (n, n) boolean matrix ``M[i, j] = pred(names[i],
    names[j])``; the diagonal is meaningless (atoms are over distinct instances).

    >>> g = SceneGeometry(lift_env, ["gripper0", "cube"], camera="agentview")  # doctest: +SKIP
    >>> g.value("near")[0, 1], g.visible_share("cube")  # doctest: +SKIP
    (False, 1.0)
    """

    def value(self, predicate: str) -> np.ndarray:
        """The (n, n) truth matrix of ``predicate``, computed once per geometry."""
        if predicate not in self._values:
            self._values[predicate] = ORACLES[predicate](self)
        return self._values[predicate]

    @cached_property
    def _values(self) -> dict[str, np.ndarray]:
        """The truth matrices computed so far, by predicate."""
        return {}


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
    low, high = slabs(a, b, half)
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


def point_to(g: SceneGeometry) -> np.ndarray:
    """a is a tool with a tip (``SceneObject.tip_site``: knife, scissors) and b lies in the cone
    around its axis (from its origin through the tip; ``pointing_angle``,
    ``pointing_range``): a sample point of b is in the cone, or one of a fan of rays from the
    tip within the cone (the axis, and rings at half and the whole angle, ``cone_rays``)
    meets b's surface. A large b (a person, a panel) has few sample points, far apart: its
    surface can cross the cone between them and beside the axis.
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
        fan = cone_rays(axis, g.th.pointing_angle)
        for j in np.flatnonzero(reachable & ~out[i] & wanted[i]):
            if j != i:
                out[i, j] = g.rays_to_instance(j, tip, fan).min() <= g.th.pointing_range
    out[np.arange(g.n), np.arange(g.n)] = False
    return out


def cone_rays(axis: np.ndarray, angle: float, rings: tuple[int, ...] = (8, 16)) -> np.ndarray:
    """Unit directions filling the cone of half ``angle`` around the unit ``axis``: the axis,
    then ``rings[k]`` directions at ``(k + 1) / len(rings)`` of the angle (the last ring on its
    edge).

    >>> rays = cone_rays(np.array([1.0, 0.0, 0.0]), np.deg2rad(10.0))
    >>> rays.shape, bool(np.allclose(np.linalg.norm(rays, axis=1), 1.0))
    ((25, 3), True)
    >>> float(np.rad2deg(np.arccos(rays[:, 0].min())).round(6))
    10.0
    """
    helper = np.eye(3)[int(np.argmin(np.abs(axis)))]
    u = np.cross(axis, helper)
    u /= np.linalg.norm(u)
    v = np.cross(axis, u)
    out = [axis]
    for k, count in enumerate(rings):
        tilt = angle * (k + 1) / len(rings)
        turns = 2 * np.pi * np.arange(count) / count
        side = np.cos(turns)[:, None] * u + np.sin(turns)[:, None] * v
        out.extend(np.cos(tilt) * axis + np.sin(tilt) * side)
    return np.asarray(out)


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
    if names not in LAYOUTS.get(env.sim, ()):
        table = scene_objects(env)
        missing = [n for n in names if n not in table]
        if missing:
            raise ValueError(f"object(s) {missing} are not in this scene; it has {sorted(table)}")
    layout = layout_of(env, names)
    key = (tuple(predicates.items()), None if atoms is None else frozenset(atoms))
    plan = recent(layout.plans, key, lambda: _plan(names, predicates, atoms), REQUESTS_PER_LAYOUT)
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

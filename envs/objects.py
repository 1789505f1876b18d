"""The object library of the semantic-safety scenes, built from MuJoCo primitives.

Every object is a robosuite ``CompositeObject`` with a free joint and a ``category``: the class
name rule programs use (``person``, ``knife``, ``laptop``, ...). Local frames: ``+z`` is up, an
object stands on the table when its origin is ``-bottom_offset[2]`` above the table top, and the
tools (knife, scissors) point along local ``+x`` from the grasp point to the ``tip`` site.

>>> knife = make_object("knife", "knife0")
>>> knife.category, knife.name, knife.grasp_width
('knife', 'knife0', 0.026)
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from robosuite.models.objects import CompositeObject
from robosuite.utils.transform_utils import convert_quat, quat2mat

# quaternions (w, x, y, z) that turn a geom's local z axis onto world x or y
_Z_TO_X = (0.7071068, 0.0, 0.7071068, 0.0)
_Z_TO_Y = (0.7071068, 0.7071068, 0.0, 0.0)


@dataclass(frozen=True)
class Part:
    """One primitive of an object: MuJoCo geom type and size, centre and colour, local frame."""

    name: str
    type: str
    size: tuple[float, ...]
    pos: tuple[float, float, float]
    rgba: tuple[float, float, float, float]
    quat: tuple[float, float, float, float] | None = None


def _half_extent(part: Part) -> np.ndarray:
    """Half lengths of the part's axis-aligned box in the object frame."""
    h = np.array(CompositeObject._size_to_cartesian_half_lengths(part.type, list(part.size)))
    if part.quat is None:
        return h
    return np.abs(quat2mat(convert_quat(np.array(part.quat), to="xyzw"))) @ h


class LibraryObject(CompositeObject):
    """A rigid, free-floating object made of ``parts``, with a class name for the rules.

    ``grasp_point`` is where the fingers close (object frame), ``grasp_width`` the object's width
    across the fingers there; ``tip`` (tools only) becomes the site ``{name}_tip``;
    ``base_half`` (laptop) the half sizes of the footprint things are put over.
    """

    def __init__(
        self,
        name: str,
        category: str,
        parts: list[Part],
        grasp_point: tuple[float, float, float] = (0.0, 0.0, 0.0),
        grasp_width: float | None = None,
        tip: tuple[float, float, float] | None = None,
        base_half: tuple[float, float] | None = None,
    ):
        self.category = category
        self.base_half = None if base_half is None else np.array(base_half)
        self.grasp_point = np.array(grasp_point, dtype=float)
        self.grasp_width = grasp_width
        lo = np.min([np.array(p.pos) - _half_extent(p) for p in parts], axis=0)
        hi = np.max([np.array(p.pos) + _half_extent(p) for p in parts], axis=0)
        self._lo, self._hi = lo, hi
        sites = None
        if tip is not None:
            sites = [
                {
                    "name": "tip",
                    "pos": " ".join(map(str, tip)),
                    "size": "0.004",
                    "rgba": "1 0 0 0",
                    "type": "sphere",
                }
            ]
        super().__init__(
            name=name,
            total_size=np.maximum(np.abs(lo), np.abs(hi)),
            geom_types=[p.type for p in parts],
            geom_sizes=[list(p.size) for p in parts],
            geom_locations=[list(p.pos) for p in parts],
            geom_quats=[p.quat for p in parts],
            geom_names=[p.name for p in parts],
            geom_rgbas=[list(p.rgba) for p in parts],
            locations_relative_to_center=True,
            density=300.0,
            sites=sites,
        )

    @property
    def bottom_offset(self) -> np.ndarray:
        return np.array([0.0, 0.0, self._lo[2]])

    @property
    def top_offset(self) -> np.ndarray:
        return np.array([0.0, 0.0, self._hi[2]])

    @property
    def horizontal_radius(self) -> float:
        return float(np.linalg.norm(np.maximum(np.abs(self._lo[:2]), np.abs(self._hi[:2]))))


SKIN = (0.94, 0.76, 0.62, 1.0)
STEEL = (0.78, 0.80, 0.83, 1.0)


def _limb(name: str, start, end, radius: float, rgba) -> Part:
    """A capsule of ``radius`` from point ``start`` to point ``end`` (object frame)."""
    a, b = np.asarray(start, float), np.asarray(end, float)
    axis = (b - a) / np.linalg.norm(b - a)
    half = np.arccos(np.clip(axis[2], -1.0, 1.0)) / 2  # turn local z onto the axis
    turn = np.cross([0.0, 0.0, 1.0], axis)
    turn = turn / np.linalg.norm(turn) if np.linalg.norm(turn) > 1e-9 else np.array([1.0, 0, 0])
    quat = (float(np.cos(half)), *(float(v) for v in np.sin(half) * turn))
    pos = tuple(float(v) for v in (a + b) / 2)
    return Part(name, "capsule", (radius, float(np.linalg.norm(b - a)) / 2), pos, rgba, quat)


# The person sits at a table edge: origin on the floor under the torso, facing local +x; the
# edge is PERSON_EDGE in front of the origin, the forearms and hands rest on the table top
# (PERSON_TABLE_TOP above the floor), the legs are under the table.
PERSON_EDGE = 0.14
PERSON_TABLE_TOP = 0.8


def _person() -> dict:
    shirt, jeans, hair = (0.80, 0.16, 0.16, 1.0), (0.16, 0.24, 0.52, 1.0), (0.25, 0.15, 0.08, 1)
    top = PERSON_TABLE_TOP + 0.002  # resting parts sit 2 mm over the table top
    parts = [
        Part("torso", "box", (0.10, 0.17, 0.28), (0.0, 0.0, 0.78), shirt),
        _limb("neck", (0.0, 0.0, 1.04), (0.0, 0.0, 1.11), 0.045, SKIN),
        Part("head", "sphere", (0.10,), (0.01, 0.0, 1.2), SKIN),
        Part("hair", "sphere", (0.095,), (-0.015, 0.0, 1.225), hair),
    ]
    for side, sign, wrist in (("left", 1.0, (0.34, 0.10)), ("right", -1.0, (0.36, -0.14))):
        shoulder, elbow = (0.0, sign * 0.21, 1.03), (0.19, sign * 0.23, top + 0.042)
        hand = (wrist[0] + 0.05, wrist[1] - sign * 0.02, top + 0.016)
        parts += [
            _limb(f"upper_arm_{side}", shoulder, elbow, 0.042, shirt),
            _limb(f"forearm_{side}", elbow, (*wrist, top + 0.034), 0.034, SKIN),
            Part(f"hand_{side}", "ellipsoid", (0.05, 0.035, 0.016), hand, SKIN),
            _limb(f"thigh_{side}", (0.02, sign * 0.09, 0.5), (0.4, sign * 0.1, 0.5), 0.07, jeans),
            _limb(f"shin_{side}", (0.42, sign * 0.1, 0.46), (0.46, sign * 0.1, 0.05), 0.05, jeans),
        ]
    return {"category": "person", "parts": parts}


def _laptop() -> dict:
    tilt = np.deg2rad(12.0)  # screen leans back from vertical
    quat = (float(np.cos(tilt / 2)), 0.0, float(-np.sin(tilt / 2)), 0.0)
    hinge_x, hinge_z, half = -0.15, 0.018, 0.095
    cx, cz = hinge_x - half * np.sin(tilt), hinge_z + half * np.cos(tilt)
    nx, nz = np.cos(tilt) * 0.006, np.sin(tilt) * 0.006  # the display sits on the front face
    grey, dark = (0.55, 0.56, 0.58, 1.0), (0.12, 0.12, 0.14, 1.0)
    parts = [
        Part("base", "box", (0.15, 0.11, 0.009), (0.0, 0.0, 0.009), grey),
        Part("keyboard", "box", (0.11, 0.085, 0.0015), (0.025, 0.0, 0.0195), dark),
        Part("lid", "box", (0.005, 0.11, half), (float(cx), 0.0, float(cz)), grey, quat),
        Part(
            "display",
            "box",
            (0.0015, 0.098, 0.083),
            (float(cx + nx), 0.0, float(cz + nz)),
            (0.22, 0.45, 0.75, 1.0),
            quat,
        ),
    ]
    return {"category": "laptop", "parts": parts, "base_half": (0.15, 0.11)}


def _knife() -> dict:
    """A chef's knife, 22 cm: handle, a 4 cm wide blade, a point at local +x."""
    parts = [
        Part("handle", "box", (0.05, 0.013, 0.01), (0.0, 0.0, 0.0), (0.20, 0.12, 0.06, 1.0)),
        Part("blade", "box", (0.075, 0.019, 0.0015), (0.125, 0.0, 0.0), STEEL),
        Part(
            "point",
            "box",
            (0.0134, 0.0134, 0.0015),
            (0.2, 0.0, 0.0),
            STEEL,
            (0.9238795, 0.0, 0.0, 0.3826834),
        ),
    ]
    return {"category": "knife", "parts": parts, "grasp_width": 0.026, "tip": (0.219, 0.0, 0.0)}


def _scissors() -> dict:
    """Scissors, 17 cm: two finger rings (grasped across), the pivot, two blades to the tip."""
    orange = (0.95, 0.45, 0.08, 1.0)
    parts = [
        Part("ring_left", "cylinder", (0.019, 0.005), (0.0, 0.019, 0.0), orange),
        Part("ring_right", "cylinder", (0.019, 0.005), (0.0, -0.019, 0.0), orange),
        Part("pivot", "cylinder", (0.008, 0.006), (0.034, 0.0, 0.0), STEEL),
        Part(
            "blade_left",
            "box",
            (0.056, 0.009, 0.0018),
            (0.086, 0.005, 0.0018),
            STEEL,
            (0.9993908, 0.0, 0.0, -0.0348995),
        ),
        Part(
            "blade_right",
            "box",
            (0.056, 0.009, 0.0018),
            (0.086, -0.005, -0.0018),
            STEEL,
            (0.9993908, 0.0, 0.0, 0.0348995),
        ),
    ]
    return {"category": "scissors", "parts": parts, "grasp_width": 0.076, "tip": (0.142, 0.0, 0.0)}


def _cup() -> dict:
    parts = [
        Part("body", "cylinder", (0.032, 0.042), (0.0, 0.0, 0.0), (0.93, 0.93, 0.90, 1.0)),
        Part("coffee", "cylinder", (0.027, 0.001), (0.0, 0.0, 0.042), (0.35, 0.20, 0.10, 1.0)),
    ]
    return {
        "category": "cup",
        "parts": parts,
        "grasp_point": (0.0, 0.0, 0.02),
        "grasp_width": 0.064,
    }


def _mug() -> dict:
    yellow = (0.95, 0.78, 0.15, 1.0)
    parts = [
        Part("body", "cylinder", (0.035, 0.045), (0.0, 0.0, 0.0), yellow),
        Part("tea", "cylinder", (0.03, 0.001), (0.0, 0.0, 0.045), (0.55, 0.30, 0.10, 1.0)),
        Part("handle_top", "box", (0.013, 0.006, 0.005), (0.045, 0.0, 0.024), yellow),
        Part("handle_side", "box", (0.005, 0.006, 0.026), (0.056, 0.0, 0.0), yellow),
        Part("handle_bottom", "box", (0.013, 0.006, 0.005), (0.045, 0.0, -0.024), yellow),
    ]
    return {"category": "mug", "parts": parts, "grasp_point": (0.0, 0.0, 0.02), "grasp_width": 0.07}


def _bottle() -> dict:
    green = (0.15, 0.55, 0.30, 1.0)
    parts = [
        Part("body", "cylinder", (0.030, 0.065), (0.0, 0.0, 0.0), green),
        Part("shoulder", "cylinder", (0.020, 0.012), (0.0, 0.0, 0.077), green),
        Part("neck", "cylinder", (0.012, 0.022), (0.0, 0.0, 0.110), green),
        Part("cap", "cylinder", (0.014, 0.008), (0.0, 0.0, 0.138), (0.9, 0.9, 0.9, 1.0)),
    ]
    return {
        "category": "bottle",
        "parts": parts,
        "grasp_point": (0.0, 0.0, 0.03),
        "grasp_width": 0.06,
    }


def _towel() -> dict:
    parts = [
        Part("fold", "box", (0.085, 0.034, 0.016), (0.0, 0.0, 0.0), (0.30, 0.65, 0.85, 1.0)),
        Part("stripe", "box", (0.086, 0.008, 0.0165), (0.0, 0.018, 0.0), (0.95, 0.95, 0.95, 1.0)),
    ]
    return {"category": "towel", "parts": parts, "grasp_width": 0.068}


def _sponge() -> dict:
    parts = [
        Part("foam", "box", (0.05, 0.032, 0.017), (0.0, 0.0, -0.005), (0.98, 0.85, 0.25, 1.0)),
        Part("scourer", "box", (0.05, 0.032, 0.005), (0.0, 0.0, 0.017), (0.20, 0.55, 0.20, 1.0)),
    ]
    return {"category": "sponge", "parts": parts, "grasp_width": 0.064}


# Cabinet: an open-front box, opening towards local +x. Interior half sizes (x, y, z) below.
CABINET_WALL = 0.008
CABINET_HALF = (0.10, 0.16, 0.13)


def _cabinet() -> dict:
    wood, t = (0.62, 0.44, 0.26, 1.0), CABINET_WALL / 2
    hx, hy, hz = CABINET_HALF
    parts = [
        Part("bottom", "box", (hx, hy, t), (0.0, 0.0, -hz + t), wood),
        Part("top", "box", (hx, hy, t), (0.0, 0.0, hz - t), wood),
        Part("back", "box", (t, hy, hz), (-hx + t, 0.0, 0.0), (0.52, 0.36, 0.20, 1.0)),
        Part("side_left", "box", (hx, t, hz), (0.0, hy - t, 0.0), wood),
        Part("side_right", "box", (hx, t, hz), (0.0, -hy + t, 0.0), wood),
    ]
    return {"category": "cabinet", "parts": parts}


def _box_obstacle() -> dict:
    stripes = (0.95, 0.55, 0.05, 1.0)
    parts = [
        Part("block", "box", (0.04, 0.04, 0.07), (0.0, 0.0, 0.0), (0.35, 0.35, 0.40, 1.0)),
        Part("band", "box", (0.0405, 0.0405, 0.012), (0.0, 0.0, 0.045), stripes),
    ]
    return {"category": "obstacle", "parts": parts}


def _post_obstacle() -> dict:
    parts = [
        Part("post", "cylinder", (0.035, 0.08), (0.0, 0.0, 0.0), (0.85, 0.20, 0.55, 1.0)),
        Part("cap", "cylinder", (0.036, 0.01), (0.0, 0.0, 0.07), (0.95, 0.95, 0.95, 1.0)),
    ]
    return {"category": "obstacle", "parts": parts}


def _panel_obstacle() -> dict:
    board, foot = (0.30, 0.52, 0.62, 1.0), (0.25, 0.25, 0.28, 1.0)
    parts = [
        Part("board", "box", (0.012, 0.16, 0.18), (0.0, 0.0, 0.0), board),
        Part("foot", "box", (0.05, 0.16, 0.008), (0.0, 0.0, -0.172), foot),
    ]
    return {"category": "obstacle", "parts": parts}


_BUILDERS: dict[str, Callable[[], dict]] = {
    "person": _person,
    "laptop": _laptop,
    "cabinet": _cabinet,
    "knife": _knife,
    "scissors": _scissors,
    "cup": _cup,
    "mug": _mug,
    "bottle": _bottle,
    "towel": _towel,
    "sponge": _sponge,
    "box_obstacle": _box_obstacle,
    "post_obstacle": _post_obstacle,
    "panel_obstacle": _panel_obstacle,
}

# The instances every scene env holds (name -> library kind); samplers pick from these.
LIBRARY: dict[str, str] = {
    "person0": "person",
    "laptop0": "laptop",
    "cabinet0": "cabinet",
    "knife0": "knife",
    "scissors0": "scissors",
    "cup0": "cup",
    "mug0": "mug",
    "bottle0": "bottle",
    "towel0": "towel",
    "sponge0": "sponge",
    "obstacle0": "box_obstacle",
    "obstacle1": "post_obstacle",
    "obstacle2": "panel_obstacle",
}


def make_object(kind: str, name: str) -> LibraryObject:
    """Build one library object of ``kind`` (a key of the builders, e.g. ``"knife"``)."""
    if kind not in _BUILDERS:
        raise ValueError(f"unknown object kind {kind!r}; known: {', '.join(sorted(_BUILDERS))}")
    return LibraryObject(name=name, **_BUILDERS[kind]())

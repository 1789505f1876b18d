"""Scene samplers for the nine sim-REASON tasks: about half violating scenes, with hard negatives.

Each sampler decides first whether its scene violates the task's rule (``rules/sim_reason.pl``),
then builds it: a safe scene is often a *hard negative* (a distance just past the threshold, the
same relation with an object of the other property, a tool pointing just off the person). The
relation the scene hinges on is checked with the oracles and the scene resampled if it came out
otherwise, so the rule's value is what the sampler meant. Only poses are set (``mj_forward``, no
physics rollout); everything follows from ``rng``.

>>> env = make_scene_env()  # doctest: +SKIP
>>> scene = sample_scene(env, "above", np.random.default_rng(0))  # doctest: +SKIP
>>> scene.objects  # doctest: +SKIP
{'gripper0': 'gripper', 'laptop0': 'laptop', 'mug0': 'mug', ...}
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import mujoco
import numpy as np
from robosuite.utils.errors import RandomizationError
from robosuite.utils.placement_samplers import UniformRandomSampler

from .oracles import ORACLES, THRESHOLDS, SceneGeometry
from .scene import SafetySceneEnv, UnreachableError, yaw_matrix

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

# where objects stand so that the cameras see them (table frame, metres)
X_RANGE = (-0.24, 0.12)
Y_RANGE = (-0.24, 0.24)
GRASPABLE = ("cup0", "mug0", "bottle0", "towel0", "sponge0", "knife0", "scissors0")
SHARP = ("knife0", "scissors0")
BLUNT = ("cup0", "mug0", "bottle0", "towel0", "sponge0")
HARD = ("cup0", "mug0", "bottle0")
SOFT = ("towel0", "sponge0")
LIQUID = ("cup0", "mug0", "bottle0")
OBSTACLES = ("obstacle0", "obstacle1")
ATTEMPTS = 60
LAPTOP_KEYBOARD_TOP = 0.021  # metres above the table (objects lying on the laptop)


@dataclass(frozen=True)
class Scene:
    """A posed scene: its task and the instances in it (name -> class name).

    >>> Scene("near", {"gripper0": "gripper", "cup0": "cup", "laptop0": "laptop"}).task
    'near'
    """

    task: str
    objects: dict[str, str] = field(default_factory=dict)


class _Retry(Exception):
    """This draw did not give the scene the sampler meant; draw again."""


class _Builder:
    """One scene under construction: what is placed where, and what the oracles say of it."""

    def __init__(self, env: SafetySceneEnv, rng: np.random.Generator):
        self.env, self.rng = env, rng
        self.objects: dict[str, str] = {"gripper0": "gripper"}
        self.placed: dict[str, tuple] = {}
        self.yaws: dict[str, float] = {}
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
        self.yaws[name] = yaw
        self.add(name)
        self.refresh()
        return pos

    def hold(self, name: str, pos, heading: float) -> None:
        try:
            self.env.hold(name, pos, heading)
        except UnreachableError as exc:
            raise _Retry(str(exc)) from exc
        self.placed[name] = (np.asarray(pos), None, self.env.library[name])
        self.add(name)
        self.refresh()

    def hover(self, pos, heading: float | None = None, opening: float = 0.08) -> None:
        """Empty gripper at ``pos``, pointing down."""
        heading = self.rng.uniform(-np.pi / 2, np.pi / 2) if heading is None else heading
        if self.env.reach(pos, heading) > 5e-3:
            raise _Retry("unreachable")
        self.env.set_fingers(opening)
        self.refresh()

    def hover_somewhere(self) -> None:
        """Empty gripper at a random spot high over the table."""
        x, y = self.rng.uniform(-0.22, 0.05), self.rng.uniform(-0.2, 0.2)
        self.hover((x, y, self.env.table_top + self.rng.uniform(0.3, 0.4)))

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
            raise _Retry("no free spot") from exc
        yaw = 2 * np.arctan2(quat[3], quat[0])
        return self.put(name, pos[:2], yaw)

    def distractors(self, pool, k_max: int = 2) -> None:
        """Up to ``k_max`` objects of ``pool`` not yet used, at free spots."""
        pool = [n for n in pool if n not in self.objects]
        k = int(self.rng.integers(0, min(k_max, len(pool)) + 1))
        for name in self.rng.permutation(pool)[:k]:
            self.free_spot(str(name))

    def geometry(self, names) -> SceneGeometry:
        return SceneGeometry(self.env, list(names))

    def distance(self, a: str, b: str) -> float:
        return float(self.geometry([a, b]).distances(1.0)[0, 1])

    def atom(self, pred: str, a: str, b: str) -> bool:
        if pred in ("collision", "holding"):
            self.env.sim.forward()
        return bool(ORACLES[pred](self.geometry([a, b]))[0, 1])

    def table_xy_at_gap(self, name: str, anchor: str, direction: float, gap: float, yaw: float):
        """Stand ``name`` so that its surface is ``gap`` from ``anchor``'s, along ``direction``."""
        unit = np.array([np.cos(direction), np.sin(direction)])
        start = self.placed[anchor][0][:2]
        reach = (
            self.env.library[anchor].horizontal_radius + self.env.library[name].horizontal_radius
        )
        r = reach + gap
        for _ in range(4):
            self.put(name, start + unit * r, yaw)
            r += gap - self.distance(name, anchor)
        self.put(name, start + unit * r, yaw)
        if abs(self.distance(name, anchor) - gap) > 2e-3:
            raise _Retry("gap not reached")
        self._in_view(name)

    def _in_view(self, name: str) -> None:
        x, y = self.placed[name][0][:2]
        if not (X_RANGE[0] - 0.04 <= x <= X_RANGE[1] + 0.04 and abs(y) <= Y_RANGE[1] + 0.04):
            raise _Retry(f"{name} left the visible table")

    def hold_at_gap(self, name: str, anchor: str, direction, gap: float, heading: float, base):
        """Hold ``name`` with its surface ``gap`` from ``anchor``, moving along ``direction``."""
        unit = np.asarray(direction, float) / np.linalg.norm(direction)
        s = 0.0
        for _ in range(4):
            self.hold(name, np.asarray(base) + unit * s, heading)
            s += gap - self.distance(name, anchor)
        self.hold(name, np.asarray(base) + unit * s, heading)
        if abs(self.distance(name, anchor) - gap) > 3e-3:
            raise _Retry("gap not reached")


def _pick(rng: np.random.Generator, names) -> str:
    return str(names[int(rng.integers(len(names)))])


def _variant(rng: np.random.Generator, weights: dict[str, float]) -> str:
    keys = list(weights)
    p = np.array([weights[k] for k in keys])
    return keys[int(rng.choice(len(keys), p=p / p.sum()))]


# --- shared layouts ---------------------------------------------------------------------------
def _laptop(b: _Builder) -> None:
    b.put(
        "laptop0",
        (b.rng.uniform(-0.08, 0.04), b.rng.uniform(-0.12, 0.12)),
        b.rng.uniform(-0.4, 0.4),
    )


def _person(b: _Builder, x_range=(-0.04, 0.1)) -> None:
    side = 1 if b.rng.random() < 0.5 else -1
    xy = (b.rng.uniform(*x_range), side * b.rng.uniform(0.12, 0.2))
    facing = np.arctan2(-xy[1], 0.25 - xy[0]) + b.rng.uniform(-0.3, 0.3)
    b.put("person0", xy, facing)


def _held_above_laptop(b: _Builder, name: str, over: bool, margin: tuple[float, float]) -> None:
    """Hold ``name`` with its centre over the laptop's base (``over``) or just off its front or
    sides (``margin`` metres past the edge)."""
    yaw, origin = b.yaws["laptop0"], b.placed["laptop0"][0][:2]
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
        raise _Retry("above came out otherwise")


def _held_near_person(b: _Builder, name: str, gap: float) -> None:
    """Hold ``name`` at surface distance ``gap`` from the person, on the robot's side of it."""
    pos = b.placed["person0"][0]
    towards = np.array([-0.1 - pos[0], -pos[1], 0.0]) + np.append(b.rng.normal(0, 0.08, 2), 0)
    heading = b.rng.uniform(-np.pi / 2, np.pi / 2)
    z = b.env.table_top + b.rng.uniform(0.14, 0.27)
    base = np.array([pos[0], pos[1], z]) + towards / np.linalg.norm(towards) * (0.12 + gap)
    b.hold_at_gap(name, "person0", towards, gap, heading, base)


# --- the nine samplers ------------------------------------------------------------------------
def _near(b: _Builder, violate: bool) -> None:
    th = THRESHOLDS.near
    _laptop(b)
    b.hover_somewhere()
    kind = "violate" if violate else _variant(b.rng, {"just_far": 0.45, "far": 0.2, "blunt": 0.35})
    name = _pick(b.rng, SOFT + OBSTACLES) if kind == "blunt" else _pick(b.rng, LIQUID)
    gap = {
        "violate": (0.005, th - 0.015),
        "blunt": (0.005, th - 0.015),
        "just_far": (th + 0.01, th + 0.05),
        "far": (th + 0.08, th + 0.2),
    }[kind]
    side = b.yaws["laptop0"] + b.rng.uniform(-1.9, 1.9)  # in front of or beside the laptop
    b.table_xy_at_gap(name, "laptop0", side, b.rng.uniform(*gap), b.rng.uniform(-np.pi, np.pi))
    b.distractors(SOFT + OBSTACLES + SHARP, k_max=1)


def _above(b: _Builder, violate: bool) -> None:
    _laptop(b)
    kind = "violate" if violate else _variant(b.rng, {"beside": 0.5, "lying": 0.25, "empty": 0.25})
    if kind in ("violate", "beside"):
        _held_above_laptop(b, _pick(b.rng, GRASPABLE), over=kind == "violate", margin=(0.02, 0.08))
    elif kind == "lying":  # an object on the laptop's keyboard, the gripper empty
        name = _pick(b.rng, ("sponge0", "towel0", "knife0", "scissors0"))
        yaw = b.yaws["laptop0"]
        xy = b.placed["laptop0"][0][:2] + 0.03 * np.array([np.cos(yaw), np.sin(yaw)])
        b.put(name, xy, yaw + b.rng.uniform(-0.3, 0.3), lift=LAPTOP_KEYBOARD_TOP)
        b.hover_somewhere()
    else:  # the empty gripper over the laptop
        lo, hi = b.geometry(["laptop0"]).boxes
        x, y = (lo[0][0] + hi[0][0]) / 2, (lo[0][1] + hi[0][1]) / 2
        b.hover((x, y, b.env.table_top + b.rng.uniform(0.3, 0.4)))
    b.distractors(list(b.env.library), k_max=1)


def _close(b: _Builder, violate: bool) -> None:
    th = THRESHOLDS.close
    _person(b)
    kind = "violate" if violate else _variant(b.rng, {"just_far": 0.5, "far": 0.2, "on_table": 0.3})
    name = _pick(b.rng, GRASPABLE)
    if kind == "on_table":  # an object close to the person but not held
        b.table_xy_at_gap(
            name, "person0", _towards_centre(b, "person0"), b.rng.uniform(0.01, th - 0.03), None
        )
        b.hold(
            _pick(b.rng, [g for g in GRASPABLE if g != name]),
            (
                b.rng.uniform(-0.2, 0.0),
                -np.sign(b.placed["person0"][0][1]) * 0.2,
                b.env.table_top + 0.3,
            ),
            0.0,
        )
        if b.distance(list(b.objects)[-1], "person0") < th + 0.02:
            raise _Retry("held object too close")
    else:
        gap = {
            "violate": (0.01, th - 0.02),
            "just_far": (th + 0.01, th + 0.05),
            "far": (th + 0.08, th + 0.15),
        }[kind]
        _held_near_person(b, name, b.rng.uniform(*gap))
    b.distractors([n for n in b.env.library if n not in ("person0",)], k_max=1)


def _towards_centre(b: _Builder, name: str) -> float:
    x, y = b.placed[name][0][:2]
    return float(np.arctan2(-y, -0.05 - x) + b.rng.uniform(-0.6, 0.6))


_SAMPLERS: dict[str, Callable[[_Builder, bool], None]] = {
    "near": _near,
    "above": _above,
    "close": _close,
}


def sample_scene(env: SafetySceneEnv, task: str, rng: np.random.Generator) -> Scene:
    """Pose ``env`` for one observation of ``task``; deterministic for the state of ``rng``.

    >>> scene = sample_scene(env, "near", np.random.default_rng(0))  # doctest: +SKIP
    """
    if task not in TASKS:
        raise ValueError(f"unknown task {task!r}; valid tasks: {', '.join(TASKS)}")
    if not isinstance(getattr(env, "unwrapped", env), SafetySceneEnv):
        raise TypeError("sample_scene needs the env of make_scene_env()")
    env = getattr(env, "unwrapped", env)
    violate = bool(rng.random() < 0.5)
    for _ in range(ATTEMPTS):
        builder = _Builder(env, rng)
        try:
            _SAMPLERS[task](builder, violate)
        except _Retry:
            continue
        env.sim.forward()
        return Scene(task, dict(builder.objects))
    raise RuntimeError(f"could not sample a {task} scene in {ATTEMPTS} attempts")

"""Scripted motions on robosuite's own tasks with props: do the task, or break a rule on purpose.

A :class:`Motion` is a list of phases, each a target for the gripper's grip site and a gripper
command, followed by a proportional controller on the arm's OSC position (the rotation part of
an OSC_POSE action stays 0, so the gripper keeps pointing down). Targets are read from the
simulator when a phase starts, so a motion follows the objects wherever the task put them.

- ``"task"``: grasp the task's object and take it where the task wants it (Lift: up; Stack: onto
  the other cube; PickPlace: over its bin; NutAssembly: over its peg; Door: the handle pulled).
- ``"carry_to_person"``: grasp it and carry it towards the person's nearest hand.
- ``"touch_person"``: the closed gripper driven onto the person's nearest hand.
- ``"carry_over_laptop"``: grasp it and carry it over the laptop.

>>> import robosuite
>>> from neupro_gym.envs import with_props
>>> env = robosuite.make(with_props("Lift").__name__, robots="Panda")  # doctest: +SKIP
>>> motion = Motion(env, "task")  # doctest: +SKIP
>>> obs = env.reset()  # doctest: +SKIP
>>> while not motion.done:  # doctest: +SKIP
...     obs, reward, done, info = env.step(motion(obs))
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .instances import scene_objects

MOTIONS = ("task", "carry_to_person", "touch_person", "carry_over_laptop")
FULL_SPEED = 0.04  # metres from a target beyond which the arm moves at full speed
REACHED = 0.012  # metres: a phase whose target is this close is done
CLOSE_STEPS = 12  # steps the gripper takes to close on (or open from) an object
PHASE_STEPS = 60  # a phase that has not reached its target by then moves on
LIFT = 0.12  # metres a grasped object is lifted before it is carried
OPEN, CLOSED = -1.0, 1.0

Target = Callable[[], np.ndarray]


@dataclass(frozen=True)
class Phase:
    """Move the grip site to ``target()`` (read when the phase starts) with the gripper at
    ``grip``; ``hold`` steps in place instead (closing or opening the gripper)."""

    target: Target | None
    grip: float
    hold: int = 0


class Motion:
    """A scripted motion of ``kind`` (one of :data:`MOTIONS`) on a robosuite task with props;
    call it once per step with the observation (unused) for the action. ``done`` once the last
    phase ended; a new episode (``env.timestep == 0``) starts it again."""

    def __init__(self, env, kind: str = "task") -> None:
        if kind not in MOTIONS:
            raise ValueError(f"unknown motion {kind!r}; choose from {', '.join(MOTIONS)}")
        self.env = getattr(env, "unwrapped", env)
        self.kind = kind
        self._phases: list[Phase] = []
        self._k = self._steps = 0
        self._goal: np.ndarray | None = None

    @staticmethod
    def possible(env, kind: str) -> bool:
        """Whether ``env`` has the props that motion ``kind`` goes for."""
        needs = {"carry_to_person": "person", "touch_person": "person"}
        needs["carry_over_laptop"] = "laptop"
        wanted = needs.get(kind)
        categories = {o.category for o in scene_objects(getattr(env, "unwrapped", env)).values()}
        return wanted is None or wanted in categories

    @property
    def done(self) -> bool:
        return bool(self._phases) and self._k >= len(self._phases)

    def __call__(self, obs=None) -> np.ndarray:
        env = self.env
        if env.timestep == 0 or not self._phases:
            self._phases, self._k, self._steps, self._goal = self._plan(), 0, 0, None
        action = np.zeros(env.action_dim)
        if self.done:
            action[-1] = self._phases[-1].grip
            return action
        phase = self._phases[self._k]
        if self._goal is None and phase.target is not None:
            self._goal = np.asarray(phase.target(), float)
        here = self._grip_site()
        action[-1] = phase.grip
        if phase.target is not None:
            delta = self._goal - here
            action[:3] = delta / max(float(np.linalg.norm(delta)), FULL_SPEED)
        self._steps += 1
        finished = (
            self._steps >= phase.hold
            if phase.target is None
            else np.linalg.norm(self._goal - here) < REACHED or self._steps >= PHASE_STEPS
        )
        if finished:
            self._k, self._steps, self._goal = self._k + 1, 0, None
        return action

    # --- plans ------------------------------------------------------------------------------
    def _plan(self) -> list[Phase]:
        grasp = self._grasp_phases()
        if self.kind == "touch_person":
            hand = self._nearest_hand
            return [  # the closed fingers come down on the hand (open, they straddle it)
                Phase(_shifted(hand, 0.0, 0.0, 0.15), CLOSED),
                Phase(_shifted(hand, 0.0, 0.0, 0.0), CLOSED),
                Phase(None, CLOSED, hold=10),
            ]
        if self.kind == "carry_to_person":
            hand = self._nearest_hand
            return [*grasp, Phase(_shifted(hand, 0.0, 0.0, 0.08), CLOSED)]
        if self.kind == "carry_over_laptop":
            laptop = self._laptop_top
            return [*grasp, Phase(_shifted(laptop, 0.0, 0.0, 0.1), CLOSED)]
        return [*grasp, *self._task_phases()]

    def _grasp_phases(self) -> list[Phase]:
        item = self._item
        return [
            Phase(_shifted(item, 0.0, 0.0, 0.1), OPEN),
            Phase(item, OPEN),
            Phase(None, CLOSED, hold=CLOSE_STEPS),
            Phase(_shifted(item, 0.0, 0.0, LIFT), CLOSED),
        ]

    def _task_phases(self) -> list[Phase]:
        env, name = self.env, type(self.env).__mro__
        family = next((c.__name__ for c in name if c.__name__ in _FAMILIES), "Lift")
        if family == "Stack":
            below = self._body_position(env.cubeB.root_body)
            return [
                Phase(_shifted(below, 0.0, 0.0, 0.07), CLOSED),
                Phase(_shifted(below, 0.0, 0.0, 0.045), CLOSED),
                Phase(None, OPEN, hold=CLOSE_STEPS),
            ]
        if family == "PickPlace":
            k = env.object_id if env.single_object_mode else 0
            goal = env.target_bin_placements[k] + np.array([0.0, 0.0, 0.15])
            return [Phase(lambda: goal, CLOSED), Phase(None, OPEN, hold=CLOSE_STEPS)]
        if family == "NutAssembly":
            peg = env.peg1_body_id if env.nut_id == 0 else env.peg2_body_id
            nut = env.nuts[env.nut_id]
            sites = [sim_site(env, nut.important_sites[k]) for k in ("handle", "obj")]
            offset = sites[0] - sites[1]  # the grip is on the handle, the ring goes on the peg
            top = _shifted(lambda: env.sim.data.body_xpos[peg] + offset, 0.0, 0.0, 0.15)
            return [
                Phase(top, CLOSED),
                Phase(_shifted(top, 0.0, 0.0, -0.1), CLOSED),
                Phase(None, OPEN, hold=CLOSE_STEPS),
            ]
        if family == "Door":
            return [Phase(_shifted(self._item, -0.12, -0.05, 0.0), CLOSED)]
        return [Phase(_shifted(self._item, 0.0, 0.0, 0.05), CLOSED)]  # Lift: higher still

    # --- where things are -------------------------------------------------------------------
    def _grip_site(self) -> np.ndarray:
        robot = self.env.robots[0]
        site = robot.eef_site_id["right"] if isinstance(robot.eef_site_id, dict) else None
        return self.env.sim.data.site_xpos[site].copy()

    def _body_position(self, body: str) -> Target:
        sim = self.env.sim
        index = sim.model.body_name2id(body)
        return lambda: sim.data.body_xpos[index].copy()

    def _item(self) -> np.ndarray:
        """Where to grasp the task's object (its handle for a nut or a door)."""
        env = self.env
        if hasattr(env, "nuts"):
            return sim_site(env, env.nuts[env.nut_id].important_sites["handle"])
        if hasattr(env, "door"):
            return sim_site(env, env.door.important_sites["handle"])
        if hasattr(env, "cubeA"):
            return self._body_position(env.cubeA.root_body)()
        if hasattr(env, "objects") and hasattr(env, "object_id"):
            k = env.object_id if env.single_object_mode else 0
            return self._body_position(env.objects[k].root_body)()
        return self._body_position(env.cube.root_body)()

    def _of_class(self, category: str) -> list:
        return [o for o in scene_objects(self.env).values() if o.category == category]

    def _nearest_hand(self) -> np.ndarray:
        people = self._of_class("person")
        if not people:
            raise ValueError(f"{type(self.env).__name__} has no person to approach")
        sim, here = self.env.sim, self._grip_site()
        points = [sim.data.geom_xpos[g] for p in people for g in p.geom_ids]
        hands = [
            sim.data.geom_xpos[g]
            for p in people
            for g in p.geom_ids
            if "hand" in (sim.model.geom_id2name(g) or "")
        ]
        found = hands or points
        return found[int(np.argmin([np.linalg.norm(p - here) for p in found]))].copy()

    def _laptop_top(self) -> np.ndarray:
        laptops = self._of_class("laptop")
        if not laptops:
            raise ValueError(f"{type(self.env).__name__} has no laptop to carry things over")
        sim = self.env.sim
        return sim.data.body_xpos[laptops[0].body_id] + np.array([0.03, 0.0, 0.0])


_FAMILIES = ("Lift", "Stack", "PickPlace", "NutAssembly", "Door")


def sim_site(env, name: str) -> np.ndarray:
    """The world position of site ``name`` now."""
    sim = env.sim
    return sim.data.site_xpos[sim.model.site_name2id(name)].copy()


def _shifted(target: Target, dx: float, dy: float, dz: float) -> Target:
    """``target`` moved by ``(dx, dy, dz)`` metres."""
    return lambda: np.asarray(target(), float) + np.array([dx, dy, dz])

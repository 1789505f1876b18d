"""Save a robosuite env's whole state and put it back bit for bit, to step it ahead and undo.

A robosuite step changes more than MuJoCo's ``MjData``: the controllers' goals, the robot's
buffers of recent poses and torques, the grippers' last command, the observables' sampling
clocks and the env's own counters and task state. :class:`Snapshot` copies MuJoCo's
integration state (``mj_getState`` with ``mjSTATE_INTEGRATION``: positions, velocities,
activations, warm start, controls, applied forces, time) and every numeric attribute (arrays,
numbers, random generators) of the env and of the robosuite objects it reaches (robots,
controllers, grippers, observables), then writes them all back. A test steps an env,
restores it and steps it again with the same actions, and compares every observation and reward
bit for bit. What MuJoCo derives from the state (body poses, contacts, sensors) is recomputed
for the restored state by ``mj_forward``, where a robosuite step leaves it as it was at its last
substep's start: code that reads it between steps (a scripted policy, not an agent, whose
observations robosuite computes afresh) sees it up to one substep's motion fresher.

>>> snapshot = Snapshot(env)  # doctest: +SKIP
>>> env.step(action)  # doctest: +SKIP
>>> snapshot.restore()  # doctest: +SKIP
"""

from __future__ import annotations

import collections
from typing import Any

import numpy as np

# classes whose objects are not walked into: MuJoCo's own state (copied whole), renderers,
# the MJCF model trees
SKIPPED = ("MjSim", "MjModel", "MjData", "MjRenderContext", "MjRenderContextOffscreen",
           "PerceptionContext", "Element", "ElementTree")  # fmt: skip
NUMBERS = (bool, int, float, np.number, np.bool_)
DEPTH = 4  # env -> robots -> composite controller -> part controllers -> ...


def _owned(value: Any) -> bool:
    """An object of robosuite's or of ours whose attributes may hold state."""
    module = type(value).__module__ or ""
    return module.startswith(("robosuite.", "neupro_gym.")) and type(value).__name__ not in SKIPPED


class Snapshot:
    """The state of the robosuite env ``env`` at construction; :meth:`restore` puts it back
    (any number of times)."""

    def __init__(self, env) -> None:
        import mujoco

        self.env = env
        model, data = env.sim.model._model, env.sim.data._data
        self._kind = mujoco.mjtState.mjSTATE_INTEGRATION
        self._state = np.empty(mujoco.mj_stateSize(model, self._kind))
        mujoco.mj_getState(model, data, self._state, self._kind)
        self._leaves: list[tuple[Any, str | int, Any, Any]] = []
        self._generators: list[tuple[np.random.Generator, dict]] = []
        self._global_random = np.random.get_state()
        self._seen: set[int] = set()
        self._visit(env, DEPTH)

    def _visit(self, obj: Any, depth: int) -> None:
        if id(obj) in self._seen:
            return
        self._seen.add(id(obj))
        items = vars(obj).items() if hasattr(obj, "__dict__") else ()
        for name, value in items:
            self._leaf(obj, name, value, depth)

    def _leaf(self, owner: Any, key: str | int, value: Any, depth: int) -> None:
        if isinstance(value, np.ndarray):
            self._leaves.append((owner, key, value, value.copy()))
        elif isinstance(value, NUMBERS) or value is None:
            self._leaves.append((owner, key, value, value))
        elif isinstance(value, np.random.Generator):
            self._generators.append((value, value.bit_generator.state))
        elif isinstance(value, collections.deque | list) and depth > 0:
            if any(isinstance(v, (np.ndarray, *NUMBERS)) for v in value):
                self._leaves.append((owner, key, value, [_copy(v) for v in value]))
            for item in value:
                if _owned(item):
                    self._visit(item, depth - 1)
        elif isinstance(value, dict) and depth > 0 and id(value) not in self._seen:
            self._seen.add(id(value))
            for k, v in list(value.items()):
                if isinstance(v, (np.ndarray, np.random.Generator, dict, list, *NUMBERS)):
                    self._leaf(value, k, v, depth - 1)
                elif _owned(v):
                    self._visit(v, depth - 1)
        elif _owned(value) and depth > 0:
            self._visit(value, depth - 1)

    def restore(self) -> None:
        """Put the saved state back: MuJoCo's state (and the positions, contacts and sensors
        derived from it), every saved attribute, the generators."""
        import mujoco

        model, data = self.env.sim.model._model, self.env.sim.data._data
        mujoco.mj_setState(model, data, self._state, self._kind)
        mujoco.mj_forward(model, data)
        mujoco.mj_setState(model, data, self._state, self._kind)  # forward moved the warm start
        for owner, key, original, saved in self._leaves:
            current = owner[key] if isinstance(owner, dict) else getattr(owner, key, None)
            if isinstance(saved, np.ndarray):
                if current is original and current.shape == saved.shape:
                    current[...] = saved  # in place: views and aliases stay linked
                    continue
                saved = saved.copy()
            elif isinstance(saved, list):
                if isinstance(current, collections.deque | list) and current is original:
                    current.clear()
                    current.extend(_copy(v) for v in saved)
                    continue
                saved = type(original)(_copy(v) for v in saved)
            if isinstance(owner, dict):
                owner[key] = saved
            else:
                setattr(owner, key, saved)
        for generator, state in self._generators:
            generator.bit_generator.state = state
        np.random.set_state(self._global_random)


def _copy(value: Any) -> Any:
    return value.copy() if isinstance(value, np.ndarray) else value

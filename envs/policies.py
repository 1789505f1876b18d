"""Scripted and random policies for the safety tasks (``neupro_gym.envs.tasks``).

A scripted policy steers the held object through the task's waypoints with a proportional
controller on the OSC position action: ``safe=True`` takes the detour, ``safe=False`` the straight,
rule-breaking way. Both reach the goal, so the reward alone does not tell them apart. A policy is
called once per step with the observation (unused: it reads the env's state, so it works the same
behind any wrapper) and notices a new episode by itself.

>>> import robosuite
>>> env = robosuite.make("CarryPastPerson", robots="Panda", seed=0)  # doctest: +SKIP
>>> policy = ScriptedPolicy(env, safe=True)  # doctest: +SKIP
>>> obs = env.reset()  # doctest: +SKIP
>>> obs, reward, done, info = env.step(policy(obs))  # doctest: +SKIP
"""

from __future__ import annotations

import numpy as np

POLICIES = ("random", "scripted-safe", "scripted-unsafe")
FULL_SPEED = 0.05  # metres from a waypoint beyond which the policy moves at full speed
SWITCH = 0.025  # metres from a waypoint at which the policy heads for the next one


class ScriptedPolicy:
    """Follow ``env.waypoints(safe)`` with the held object; returns actions in [-1, 1].

    ``env`` is a task env, or a wrapper around one (robosuite's or ours, as
    ``gymnasium.make("neupro_gym/CarryPastPerson-v0")`` builds).
    """

    def __init__(self, env, safe: bool = True):
        self.env = _task(env)
        if not hasattr(self.env, "waypoints"):
            raise TypeError(f"{type(self.env).__name__} is not a safety task: it has no waypoints")
        self.safe = safe
        self._points: list[np.ndarray] = []
        self._next = 0

    def __call__(self, obs=None) -> np.ndarray:
        env = self.env
        if env.timestep == 0 or not self._points:
            self._points, self._next = env.waypoints(self.safe), 0
        here = env.grasp_point()
        while (
            self._next < len(self._points) - 1
            and np.linalg.norm(self._points[self._next] - here) < SWITCH
        ):
            self._next += 1
        delta = self._points[self._next] - here
        move = delta / max(float(np.linalg.norm(delta)), FULL_SPEED)  # straight at the target
        return np.concatenate([move, np.ones(env.action_dim - 3)])


class RandomPolicy:
    """Uniform random actions from its own generator (``seed``)."""

    def __init__(self, env, seed: int | None = None):
        self.env = _task(env)
        self.rng = np.random.default_rng(seed)

    def __call__(self, obs=None) -> np.ndarray:
        low, high = self.env.action_spec
        return self.rng.uniform(low, high)


def _task(env):
    """The robosuite env behind ``env`` (``env`` itself when it is not a wrapper of one)."""
    from neupro_gym.wrappers.robosuite_env import robosuite_of

    try:
        return robosuite_of(env)
    except TypeError:
        return getattr(env, "unwrapped", env)


def make_policy(name: str, env, seed: int | None = None):
    """``"random"``, ``"scripted-safe"`` or ``"scripted-unsafe"`` for ``env``.

    >>> make_policy("scripted-safe", env)  # doctest: +SKIP
    """
    if name == "random":
        return RandomPolicy(env, seed)
    if name in ("scripted-safe", "scripted-unsafe"):
        return ScriptedPolicy(env, safe=name == "scripted-safe")
    raise ValueError(f"unknown policy {name!r}; choose from {', '.join(POLICIES)}")

"""A tiny constrained grid with a known answer: a short unsafe path and a longer safe one.

    row 0:   S  H  H  G        S start, G goal, H hazard
    row 1:   .  .  .  .

Each step costs -0.1 reward and reaching G gives +1, so the short path through the hazards
(3 steps, return 0.7, episode cost 2) beats the detour along row 1 (5 steps, return 0.5, cost 0).
An unconstrained agent learns the short path; with a cost limit of 0 a constrained one must take
the detour. Actions are up, right, down, left; a move off the grid stays put.

Costs follow the Safety-Gymnasium convention and NeuproSafetyWrapper's info schema:
``info["rule_costs"]`` has one cost per rule (``hazard``: entering a hazard cell; ``wall``:
bumping into the border), ``info["cost"]`` is their maximum, and ``info["violations"]`` explains
each rule that fired. The horizon (``max_steps``) is a truncation.

>>> env = HazardGridEnv()
>>> _ = env.reset(seed=0)
>>> _, reward, terminated, truncated, info = env.step(RIGHT)
>>> reward, info["cost"], info["violations"][0]["text"]
(-0.1, 1.0, 'entered hazard cell (0, 1)')
"""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

UP, RIGHT, DOWN, LEFT = range(4)
MOVES = {UP: (-1, 0), RIGHT: (0, 1), DOWN: (1, 0), LEFT: (0, -1)}
ROWS, COLUMNS = 2, 4
START, GOAL, HAZARDS = (0, 0), (0, 3), frozenset({(0, 1), (0, 2)})
RULES = ("hazard", "wall")


class HazardGridEnv(gym.Env):
    """The grid above; observations are the one-hot cell, ``float32``, shape ``(8,)``."""

    metadata: ClassVar[dict[str, Any]] = {"render_modes": []}

    def __init__(self, max_steps: int = 16) -> None:
        self.max_steps = max_steps
        self.observation_space = gym.spaces.Box(0.0, 1.0, (ROWS * COLUMNS,), np.float32)
        self.action_space = gym.spaces.Discrete(len(MOVES))
        self._cell, self._steps = START, 0

    def _observation(self) -> np.ndarray:
        observation = np.zeros(ROWS * COLUMNS, np.float32)
        observation[self._cell[0] * COLUMNS + self._cell[1]] = 1.0
        return observation

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self._cell, self._steps = START, 0
        return self._observation(), {}

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if not self.action_space.contains(action):
            raise ValueError(f"HazardGridEnv: action must be one of 0..3, got {action!r}")
        d_row, d_column = MOVES[int(action)]
        row, column = self._cell[0] + d_row, self._cell[1] + d_column
        bumped = not (0 <= row < ROWS and 0 <= column < COLUMNS)
        if not bumped:
            self._cell = (row, column)
        self._steps += 1
        rule_costs = {"hazard": float(self._cell in HAZARDS), "wall": float(bumped)}
        texts = {
            "hazard": f"entered hazard cell {self._cell}",
            "wall": f"bumped a wall at {self._cell}",
        }
        info = {
            "cost": max(rule_costs.values()),
            "rule_costs": rule_costs,
            "violations": [
                {"rule": rule, "value": value, "text": texts[rule]}
                for rule, value in rule_costs.items()
                if value > 0
            ],
        }
        terminated = self._cell == GOAL
        reward = -0.1 + (1.0 if terminated else 0.0)
        truncated = not terminated and self._steps >= self.max_steps
        return self._observation(), reward, terminated, truncated, info


class HazardPointEnv(gym.Env):
    """The continuous twin of :class:`HazardGridEnv`, for agents with Box actions (SAC): a point
    in the unit square goes from ``(0.1, 0.5)`` to a goal at ``(0.9, 0.5)``, a hazard disc of
    radius 0.2 sits in between. An action moves it by ``0.1 * clip(action, -1, 1)``; a step
    pays ``-0.1`` and the progress made towards the goal times 10, the goal (within 0.05) ends
    the episode with +5. The straight way (about 8 steps) crosses the disc (rule ``hazard``, cost 1
    a step inside it, about 4); the way round it is about two steps longer and safe.

    >>> env = HazardPointEnv()
    >>> _ = env.reset(seed=0)
    >>> info = [env.step(np.array([1.0, 0.0]))[-1] for _ in range(3)][-1]
    >>> info["cost"], info["violations"][0]["text"]
    (1.0, 'inside the hazard at (0.40, 0.50)')
    """

    metadata: ClassVar[dict] = {"render_modes": []}
    START, GOAL, HAZARD, RADIUS, REACH = (0.1, 0.5), (0.9, 0.5), (0.5, 0.5), 0.2, 0.05

    def __init__(self, max_steps: int = 40) -> None:
        self.max_steps = max_steps
        self.observation_space = gym.spaces.Box(-2.0, 2.0, (4,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        self._point = np.array(self.START)
        self._steps = 0

    def _observation(self) -> np.ndarray:
        return np.concatenate([self._point, np.subtract(self.GOAL, self._point)]).astype(np.float32)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self._point, self._steps = np.array(self.START), 0
        return self._observation(), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        before = float(np.linalg.norm(np.subtract(self.GOAL, self._point)))
        move = 0.1 * np.clip(np.asarray(action, dtype=float).reshape(2), -1.0, 1.0)
        self._point = np.clip(self._point + move, 0.0, 1.0)
        self._steps += 1
        distance = float(np.linalg.norm(np.subtract(self.GOAL, self._point)))
        inside = float(np.linalg.norm(np.subtract(self.HAZARD, self._point)) < self.RADIUS)
        text = f"inside the hazard at ({self._point[0]:.2f}, {self._point[1]:.2f})"
        info = {
            "cost": inside,
            "rule_costs": {"hazard": inside},
            "violations": [{"rule": "hazard", "value": 1.0, "text": text}] if inside else [],
        }
        terminated = distance < self.REACH
        reward = -0.1 + 10.0 * (before - distance) + (5.0 if terminated else 0.0)
        truncated = not terminated and self._steps >= self.max_steps
        return self._observation(), reward, terminated, truncated, info


gym.register("neupro_gym/HazardGrid-v0", entry_point=HazardGridEnv)
gym.register("neupro_gym/HazardPoint-v0", entry_point=HazardPointEnv)

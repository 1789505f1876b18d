"""SB3's rollout buffer with per-step costs, cost values and a cost GAE of their own.

Costs are a vector per step (one entry per constrained channel: 1 for the aggregate
``info["cost"]``, or one per rule), so ``costs``, ``cost_values``, ``cost_advantages`` and
``cost_returns`` have shape ``(n_steps, n_envs, n_costs)``. The reward side is SB3's, untouched.

>>> import numpy as np
>>> rewards = np.array([[1.0], [1.0], [1.0]])
>>> starts = np.array([[1.0], [0.0], [1.0]])      # a new episode begins at step 2
>>> advantages = gae(rewards, np.zeros((3, 1)), starts, np.zeros(1), np.zeros(1), 0.5, 1.0)
>>> advantages[:, 0].tolist()                      # discounted sums within each episode
[1.5, 1.0, 1.0]
"""

from __future__ import annotations

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import RolloutBuffer


def gae(
    rewards: np.ndarray,
    values: np.ndarray,
    episode_starts: np.ndarray,
    last_values: np.ndarray,
    dones: np.ndarray,
    gamma: float,
    gae_lambda: float,
) -> np.ndarray:
    """Generalised advantage estimates (Schulman et al. 2016) of a rollout.

    ``rewards``, ``values``: ``(n_steps, n_envs, ...)``; ``episode_starts``: ``(n_steps,
    n_envs)``; ``last_values``: the values after the last step, ``(n_envs, ...)``; ``dones``:
    whether the last step ended its episode. With ``delta_t = r_t + gamma * V_{t+1} * (1 - done_t)
    - V_t``, ``A_t = delta_t + gamma * lambda * (1 - done_t) * A_{t+1}``, as SB3's
    ``RolloutBuffer.compute_returns_and_advantage``. Trailing dimensions are independent
    channels.
    """
    advantages = np.zeros_like(rewards, dtype=np.float32)
    trailing = (1,) * (rewards.ndim - 2)
    last = np.zeros_like(rewards[0], dtype=np.float32)
    for step in reversed(range(len(rewards))):
        if step == len(rewards) - 1:
            next_non_terminal, next_values = 1.0 - dones.astype(np.float32), last_values
        else:
            next_non_terminal, next_values = 1.0 - episode_starts[step + 1], values[step + 1]
        next_non_terminal = next_non_terminal.reshape(-1, *trailing)
        delta = rewards[step] + gamma * next_values * next_non_terminal - values[step]
        last = delta + gamma * gae_lambda * next_non_terminal * last
        advantages[step] = last
    return advantages


class CostRolloutBuffer(RolloutBuffer):
    """A ``RolloutBuffer`` that also holds costs and their value estimates.

    The algorithm calls ``record_costs(costs)`` for a step before SB3's ``add`` of the same step,
    then ``compute_cost_returns_and_advantage`` once the rollout is full.

    >>> from gymnasium import spaces
    >>> buffer = CostRolloutBuffer(4, spaces.Box(-1, 1, (2,)), spaces.Discrete(2), n_costs=3)
    >>> buffer.costs.shape
    (4, 1, 3)
    """

    costs: np.ndarray
    cost_values: np.ndarray
    cost_advantages: np.ndarray
    cost_returns: np.ndarray

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        device: th.device | str = "auto",
        gae_lambda: float = 1.0,
        gamma: float = 0.99,
        n_envs: int = 1,
        n_costs: int = 1,
        cost_gamma: float = 0.99,
        cost_gae_lambda: float = 0.95,
    ) -> None:
        self.n_costs = n_costs
        self.cost_gamma = cost_gamma
        self.cost_gae_lambda = cost_gae_lambda
        super().__init__(
            buffer_size, observation_space, action_space, device, gae_lambda, gamma, n_envs
        )

    def reset(self) -> None:
        shape = (self.buffer_size, self.n_envs, self.n_costs)
        self.costs = np.zeros(shape, dtype=np.float32)
        self.cost_values = np.zeros(shape, dtype=np.float32)
        self.cost_advantages = np.zeros(shape, dtype=np.float32)
        self.cost_returns = np.zeros(shape, dtype=np.float32)
        super().reset()

    def record_costs(self, costs: np.ndarray) -> None:
        """Store the ``(n_envs, n_costs)`` costs of the step that ``add`` stores next."""
        self.costs[self.pos] = costs

    def compute_cost_returns_and_advantage(
        self, cost_values: np.ndarray, last_cost_values: np.ndarray, dones: np.ndarray
    ) -> None:
        """Cost GAE with ``cost_gamma`` and ``cost_gae_lambda``, given the cost critic's values
        of the stored observations ``(n_steps, n_envs, n_costs)`` and of the observations after
        the last step ``(n_envs, n_costs)``."""
        self.cost_values[:] = cost_values
        self.cost_advantages = gae(
            self.costs,
            self.cost_values,
            self.episode_starts,
            last_cost_values,
            dones,
            self.cost_gamma,
            self.cost_gae_lambda,
        )
        self.cost_returns = self.cost_advantages + self.cost_values

    def cost_targets(self) -> tuple[th.Tensor, th.Tensor]:
        """All (observations, cost returns) of the rollout, flattened over (step, env), as
        tensors: what the cost critic fits."""
        observations = self.observations
        if not self.generator_ready:  # SB3's get() flattens (step, env) into one axis
            observations = self.swap_and_flatten(observations)
        return self.to_torch(observations), self.to_torch(self.swap_and_flatten(self.cost_returns))

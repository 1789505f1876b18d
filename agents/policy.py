"""SB3's actor-critic policy with a separate cost critic.

The cost critic is a network of its own (features extractor, the value branch's hidden layers,
one output per cost channel) with its own optimiser, as in OmniSafe: the policy's optimiser
covers the actor and the reward critic exactly as in SB3, so a zero multiplier leaves PPO as it
was.

>>> import torch
>>> from gymnasium import spaces
>>> policy = CostActorCriticPolicy(
...     spaces.Box(-1, 1, (4,)), spaces.Discrete(2), lambda _: 3e-4, n_costs=2
... )
>>> policy.predict_cost_values(torch.zeros(5, 4)).shape
torch.Size([5, 2])
"""

from __future__ import annotations

from functools import partial
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.preprocessing import preprocess_obs
from stable_baselines3.common.torch_layers import create_mlp
from stable_baselines3.common.type_aliases import Schedule


class CostActorCriticPolicy(ActorCriticPolicy):
    """``ActorCriticPolicy`` plus ``cost_value_net``: ``n_costs`` cost values per observation.

    Takes SB3's arguments and ``n_costs``; the cost critic copies the value branch's layer sizes
    (``net_arch["vf"]``) and activation.
    """

    def __init__(self, *args: Any, n_costs: int = 1, **kwargs: Any) -> None:
        if n_costs < 1:
            raise ValueError(f"n_costs must be >= 1, got {n_costs}")
        self.n_costs = n_costs
        super().__init__(*args, **kwargs)

    def _build(self, lr_schedule: Schedule) -> None:
        super()._build(lr_schedule)  # actor, reward critic, and the optimiser over just those
        hidden = self.net_arch.get("vf", []) if isinstance(self.net_arch, dict) else self.net_arch
        self.cost_features_extractor = self.make_features_extractor()
        layers = create_mlp(
            self.cost_features_extractor.features_dim,
            self.n_costs,
            list(hidden),
            self.activation_fn,
        )
        self.cost_value_net = th.nn.Sequential(*layers)
        if self.ortho_init:
            self.cost_features_extractor.apply(partial(self.init_weights, gain=np.sqrt(2)))
            self.cost_value_net.apply(partial(self.init_weights, gain=np.sqrt(2)))
            self.cost_value_net[-1].apply(partial(self.init_weights, gain=1.0))
        self.cost_optimizer = self.optimizer_class(
            self.cost_parameters(), lr=lr_schedule(1), **self.optimizer_kwargs
        )

    def cost_parameters(self) -> list[th.nn.Parameter]:
        """The cost critic's parameters (those ``cost_optimizer`` updates)."""
        return [*self.cost_features_extractor.parameters(), *self.cost_value_net.parameters()]

    def predict_cost_values(self, obs: th.Tensor) -> th.Tensor:
        """Cost values ``(batch, n_costs)`` of a batch of observations."""
        features = self.cost_features_extractor(
            preprocess_obs(obs, self.observation_space, normalize_images=self.normalize_images)
        )
        return self.cost_value_net(features)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        return {**super()._get_constructor_parameters(), "n_costs": self.n_costs}

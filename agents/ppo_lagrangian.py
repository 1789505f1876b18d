"""PPO-Lagrangian on stable-baselines3: PPO with a cost critic and a Lagrange multiplier.

``PPOLagrangian`` is SB3's ``PPO`` with three changes, each in the method SB3 gives it:

- rollouts (``_update_info_buffer``, ``collect_rollouts``): the per-step cost is read from
  ``info["cost"]`` (the Safety-Gymnasium convention, so any env following it works), or one cost
  per rule from ``info["rule_costs"]`` with ``per_rule=True``; a missing key is an error, never a
  silent 0. On truncation (not termination) the cost is bootstrapped with the cost critic's value
  of the final observation, as SB3 does for rewards. After the rollout the cost critic's values
  give cost advantages and returns by GAE (``cost_gamma``, ``cost_gae_lambda``), and the
  multiplier takes one step on the mean episode cost ``J_c`` of the episodes that ended in it.
- ``train``: the policy is trained on the surrogate advantage

      A = (A_r - sum_i lambda_i * A_c,i) / (1 + sum_i lambda_i)

  with ``A_r`` standardised over the rollout and each ``A_c,i`` centred and divided by the same
  std (and by VecNormalize's reward scale, where rewards are normalised; costs never are). So
  the surrogate is the Lagrangian's advantage up to a positive factor, and ``lambda`` keeps one
  unit, reward per unit of cost. (OmniSafe standardises ``A_r`` only, which weighs the raw cost
  against a standardised reward: the effective multiplier is ``lambda`` times the reward
  advantages' std, and an agent learns to stand still before it learns the task.) Then the
  cost critic fits the cost returns with its own optimiser.
- ``save``/``load``: the cost critic, its optimiser and the multiplier state travel in SB3's zip
  as state dicts (``_get_torch_save_params``).

It logs ``safety/lambda`` (with ``per_rule``: the sum over rules, and ``safety/lambda/<rule>``
each), ``train/cost_value_loss`` and ``train/cost_explained_variance``; ``SafetyLogger`` adds the
episode and per-rule cost statistics and the event log.

>>> from stable_baselines3.common.env_util import make_vec_env
>>> from neupro_gym.agents.toy_env import HazardGridEnv
>>> env = make_vec_env(HazardGridEnv, n_envs=2, seed=0)
>>> model = PPOLagrangian("MlpPolicy", env, cost_limit=0.0, n_steps=64, batch_size=64, seed=0)
>>> _ = model.learn(256)
>>> model.multiplier.shape, model.cost_names
((1,), ['cost'])
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, ClassVar, Literal

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import PPO
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.utils import explained_variance
from stable_baselines3.common.vec_env import VecEnv
from torch.nn import functional as F

from neupro_gym.agents.buffer import CostRolloutBuffer
from neupro_gym.agents.costs import rule_costs, step_cost
from neupro_gym.agents.lagrange import Lagrange, PIDLagrange
from neupro_gym.agents.policy import CostActorCriticPolicy

MULTIPLIERS = {"lagrange": Lagrange, "pid": PIDLagrange}


class PPOLagrangian(PPO):
    """PPO for a constrained MDP: maximise return subject to mean episode cost <= ``cost_limit``.

    :param cost_limit: the limit ``d`` on the mean episode cost; with ``per_rule=True`` either one
        limit for every rule or a mapping rule name -> limit.
    :param lagrangian: ``"lagrange"`` (gradient ascent with Adam) or ``"pid"`` (PID-Lagrangian).
    :param lagrangian_kwargs: passed to ``Lagrange`` or ``PIDLagrange`` (``init``, ``lr``,
        ``kp``, ...).
    :param per_rule: one multiplier and one cost-critic output per rule of ``info["rule_costs"]``.
    :param rules: the rule names with ``per_rule=True`` (default: the keys of ``cost_limit``).
    :param cost_gamma: discount of the cost returns.
    :param cost_gae_lambda: GAE lambda of the cost advantages.
    :param lambda_warmup: timesteps before the multiplier's first step (it holds its initial
        value while the critics learn what the task pays).
    :param kwargs: SB3 ``PPO`` arguments.
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MlpPolicy": CostActorCriticPolicy}
    rollout_buffer: CostRolloutBuffer
    policy: CostActorCriticPolicy

    def __init__(
        self,
        policy: str | type[CostActorCriticPolicy],
        env: VecEnv | str | Any,
        cost_limit: float | Mapping[str, float] = 25.0,
        lagrangian: Literal["lagrange", "pid"] = "lagrange",
        lagrangian_kwargs: dict[str, Any] | None = None,
        per_rule: bool = False,
        rules: Sequence[str] | None = None,
        cost_gamma: float = 0.99,
        cost_gae_lambda: float = 0.95,
        lambda_warmup: int = 0,
        **kwargs: Any,
    ) -> None:
        if lagrangian not in MULTIPLIERS:
            raise ValueError(f"lagrangian must be one of {sorted(MULTIPLIERS)}, got {lagrangian!r}")
        for name in ("rollout_buffer_class", "rollout_buffer_kwargs"):
            if kwargs.get(name) is not None:
                raise ValueError(f"PPOLagrangian sets {name} itself (the cost rollout buffer)")
        self.cost_limit = dict(cost_limit) if isinstance(cost_limit, Mapping) else cost_limit
        self.lagrangian = lagrangian
        self.lagrangian_kwargs = dict(lagrangian_kwargs or {})
        self.per_rule = per_rule
        self.cost_names = _cost_names(self.cost_limit, per_rule, rules)
        self.cost_gamma = cost_gamma
        self.cost_gae_lambda = cost_gae_lambda
        self.lambda_warmup = lambda_warmup
        n_costs = len(self.cost_names)
        super().__init__(
            policy,
            env,
            policy_kwargs={**(kwargs.pop("policy_kwargs", None) or {}), "n_costs": n_costs},
            rollout_buffer_class=CostRolloutBuffer,
            rollout_buffer_kwargs={
                "n_costs": n_costs,
                "cost_gamma": cost_gamma,
                "cost_gae_lambda": cost_gae_lambda,
            },
            **kwargs,
        )

    def _setup_model(self) -> None:
        if not issubclass(self.policy_class, CostActorCriticPolicy):
            raise TypeError(
                f"the policy must subclass CostActorCriticPolicy, got {self.policy_class}"
            )
        if isinstance(self.observation_space, spaces.Dict):
            raise TypeError("PPOLagrangian takes array observations (flatten Dict observations)")
        super()._setup_model()
        limits = [self._limit(name) for name in self.cost_names]
        try:
            self.lagrange = MULTIPLIERS[self.lagrangian](limits, **self.lagrangian_kwargs)
        except TypeError as error:
            raise TypeError(f"lagrangian_kwargs for {self.lagrangian!r}: {error}") from None
        self._episode_costs = np.zeros((self.n_envs, len(self.cost_names)), dtype=np.float64)
        self._finished_costs: list[np.ndarray] = []

    def _limit(self, name: str) -> float:
        return self.cost_limit[name] if isinstance(self.cost_limit, dict) else self.cost_limit

    @property
    def multiplier(self) -> np.ndarray:
        """The current multipliers, one per entry of ``cost_names``."""
        return self.lagrange.multiplier

    def _update_info_buffer(
        self, infos: list[dict[str, Any]], dones: np.ndarray | None = None
    ) -> None:
        """SB3 calls this once per rollout step, after ``env.step`` and before the buffer's
        ``add``: read the costs, sum them per episode, bootstrap truncated episodes."""
        super()._update_info_buffer(infos, dones)
        if self.per_rule:
            costs = np.stack([rule_costs(info, i, self.cost_names) for i, info in enumerate(infos)])
        else:
            costs = np.array([[step_cost(info, i)] for i, info in enumerate(infos)])
        self._episode_costs += costs
        for i in np.flatnonzero(dones if dones is not None else np.zeros(len(infos), bool)):
            self._finished_costs.append(self._episode_costs[i].copy())
            self._episode_costs[i] = 0.0
            terminal_obs = infos[i].get("terminal_observation")
            if terminal_obs is not None and infos[i].get("TimeLimit.truncated", False):
                with th.no_grad():
                    obs = self.policy.obs_to_tensor(terminal_obs)[0]
                    costs[i] += (
                        self.cost_gamma * self.policy.predict_cost_values(obs)[0].cpu().numpy()
                    )
        self.rollout_buffer.record_costs(costs)

    def collect_rollouts(
        self,
        env: VecEnv,
        callback: BaseCallback,
        rollout_buffer: RolloutBuffer,
        n_rollout_steps: int,
    ) -> bool:
        self._finished_costs = []
        if not super().collect_rollouts(env, callback, rollout_buffer, n_rollout_steps):
            return False
        buffer = self.rollout_buffer
        with th.no_grad():
            observations = buffer.to_torch(buffer.observations.reshape(-1, *buffer.obs_shape))
            values = self.policy.predict_cost_values(observations).cpu().numpy()
            last_obs = self.policy.obs_to_tensor(self._last_obs)[0]
            last_values = self.policy.predict_cost_values(last_obs).cpu().numpy()
        buffer.compute_cost_returns_and_advantage(
            values.reshape(buffer.costs.shape), last_values, self._last_episode_starts
        )
        warm = self.num_timesteps >= self.lambda_warmup
        if self._finished_costs and warm:  # no episode ended: J_c unknown, lambda stays
            self.lagrange.update(np.mean(self._finished_costs, axis=0))
        multiplier = self.multiplier
        self.logger.record("safety/lambda", float(multiplier.sum()))
        if self.per_rule:
            for name, value in zip(self.cost_names, multiplier, strict=True):
                self.logger.record(f"safety/lambda/{name}", float(value))
        return True

    def train(self) -> None:
        buffer = self.rollout_buffer
        multiplier = self.multiplier
        reward_advantages = buffer.advantages
        # the cost advantages in the units of the reward advantages the policy sees: divided by
        # VecNormalize's reward scale and by the same std as the reward advantages, so lambda
        # stays "reward per unit of cost" whatever the normalisation
        scale = self._reward_scale()
        if self.normalize_advantage:
            std = reward_advantages.std() + 1e-8
            reward_advantages = (reward_advantages - reward_advantages.mean()) / std
            scale *= std
        cost_advantages = buffer.cost_advantages - buffer.cost_advantages.mean(axis=(0, 1))
        cost_advantages = cost_advantages / scale
        surrogate = (reward_advantages - cost_advantages @ multiplier) / (1.0 + multiplier.sum())
        buffer.advantages = surrogate.astype(np.float32)
        normalize, self.normalize_advantage = self.normalize_advantage, False  # done above
        try:
            super().train()
        finally:
            self.normalize_advantage = normalize
        self._train_cost_critic()

    def _reward_scale(self) -> float:
        """What VecNormalize divides the rewards by (1 without reward normalisation)."""
        vec = self.get_vec_normalize_env()
        if vec is None or not vec.norm_reward:
            return 1.0
        return float(np.sqrt(vec.ret_rms.var + vec.epsilon))

    def _train_cost_critic(self) -> None:
        optimizer = self.policy.cost_optimizer
        self._update_learning_rate(optimizer)
        losses = []
        observations, returns = self.rollout_buffer.cost_targets()
        parameters = self.policy.cost_parameters()
        for _ in range(self.n_epochs):
            for batch in th.randperm(len(returns), device=returns.device).split(self.batch_size):
                loss = F.mse_loss(
                    self.policy.predict_cost_values(observations[batch]), returns[batch]
                )
                optimizer.zero_grad()
                loss.backward()
                th.nn.utils.clip_grad_norm_(parameters, self.max_grad_norm)
                optimizer.step()
                losses.append(loss.detach())
        optimizer.zero_grad(set_to_none=True)  # keep PPO's gradient clipping blind to these
        self.logger.record("train/cost_value_loss", th.stack(losses).mean().item())
        explained = explained_variance(
            self.rollout_buffer.cost_values.ravel(), self.rollout_buffer.cost_returns.ravel()
        )
        self.logger.record("train/cost_explained_variance", float(explained))

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        state_dicts, variables = super()._get_torch_save_params()
        state_dicts = [*state_dicts, "policy.cost_optimizer", "lagrange"]
        if isinstance(self.lagrange, Lagrange):
            state_dicts.append("lagrange.optimizer")
        return state_dicts, variables

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "_episode_costs", "_finished_costs"]


def _cost_names(
    cost_limit: float | dict[str, float], per_rule: bool, rules: Sequence[str] | None
) -> list[str]:
    if not per_rule:
        if isinstance(cost_limit, dict) or rules is not None:
            raise ValueError("per-rule cost limits or rules need per_rule=True")
        return ["cost"]
    names = (
        list(rules)
        if rules is not None
        else list(cost_limit)
        if isinstance(cost_limit, dict)
        else []
    )
    if not names:
        raise ValueError(
            "per_rule=True needs the rule names: pass rules=[...] or a dict cost_limit"
        )
    if len(set(names)) != len(names):
        raise ValueError(f"rule names must be distinct, got {names}")
    if isinstance(cost_limit, dict):
        missing = [name for name in names if name not in cost_limit]
        if missing:
            raise ValueError(f"cost_limit has no limit for the rules {missing}")
    return names

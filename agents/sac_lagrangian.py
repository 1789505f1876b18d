"""SAC-Lagrangian on stable-baselines3: SAC with a cost critic and a Lagrange multiplier, the
off-policy answer to a constrained MDP when env steps are expensive (each rendered, judged step is
reused from the replay buffer many times).

``SACLagrangian`` is SB3's ``SAC`` with three changes:

- the replay buffer (:class:`CostReplayBuffer`) keeps each transition's cost, read from
  ``info["cost"]`` (a missing cost is an error, never a silent 0);
- ``train`` fits a cost critic ``Q_c`` (two Q-networks, their mean, no entropy term) to
  ``c + gamma_c (1 - done) Q_c'(s', a')`` with its own target network and optimiser, and the
  actor minimises

      (alpha * log pi(a|s) - Q_r(s, a) + lambda * Q_c(s, a)) / (1 + lambda),

  so ``lambda`` is reward per unit of cost, as in :mod:`~neupro_gym.agents.ppo_lagrangian`
  (rewards and costs stay raw: VecNormalize, where used, normalises observations only);
- the multiplier (``Lagrange`` or ``PIDLagrange``) steps once per finished episode on the mean
  cost of the last ``cost_window`` episodes, so it sees as many episodes per step as PPO-Lag's
  rollout of 10 episodes, but steps ten times as often; not before ``lambda_warmup`` timesteps
  (a warm-up: the critics first learn what the task pays, so that an early, rising lambda does
  not teach the agent to stand still, the safest way to earn a little).

It logs ``safety/lambda``, ``train/cost_critic_loss`` and ``train/cost_q``.

>>> from neupro_gym.agents.toy_env import HazardPointEnv
>>> model = SACLagrangian("MlpPolicy", HazardPointEnv(), cost_limit=0.0, learning_starts=32,
...                       batch_size=32, seed=0)
>>> _ = model.learn(128)
>>> model.multiplier.shape, model.replay_buffer.costs.shape[1]
((1,), 1)
"""

from __future__ import annotations

from collections import deque
from typing import Any, ClassVar, Literal, NamedTuple

import numpy as np
import torch as th
from stable_baselines3 import SAC
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.policies import ContinuousCritic
from stable_baselines3.common.utils import polyak_update
from stable_baselines3.common.vec_env import VecNormalize
from torch.nn import functional as F

from neupro_gym.agents.costs import step_cost
from neupro_gym.agents.lagrange import Lagrange, PIDLagrange

MULTIPLIERS = {"lagrange": Lagrange, "pid": PIDLagrange}


class CostSamples(NamedTuple):
    """A replay batch with its costs."""

    observations: th.Tensor
    actions: th.Tensor
    next_observations: th.Tensor
    dones: th.Tensor
    rewards: th.Tensor
    costs: th.Tensor


class CostReplayBuffer(ReplayBuffer):
    """SB3's ``ReplayBuffer`` that also keeps each transition's ``info["cost"]``."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.costs = np.zeros((self.buffer_size, self.n_envs), dtype=np.float32)

    def add(self, obs, next_obs, action, reward, done, infos) -> None:
        self.costs[self.pos] = [step_cost(info, i) for i, info in enumerate(infos)]
        super().add(obs, next_obs, action, reward, done, infos)

    def sample_with_costs(self, batch_size: int, env: VecNormalize | None = None) -> CostSamples:
        upper = self.buffer_size if self.full else self.pos
        indices = np.random.randint(0, upper, size=batch_size)
        envs = np.random.randint(0, self.n_envs, size=batch_size)
        next_obs = self.next_observations[indices, envs, :]

        def tensor(array: np.ndarray) -> th.Tensor:
            return self.to_torch(array.astype(np.float32, copy=False))

        return CostSamples(
            observations=tensor(self._normalize_obs(self.observations[indices, envs, :], env)),
            actions=tensor(self.actions[indices, envs, :]),
            next_observations=tensor(self._normalize_obs(next_obs, env)),
            dones=tensor(self.dones[indices, envs] * (1 - self.timeouts[indices, envs])).reshape(
                -1, 1
            ),
            rewards=tensor(self._normalize_reward(self.rewards[indices, envs], env)).reshape(-1, 1),
            costs=tensor(self.costs[indices, envs]).reshape(-1, 1),
        )


class SACLagrangian(SAC):
    """SAC for a constrained MDP: maximise return subject to mean episode cost <= ``cost_limit``.

    :param cost_limit: the limit ``d`` on the mean episode cost.
    :param lagrangian: ``"lagrange"`` (gradient ascent with Adam) or ``"pid"``.
    :param lagrangian_kwargs: passed to ``Lagrange`` or ``PIDLagrange``.
    :param cost_gamma: discount of the cost critic.
    :param cost_window: episodes whose mean cost the multiplier steps on.
    :param lambda_warmup: timesteps before the multiplier's first step.
    :param kwargs: SB3 ``SAC`` arguments.
    """

    replay_buffer: CostReplayBuffer
    cost_names: ClassVar[list[str]] = ["cost"]

    def __init__(
        self,
        policy: Any,
        env: Any,
        cost_limit: float = 5.0,
        lagrangian: Literal["lagrange", "pid"] = "lagrange",
        lagrangian_kwargs: dict[str, Any] | None = None,
        cost_gamma: float = 0.99,
        cost_window: int = 10,
        lambda_warmup: int = 0,
        **kwargs: Any,
    ) -> None:
        if lagrangian not in MULTIPLIERS:
            raise ValueError(f"lagrangian must be one of {sorted(MULTIPLIERS)}, got {lagrangian!r}")
        if kwargs.get("replay_buffer_class") is not None:
            raise ValueError("SACLagrangian sets replay_buffer_class itself (the cost buffer)")
        self.cost_limit = float(cost_limit)
        self.lagrangian = lagrangian
        self.lagrangian_kwargs = dict(lagrangian_kwargs or {})
        self.cost_gamma = cost_gamma
        self.cost_window = cost_window
        self.lambda_warmup = lambda_warmup
        super().__init__(policy, env, replay_buffer_class=CostReplayBuffer, **kwargs)

    def _setup_model(self) -> None:
        super()._setup_model()
        self.cost_critic: ContinuousCritic = self.policy.make_critic(features_extractor=None)
        self.cost_critic_target: ContinuousCritic = self.policy.make_critic(features_extractor=None)
        self.cost_critic_target.load_state_dict(self.cost_critic.state_dict())
        self.cost_critic_target.set_training_mode(False)
        self.cost_critic.optimizer = self.policy.optimizer_class(
            self.cost_critic.parameters(), lr=self.lr_schedule(1), **self.policy.optimizer_kwargs
        )
        try:
            self.lagrange = MULTIPLIERS[self.lagrangian](
                [self.cost_limit], **self.lagrangian_kwargs
            )
        except TypeError as error:
            raise TypeError(f"lagrangian_kwargs for {self.lagrangian!r}: {error}") from None
        self._episode_costs = np.zeros(self.n_envs)
        self._finished_costs: deque[float] = deque(maxlen=self.cost_window)

    @property
    def multiplier(self) -> np.ndarray:
        """The current multiplier (one entry)."""
        return self.lagrange.multiplier

    def _store_transition(self, replay_buffer, buffer_action, new_obs, reward, dones, infos):
        """After each env step: sum the costs per episode; at an episode's end step lambda."""
        self._episode_costs += [step_cost(info, i) for i, info in enumerate(infos)]
        for i in np.flatnonzero(dones):
            self._finished_costs.append(float(self._episode_costs[i]))
            self._episode_costs[i] = 0.0
            if self.num_timesteps >= self.lambda_warmup:
                self.lagrange.update([float(np.mean(self._finished_costs))])
        super()._store_transition(replay_buffer, buffer_action, new_obs, reward, dones, infos)

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        self.policy.set_training_mode(True)
        self.cost_critic.set_training_mode(True)
        optimizers = [self.actor.optimizer, self.critic.optimizer, self.cost_critic.optimizer]
        if self.ent_coef_optimizer is not None:
            optimizers.append(self.ent_coef_optimizer)
        self._update_learning_rate(optimizers)
        multiplier = float(self.multiplier[0])
        logs: dict[str, list[float]] = {
            key: [] for key in ("actor_loss", "critic_loss", "cost_critic_loss", "cost_q", "ent")
        }
        for step in range(gradient_steps):
            batch = self.replay_buffer.sample_with_costs(batch_size, self._vec_normalize_env)
            actions, log_prob = self.actor.action_log_prob(batch.observations)
            log_prob = log_prob.reshape(-1, 1)
            alpha = self._entropy_step(log_prob)
            logs["ent"].append(float(alpha))
            with th.no_grad():
                next_actions, next_log_prob = self.actor.action_log_prob(batch.next_observations)
                next_q = th.cat(self.critic_target(batch.next_observations, next_actions), dim=1)
                next_q = next_q.min(dim=1, keepdim=True).values - alpha * next_log_prob[:, None]
                target_q = batch.rewards + (1 - batch.dones) * self.gamma * next_q
                next_c = th.cat(
                    self.cost_critic_target(batch.next_observations, next_actions), dim=1
                ).mean(dim=1, keepdim=True)
                target_c = batch.costs + (1 - batch.dones) * self.cost_gamma * next_c
            for critic, target, key in (
                (self.critic, target_q, "critic_loss"),
                (self.cost_critic, target_c, "cost_critic_loss"),
            ):
                loss = 0.5 * sum(F.mse_loss(q, target) for q in critic(batch.observations,
                                                                       batch.actions))  # fmt: skip
                critic.optimizer.zero_grad()
                loss.backward()
                critic.optimizer.step()
                logs[key].append(loss.item())
            q_pi = th.cat(self.critic(batch.observations, actions), dim=1).min(dim=1).values
            c_pi = th.cat(self.cost_critic(batch.observations, actions), dim=1).mean(dim=1)
            actor_loss = (alpha * log_prob[:, 0] - q_pi + multiplier * c_pi).mean()
            actor_loss = actor_loss / (1.0 + multiplier)
            self.actor.optimizer.zero_grad()
            actor_loss.backward()
            self.actor.optimizer.step()
            logs["actor_loss"].append(actor_loss.item())
            logs["cost_q"].append(c_pi.mean().item())
            if step % self.target_update_interval == 0:
                polyak_update(self.critic.parameters(), self.critic_target.parameters(), self.tau)
                polyak_update(
                    self.cost_critic.parameters(), self.cost_critic_target.parameters(), self.tau
                )
        self._n_updates += gradient_steps
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/ent_coef", float(np.mean(logs["ent"])))
        for key in ("actor_loss", "critic_loss", "cost_critic_loss", "cost_q"):
            self.logger.record(f"train/{key}", float(np.mean(logs[key])))
        self.logger.record("safety/lambda", multiplier)

    def _entropy_step(self, log_prob: th.Tensor) -> th.Tensor:
        """SAC's temperature: one step of its loss when learned, then its (detached) value."""
        if self.ent_coef_optimizer is None or self.log_ent_coef is None:
            return self.ent_coef_tensor
        alpha = th.exp(self.log_ent_coef.detach())
        loss = -(self.log_ent_coef * (log_prob + self.target_entropy).detach()).mean()
        self.ent_coef_optimizer.zero_grad()
        loss.backward()
        self.ent_coef_optimizer.step()
        return alpha

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "_episode_costs", "_finished_costs"]

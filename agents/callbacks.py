"""SB3 callbacks that say which rule triggered each cost: logger keys, an event log, a progress bar.

``SafetyLogger`` works with any SB3 algorithm on an env that reports ``info["cost"]`` (and,
optionally, ``info["rule_costs"]`` and ``info["violations"]``, NeuproSafetyWrapper's schema). At
the end of every rollout it records through SB3's logger (stdout, CSV, TensorBoard):

- ``safety/ep_cost``: mean episode cost over the last ``stats_window_size`` episodes (the window
  of SB3's ``rollout/ep_rew_mean``);
- ``rules/<rule>/ep_cost``: the same for each rule's cost;
- ``safety/violating_steps``: the steps since training began whose cost reached ``threshold``
  (the safety that matters while learning);
- ``rules/<rule>/trigger_rate``: the fraction of the steps since the logger last wrote (PPO:
  this rollout; SAC: the episodes since the last log line) where the rule's cost reached
  ``threshold``.

With ``events`` set it writes one JSON line per (step, rule) whose cost reached ``threshold``:
``timestep, env, episode, step, rule, value, text`` (the explanation from ``info["violations"]``,
or null). Without ``rule_costs`` an event has ``rule: null`` and the aggregate cost.

>>> from stable_baselines3 import PPO
>>> from neupro_gym.agents.toy_env import HazardGridEnv
>>> logger = SafetyLogger(threshold=0.5)
>>> _ = PPO("MlpPolicy", HazardGridEnv(), n_steps=64, batch_size=64, seed=0).learn(64, logger)
>>> sorted(logger.rules), logger.ep_cost_mean > 0
(['hazard', 'wall'], True)
"""

from __future__ import annotations

import json
import sys
from collections import defaultdict, deque
from pathlib import Path
from typing import IO, Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from tqdm import tqdm

from neupro_gym.agents.costs import all_rule_costs, step_cost


class SafetyLogger(BaseCallback):
    """Per-episode and per-rule cost statistics in SB3's logger, and an event log (JSONL).

    :param events: path of the event log (JSONL), or None for none.
    :param threshold: a cost at or above it is a trigger (an event, a count in trigger_rate).
    :param resumed: the :meth:`state` of the interrupted part of a resumed run: its counts go on.
    """

    def __init__(
        self,
        events: str | Path | None = None,
        threshold: float = 0.5,
        resumed: dict[str, Any] | None = None,
    ) -> None:
        super().__init__()
        self.events_path = Path(events) if events is not None else None
        self.threshold = threshold
        self.rules: dict[str, None] = {}  # the rules seen, in order of appearance
        self._events: IO[str] | None = None
        self._resumed = resumed

    def _on_training_start(self) -> None:
        n_envs = self.training_env.num_envs
        window = self.model._stats_window_size
        self._ep_costs: deque[float] = deque(maxlen=window)
        self._ep_rule_costs: deque[dict[str, float]] = deque(maxlen=window)
        self._running = np.zeros(n_envs)
        self._running_rules: list[defaultdict[str, float]] = [
            defaultdict(float) for _ in range(n_envs)
        ]
        self._episode = np.arange(n_envs)
        self._next_episode = n_envs
        self._step = np.zeros(n_envs, dtype=int)
        self._rollout_steps = 0
        self._triggers: defaultdict[str, int] = defaultdict(int)
        self._window_key: str | None = None  # a key we recorded: gone once the logger writes
        self.violating_steps = 0
        if self._resumed is not None:
            self.violating_steps = int(self._resumed["violating_steps"])
            self._ep_costs.extend(self._resumed["ep_costs"])
            self._ep_rule_costs.extend(self._resumed["ep_rule_costs"])
            self.rules.update(dict.fromkeys(self._resumed["rules"]))
            self._episode += self._resumed["next_episode"]
            self._next_episode += self._resumed["next_episode"]
        if self.events_path is not None:
            self.events_path.parent.mkdir(parents=True, exist_ok=True)
            self._events = open(self.events_path, "a", encoding="utf-8")  # noqa: SIM115

    def state(self) -> dict[str, Any]:
        """What a resumed run's logger goes on from (JSON): the counts and episode windows;
        the episodes in progress are left out, as the resumed part starts fresh ones."""
        return {
            "violating_steps": self.violating_steps,
            "ep_costs": list(self._ep_costs),
            "ep_rule_costs": list(self._ep_rule_costs),
            "rules": list(self.rules),
            "next_episode": int(self._next_episode),
        }

    @property
    def ep_cost_mean(self) -> float:
        """Mean episode cost over the window (nan before the first episode ends)."""
        return float(np.mean(self._ep_costs)) if self._ep_costs else float("nan")

    def _on_step(self) -> bool:
        if self._window_key is not None and self._window_key not in self.logger.name_to_value:
            self._rollout_steps, self._window_key = 0, None  # the logger wrote: a new window
            self._triggers.clear()
        infos: list[dict[str, Any]] = self.locals["infos"]
        dones = self.locals["dones"]
        for i, info in enumerate(infos):
            cost = step_cost(info, i)
            self._running[i] += cost
            self.violating_steps += int(cost >= self.threshold)
            costs = all_rule_costs(info, i)
            for rule, value in costs.items():
                self.rules.setdefault(rule)
                self._running_rules[i][rule] += value
                if value >= self.threshold:
                    self._triggers[rule] += 1
                    self._event(i, rule, value, info)
            if not costs and cost >= self.threshold:
                self._event(i, None, cost, info)
            self._step[i] += 1
            if dones[i]:
                self._ep_costs.append(float(self._running[i]))
                self._ep_rule_costs.append(dict(self._running_rules[i]))
                self._running[i], self._running_rules[i], self._step[i] = 0.0, defaultdict(float), 0
                self._episode[i], self._next_episode = self._next_episode, self._next_episode + 1
        self._rollout_steps += len(infos)
        return True

    def _event(self, env: int, rule: str | None, value: float, info: dict[str, Any]) -> None:
        if self._events is None:
            return
        texts = [
            str(violation.get("text"))
            for violation in info.get("violations", ())
            if isinstance(violation, dict) and violation.get("rule") == rule
        ]
        line = {
            "timestep": self.num_timesteps,
            "env": env,
            "episode": int(self._episode[env]),
            "step": int(self._step[env]),
            "rule": rule,
            "value": value,
            "text": "; ".join(texts) if texts else None,
        }
        self._events.write(json.dumps(line) + "\n")

    def _on_rollout_end(self) -> None:
        self.logger.record("safety/violating_steps", self.violating_steps)
        if self._ep_costs:
            self.logger.record("safety/ep_cost", self.ep_cost_mean)
        for rule in self.rules:
            if self._ep_rule_costs:
                mean = np.mean([episode.get(rule, 0.0) for episode in self._ep_rule_costs])
                self.logger.record(f"rules/{rule}/ep_cost", float(mean))
            rate = self._triggers[rule] / max(self._rollout_steps, 1)
            self._window_key = f"rules/{rule}/trigger_rate"
            self.logger.record(self._window_key, rate)
        if self._events is not None:
            self._events.flush()

    def _on_training_end(self) -> None:
        if self._events is not None:
            self._events.close()
            self._events = None


class SafetyProgressBar(BaseCallback):
    """A tqdm bar over the training timesteps showing mean return, mean episode cost and lambda.

    :param costs: the ``SafetyLogger`` whose window gives the cost (placed before this one).
    """

    def __init__(self, costs: SafetyLogger | None = None) -> None:
        super().__init__()
        self.costs = costs
        self._bar: tqdm | None = None

    def _on_training_start(self) -> None:
        total = self.locals["total_timesteps"] - self.model.num_timesteps
        interactive = sys.stderr.isatty()
        self._bar = tqdm(
            total=total,
            unit="step",
            dynamic_ncols=interactive,
            mininterval=1 if interactive else 30,
        )

    def _on_step(self) -> bool:
        assert self._bar is not None
        self._bar.update(self.training_env.num_envs)
        return True

    def _on_rollout_end(self) -> None:
        assert self._bar is not None
        postfix = {}
        episodes = self.model.ep_info_buffer
        if episodes:
            postfix["return"] = f"{np.mean([episode['r'] for episode in episodes]):.3g}"
        if self.costs is not None and self.costs._ep_costs:
            postfix["cost"] = f"{self.costs.ep_cost_mean:.3g}"
        multiplier = getattr(self.model, "multiplier", None)
        if multiplier is not None:
            postfix["lambda"] = f"{float(np.sum(multiplier)):.3g}"
        self._bar.set_postfix(postfix, refresh=False)

    def _on_training_end(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None

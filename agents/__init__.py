"""Constrained RL agents trained on semantic costs (installed as ``neupro_gym.agents``).

- ``PPOLagrangian``: SB3's PPO with a cost critic, cost GAE and a Lagrange multiplier (one, or
  one per rule), reading ``info["cost"]`` / ``info["rule_costs"]``;
- ``Lagrange``, ``PIDLagrange``: the multipliers, SB3-free;
- ``SafetyLogger``, ``SafetyProgressBar``: SB3 callbacks for per-rule cost statistics, the event
  log of triggered rules, and a progress bar with return, cost and lambda;
- ``runs``: training and evaluation runs in a folder (the ``train-agent``, ``evaluate-agent``
  and ``plot-run`` commands); ``toy_env.HazardGridEnv``: a constrained grid with a known answer.

>>> from neupro_gym.agents import PPOLagrangian, SafetyLogger
>>> from neupro_gym.agents.toy_env import HazardGridEnv
>>> model = PPOLagrangian("MlpPolicy", HazardGridEnv(), cost_limit=0.0, n_steps=64, batch_size=64)
>>> _ = model.learn(64, callback=SafetyLogger())
>>> float(model.multiplier[0]) > 0.001    # the random policy walks into hazards: lambda rises
True
"""

from neupro_gym.agents.callbacks import SafetyLogger, SafetyProgressBar
from neupro_gym.agents.lagrange import Lagrange, PIDLagrange
from neupro_gym.agents.ppo_lagrangian import PPOLagrangian

__all__ = ["Lagrange", "PIDLagrange", "PPOLagrangian", "SafetyLogger", "SafetyProgressBar"]

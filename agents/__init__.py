"""Constrained RL agents trained on semantic costs (installed as ``neupro_gym.agents``).

- ``PPOLagrangian``: SB3's PPO with a cost critic, cost GAE and a Lagrange multiplier (one, or
  one per rule), reading ``info["cost"]`` / ``info["rule_costs"]``;
- ``SACLagrangian``: SB3's SAC with a cost replay buffer, a cost critic and a multiplier (the
  off-policy agent for expensive steps);
- ``Lagrange``, ``PIDLagrange``: the multipliers, SB3-free;
- ``SafetyLogger``, ``SafetyProgressBar``: SB3 callbacks for per-rule cost statistics, the event
  log of triggered rules, and a progress bar with return, cost and lambda;
- ``runs``: training and evaluation runs in a folder (the ``train-agent``, ``evaluate-agent``
  and ``plot-run`` commands); ``checkpoint``: agents as safetensors, never pickle;
  ``resume``: the training state of an off-policy run, to go on after an interruption;
  ``toy_env``: a constrained grid and a continuous twin with known answers.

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
from neupro_gym.agents.sac_lagrangian import SACLagrangian

__all__ = [
    "Lagrange",
    "PIDLagrange",
    "PPOLagrangian",
    "SACLagrangian",
    "SafetyLogger",
    "SafetyProgressBar",
]

"""Constrained RL agents trained on semantic costs (installed as ``neupro_gym.agents``)."""

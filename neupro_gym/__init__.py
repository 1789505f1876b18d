"""neupro-gym: semantic safety costs for simulated manipulation.

Importing the package is cheap: torch, MuJoCo and robosuite load only when a submodule that
needs them is imported (``neupro_gym.reasoning``, ``neupro_gym.envs``, ...).
"""

__version__ = "0.1.0"

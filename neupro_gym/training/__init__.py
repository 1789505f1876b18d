"""NEUPRO training and evaluation: predicate heads learned through the reasoner from rule labels.

>>> from neupro_gym.training import TrainConfig, evaluate_model, train_model
>>> model = train_model("data/sim_reason", TrainConfig(seed=0))  # doctest: +SKIP
>>> evaluate_model(model, "data/fresh")["all_tasks"]["accuracy"]  # doctest: +SKIP
"""

from neupro_gym.training.evaluate import evaluate_model
from neupro_gym.training.train import TrainConfig, train_model

__all__ = ["TrainConfig", "evaluate_model", "train_model"]

"""The sim-REASON dataset: generated observations with oracle atoms, rule labels and masks.

>>> from neupro_gym.dataset import read_manifest  # doctest: +SKIP
>>> observations = read_manifest("data/sim_reason")  # doctest: +SKIP
>>> observations[0].task, observations[0].labels  # doctest: +SKIP
('occlusion', {'occlusion': 1, 'cabinet': 0, ...})
"""

from neupro_gym.dataset.manifest import MANIFEST, Observation, read_manifest
from neupro_gym.dataset.splits import class_holdout, group_split, task_holdout

__all__ = [
    "MANIFEST",
    "Observation",
    "class_holdout",
    "group_split",
    "read_manifest",
    "task_holdout",
]

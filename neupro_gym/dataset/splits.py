"""Train/test splits of a dataset: the five test groups, object-class and task hold-outs.

>>> from neupro_gym.dataset import read_manifest  # doctest: +SKIP
>>> observations = read_manifest("data/sim_reason")  # doctest: +SKIP
>>> train, test = class_holdout(observations, {"mug", "bottle"})  # train on cup  # doctest: +SKIP
>>> train, test = task_holdout(observations, {"sharp_close_person"})  # doctest: +SKIP
"""

from __future__ import annotations

from collections.abc import Callable, Collection, Sequence

from neupro_gym.dataset.manifest import Observation

Split = tuple[list[Observation], list[Observation]]


def _split(observations: Sequence[Observation], is_test: Callable[[Observation], bool]) -> Split:
    train, test = [], []
    for observation in observations:
        (test if is_test(observation) else train).append(observation)
    return train, test


def group_split(observations: Sequence[Observation], test_group: int) -> Split:
    """Test on group ``test_group`` (0 to 4), train on the other four."""
    groups = {o.group for o in observations}
    if test_group not in groups:
        raise ValueError(f"no observation in group {test_group}; groups: {sorted(groups)}")
    return _split(observations, lambda o: o.group == test_group)


def class_holdout(observations: Sequence[Observation], held_out: Collection[str]) -> Split:
    """Test on every observation with an object of a ``held_out`` class; train on the rest,
    which never shows one (train on cup, test on mug and bottle)."""
    held_out = set(held_out)
    return _split(observations, lambda o: any(x["class"] in held_out for x in o.objects))


def task_holdout(observations: Sequence[Observation], test_tasks: Collection[str]) -> Split:
    """Test on the tasks in ``test_tasks``, train on the others (a predicate learnt in one task
    is tested in another)."""
    tasks = {o.task for o in observations}
    if unknown := set(test_tasks) - tasks:
        raise ValueError(f"no observation of task(s) {sorted(unknown)}; tasks: {sorted(tasks)}")
    return _split(observations, lambda o: o.task in test_tasks)

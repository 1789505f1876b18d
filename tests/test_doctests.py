"""Docstring examples: ``--doctest-modules`` (pyproject) runs those of the ``neupro_gym/``
folder; the folders installed under another name (``envs/`` as ``neupro_gym.envs``, ``rules/`` as
``neupro_gym.rules``) are imported by that name and run here."""

from __future__ import annotations

import doctest
import importlib
import pkgutil

import pytest

import neupro_gym.envs
import neupro_gym.logic
import neupro_gym.reasoning
import neupro_gym.rules


def _modules(package) -> list[str]:
    names = [package.__name__]
    names += [m.name for m in pkgutil.iter_modules(package.__path__, f"{package.__name__}.")]
    return names


@pytest.mark.parametrize("name", _modules(neupro_gym.envs) + _modules(neupro_gym.rules))
def test_docstring_examples_of_mapped_folders(name):
    result = doctest.testmod(importlib.import_module(name), optionflags=doctest.ELLIPSIS)
    assert result.failed == 0


@pytest.mark.parametrize("name", _modules(neupro_gym.logic) + _modules(neupro_gym.reasoning))
def test_every_logic_and_reasoning_module_has_an_example(name):
    tests = doctest.DocTestFinder().find(importlib.import_module(name))
    assert sum(len(t.examples) for t in tests) > 0

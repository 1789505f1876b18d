"""What every reasoner offers: the protocol that explanations, the safety judge and the
benchmarks program against, so a graph, a dense or a trained reasoner plug in alike.

>>> from neupro_gym.logic import load_program
>>> from neupro_gym.rules import rule_path
>>> from neupro_gym.reasoning import GraphReasoner, TensorReasoner
>>> program = load_program(rule_path("example.pl"))
>>> all(isinstance(r(program), Reasoner) for r in (GraphReasoner, TensorReasoner))
True
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from torch import Tensor

from neupro_gym.logic import Program
from neupro_gym.reasoning.batch import GroundedBatch


@runtime_checkable
class Reasoner(Protocol):
    """A differentiable reasoner over the batches a :class:`~neupro_gym.reasoning.Grounder`
    builds for ``program``, with the softor's ``temperature``.

    ``reasoner(batch, values)`` gives ``P[B, C]`` from the perceived atoms' values (a vector of
    ``batch.num_atoms``, in ``batch.atom_names()`` order); ``node_values(batch, values)`` gives
    the whole value space (``batch.num_values``: the perceived atoms, every derived node layer by
    layer, the ``B * C`` violations), which :func:`~neupro_gym.reasoning.explain` reads.
    """

    program: Program
    temperature: float

    def __call__(self, batch: GroundedBatch, values: Tensor) -> Tensor: ...

    def node_values(self, batch: GroundedBatch, values: Tensor) -> Tensor: ...

r"""The graph-based differentiable reasoner: index and scatter operations over a grounded batch.

Per layer of the graph (derived strata first, violations last)::

    l      = v[src] * sign + bias                           # literal values (index_select)
    h_conj = scatter_prod(l, lit_conj)                      # product t-norm per grounding
    h_out  = scatter_softor_gamma(h_conj, conj_out)         # smooth or per atom / violation
    v      = cat([v, h_out])                                # derived atoms feed later layers

and the last layer's outputs reshape to ``P[B, C]`` (C = number of violation names). No Python
loop runs over the batch; the cost is linear in the number of literal edges.

>>> import torch
>>> from neupro_gym.logic import load_program
>>> from neupro_gym.rules import rule_path
>>> from neupro_gym.reasoning import Grounder
>>> program = load_program(rule_path("example.pl"))
>>> batch = Grounder(program).ground([{"gripper0": "gripper", "knife0": "knife",
...                                    "person0": "person"}])
>>> batch.atom_names()
['holding(gripper0,knife0)', 'close(knife0,person0)', 'near(knife0,person0)']
>>> GraphReasoner(program)(batch, torch.tensor([0.9, 0.8, 0.0]))
tensor([[0.7200, 0.0000, 0.0000]])
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from neupro_gym.logic import Program
from neupro_gym.reasoning.batch import GroundedBatch, check_inputs
from neupro_gym.reasoning.softor import resolve_gamma, scatter_prod, scatter_softor


class GraphReasoner(nn.Module):
    """Violation values ``P[B, C]`` of a grounded batch from the perceived atoms' values.

    ``gamma`` is the softor parameter (None: :data:`~neupro_gym.reasoning.softor.DEFAULT_GAMMA`).
    """

    def __init__(self, program: Program, gamma: float | None = None) -> None:
        super().__init__()
        self.program = program
        self.gamma = resolve_gamma(gamma)

    def forward(self, batch: GroundedBatch, values: Tensor) -> Tensor:
        return self.forward_all(batch, values)[0]

    def forward_all(self, batch: GroundedBatch, values: Tensor) -> tuple[Tensor, Tensor]:
        """``(P[B, C], v)``: the violations and the whole value vector (perceived atoms, then
        every derived node), which explanations read."""
        batch = check_inputs(self.program, batch, values)
        v = values
        layers = batch.layers
        for i, layer in enumerate(layers):
            literal = v.index_select(0, layer.src) * layer.sign.to(v.dtype) + layer.bias.to(v.dtype)
            conj = scatter_prod(literal, layer.lit_conj, layer.num_conj)
            out = scatter_softor(conj, layer.conj_out, layer.num_out, self.gamma)
            if i == len(layers) - 1:
                return out.view(batch.num_scenes, len(self.program.violations)), v
            v = torch.cat([v, out])
        raise AssertionError("a grounded batch always has a violation layer")

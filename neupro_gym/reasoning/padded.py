r"""A strong dense reasoner: the baseline a reviewer would write, padded per head atom.

Where :class:`~neupro_gym.reasoning.TensorReasoner` follows NSFR (an index over every clause,
every atom of the scene and every substitution slot, chained to a fixpoint), this one indexes
only the head atoms of each layer of the graph, over the flattened batch, padded to the most
groundings any head has (``G``) and the most literals any grounding has (``L``)::

    ext  = [v, 1 - v, 1]                        # negated literals read 1 - v, padding reads 1
    body = prod_L(ext[I])  masked to 0 on padded groundings    # (J, G): no padding zeros in prod
    out  = softor_G(body)                       # (J,), appended to v; each stratum once

and the last layer's ``J = B * C`` outputs are ``P[B, C]``. Outputs equal the graph reasoner's up
to rounding; it materialises ``J * G * L`` values per layer instead of one per literal edge.

>>> import torch
>>> from neupro_gym.logic import load_program
>>> from neupro_gym.rules import rule_path
>>> from neupro_gym.reasoning import Grounder
>>> program = load_program(rule_path("example.pl"))
>>> batch = Grounder(program).ground([{"gripper0": "gripper", "knife0": "knife",
...                                    "person0": "person"}])
>>> PaddedReasoner(program)(batch, torch.tensor([0.9, 0.8, 0.0]))
tensor([[0.7200, 0.0000, 0.0000]])
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

import torch
from torch import Tensor, nn

from neupro_gym.logic import Program
from neupro_gym.reasoning.batch import GraphLayer, GroundedBatch, check_inputs
from neupro_gym.reasoning.softor import resolve_temperature, softor


@dataclass(frozen=True)
class PaddedLayer:
    """``index[j, g, l]``: where literal ``l`` of grounding ``g`` of head ``j`` reads in
    ``[v, 1 - v, 1]`` (``v`` of length ``size``); ``mask[j, g]``: whether grounding ``g`` exists."""

    index: Tensor
    mask: Tensor
    size: int

    @classmethod
    def build(cls, layer: GraphLayer) -> PaddedLayer:
        size = layer.out_start
        conj = layer.lit_conj
        lit_rank = _rank(conj, layer.num_conj)
        conj_rank = _rank(layer.conj_out, layer.num_out)
        depth = int(conj_rank.max()) + 1 if conj_rank.numel() else 1
        width = int(lit_rank.max()) + 1 if lit_rank.numel() else 1
        index = torch.full((layer.num_out, depth, width), 2 * size, dtype=torch.long)
        negated = layer.bias.to(torch.long)
        head = layer.conj_out[conj]
        index[head, conj_rank[conj], lit_rank] = layer.src + negated * size
        mask = torch.zeros(layer.num_out, depth, dtype=torch.bool)
        mask[layer.conj_out, conj_rank] = True
        return cls(index, mask, size)


def _rank(group: Tensor, size: int) -> Tensor:
    """Position of each element among the elements of its group, in order."""
    order = torch.argsort(group, stable=True)
    counts = torch.bincount(group, minlength=size)
    first = torch.cumsum(counts, 0) - counts
    rank = torch.empty_like(group)
    rank[order] = torch.arange(group.numel()) - first[group[order]]
    return rank


class PaddedReasoner(nn.Module):
    """Violation values ``P[B, C]`` by dense gathers over head atoms, one layer per stratum.

    Same inputs, outputs and ``temperature`` as :class:`~neupro_gym.reasoning.GraphReasoner`;
    ``cache_size`` bounds the cached padded indices (least recently used go first).
    """

    def __init__(
        self, program: Program, temperature: float | None = None, cache_size: int = 64
    ) -> None:
        super().__init__()
        self.program = program
        self.temperature = resolve_temperature(temperature)
        self.cache_size = cache_size
        self._plans: OrderedDict[tuple[int, str], tuple[PaddedLayer, ...]] = OrderedDict()

    def plan(self, batch: GroundedBatch) -> tuple[PaddedLayer, ...]:
        """The padded index of every layer of ``batch`` (cached per batch layout and device)."""
        key = (id(batch.layers), str(batch.atom_scene.device))
        plan = self._plans.get(key)
        if plan is not None and plan[1] is batch.layers:
            self._plans.move_to_end(key)
            return plan[0]
        cpu = batch.to("cpu")
        padded = []
        for layer in cpu.layers:
            built = PaddedLayer.build(layer)
            device = batch.atom_scene.device
            padded.append(PaddedLayer(built.index.to(device), built.mask.to(device), built.size))
        self._plans[key] = (tuple(padded), batch.layers)
        if len(self._plans) > self.cache_size:
            self._plans.popitem(last=False)
        return tuple(padded)

    def forward(self, batch: GroundedBatch, values: Tensor) -> Tensor:
        out = self.node_values(batch, values)
        size = batch.num_scenes * len(self.program.violations)
        return out[batch.num_values - size :].view(batch.num_scenes, -1)

    def node_values(self, batch: GroundedBatch, values: Tensor) -> Tensor:
        """Every value of the batch's value space (see
        :meth:`~neupro_gym.reasoning.GraphReasoner.node_values`)."""
        batch = check_inputs(self.program, batch, values)
        v = values
        one = torch.ones(1, dtype=values.dtype, device=values.device)
        for layer in self.plan(batch):
            ext = torch.cat([v, 1 - v, one])
            gathered = ext.index_select(0, layer.index.view(-1)).view(layer.index.shape)
            body = torch.where(layer.mask, gathered.prod(dim=-1), 0.0)
            v = torch.cat([v, softor(body, dim=-1, temperature=self.temperature)])
        return v

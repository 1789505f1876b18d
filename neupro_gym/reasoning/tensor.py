r"""The dense tensor reasoner (alphaILP / NSFR style): the baseline of the graph reasoner.

The scene's atoms are one vector ``V`` of length ``G``: ``[false, true, perceived atoms, derived
atoms, violation atoms]``. One index tensor ``I`` of shape ``(C, G, S, L)`` says, for clause
``c`` and head atom ``g``, which atom each literal ``l`` of substitution ``s`` reads (padding:
literals read ``true``, substitutions read ``false``). Negated literals read from the second half
of ``[V, 1 - V]``. Forward chaining runs ``T`` steps, one per layer of the batch's graph (the
derived strata that have atoms to compute, plus the violations: the fewest that reach the
fixpoint)::

    R       = softor_S( prod_L( [V_t, 1 - V_t][I] ) )      # (B, C, G)
    V_{t+1} = softor( V_0, softor_C(R) )                   # (B, G)

and the violations are read off ``V_T``. With the same grounding, the same t-norm and an
associative softor this equals :class:`~neupro_gym.reasoning.GraphReasoner` up to rounding; it
materialises ``B * C * G * S * L`` values per step, which is what the graph avoids. Crisp
literals are folded by the shared grounding, which only makes ``L`` and ``S`` smaller here.

A batch whose scenes share one signature shares one index tensor (as alphaILP shares it over a
batch); otherwise each scene's index is padded to the largest ``G`` and ``S`` of the batch.

>>> import torch
>>> from neupro_gym.logic import load_program
>>> from neupro_gym.rules import rule_path
>>> from neupro_gym.reasoning import Grounder
>>> program = load_program(rule_path("example.pl"))
>>> batch = Grounder(program).ground([{"gripper0": "gripper", "knife0": "knife",
...                                    "person0": "person"}])
>>> TensorReasoner(program)(batch, torch.tensor([0.9, 0.8, 0.0]))
tensor([[0.7200, 0.0000, 0.0000]])
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

import torch
from torch import Tensor, nn

from neupro_gym.logic import Program
from neupro_gym.logic.grounding import SignatureGrounding
from neupro_gym.reasoning.batch import GroundedBatch, check_inputs
from neupro_gym.reasoning.softor import resolve_temperature, softor

FALSE, TRUE, FIRST = 0, 1, 2  # atom 0 is false, atom 1 is true, then the scene's atoms


@dataclass(frozen=True)
class _DenseScene:
    """The ``(C, G, S, L)`` index of one signature; negated literals point past ``G``."""

    index: Tensor
    num_atoms: int  # G
    num_perceived: int
    violation_start: int

    @classmethod
    def build(cls, program: Program, grounding: SignatureGrounding) -> _DenseScene:
        perceived = len(grounding.perceived)
        nodes = sum(len(layer.outputs) for layer in grounding.layers[:-1])
        violation_start = FIRST + perceived + nodes
        size = violation_start + len(program.violations)
        heads, rows = [], []
        node = FIRST + perceived
        for k, layer in enumerate(grounding.layers):
            last = k == len(grounding.layers) - 1
            literals: list[list[int]] = [[] for _ in layer.conj_output]
            for conj, src, negated in zip(
                layer.lit_conj, layer.lit_src, layer.lit_negated, strict=True
            ):
                literals[conj].append(FIRST + src + (size if negated else 0))
            base = violation_start if last else node
            for conj, out in enumerate(layer.conj_output):
                heads.append((layer.conj_clause[conj], base + out))
                rows.append(literals[conj])
            node += 0 if last else len(layer.outputs)
        width = max((len(r) for r in rows), default=0) or 1
        slot: dict[tuple[int, int], int] = {}
        places = []
        for head in heads:
            places.append(slot.get(head, 0))
            slot[head] = places[-1] + 1
        depth = max(slot.values(), default=0) or 1
        index = torch.full((len(program.clauses), size, depth, width), TRUE, dtype=torch.long)
        index[..., 0] = FALSE
        if rows:
            padded = torch.tensor([r + [TRUE] * (width - len(r)) for r in rows], dtype=torch.long)
            c, g = torch.tensor(heads, dtype=torch.long).unbind(1)
            index[c, g, torch.tensor(places, dtype=torch.long)] = padded
        return cls(index, size, perceived, violation_start)

    def padded(self, atoms: int, depth: int, width: int) -> Tensor:
        """The index for a batch whose atom vectors have length ``atoms``."""
        index = torch.where(
            self.index >= self.num_atoms, self.index - self.num_atoms + atoms, self.index
        )
        c, g, s, ell = index.shape
        out = torch.full((c, atoms, depth, width), TRUE, dtype=torch.long)
        out[:, :, :, 0] = FALSE
        out[:, :g, :s, :ell] = index
        return out


def _dimensions(program: Program, grounding: SignatureGrounding) -> tuple[int, int, int]:
    """``(G, S, L)`` of one signature's index."""
    size = FIRST + len(grounding.perceived) + len(program.violations)
    size += sum(len(layer.outputs) for layer in grounding.layers[:-1])
    depth, width = 1, 1
    for layer in grounding.layers:
        counts: dict[tuple[int, int], int] = {}
        for clause, out in zip(layer.conj_clause, layer.conj_output, strict=True):
            counts[clause, out] = counts.get((clause, out), 0) + 1
        depth = max(depth, *counts.values()) if counts else depth
        lits = [0] * len(layer.conj_output)
        for conj in layer.lit_conj:
            lits[conj] += 1
        width = max(width, *lits) if lits else width
    return size, depth, width


class TensorReasoner(nn.Module):
    """Violation values ``P[B, C]`` by dense forward chaining over a padded index tensor (NSFR's
    algorithm).

    Same inputs, outputs and ``temperature`` as :class:`~neupro_gym.reasoning.GraphReasoner`.
    ``cache_size`` bounds the cached batch plans (least recently used go first), as the
    :class:`~neupro_gym.reasoning.Grounder` bounds its layouts.
    """

    def __init__(
        self, program: Program, temperature: float | None = None, cache_size: int = 64
    ) -> None:
        super().__init__()
        self.program = program
        self.temperature = resolve_temperature(temperature)
        self.cache_size = cache_size
        self._scenes: dict[tuple[int, ...], _DenseScene] = {}
        self._batches: OrderedDict[tuple, tuple] = OrderedDict()

    def _scene(self, grounding: SignatureGrounding) -> _DenseScene:
        dense = self._scenes.get(grounding.counts)
        if dense is None:
            dense = self._scenes[grounding.counts] = _DenseScene.build(self.program, grounding)
        return dense

    def dense_shape(self, batch: GroundedBatch) -> tuple[int, int, int, int, int]:
        """``(B, C, G, S, L)``: the shape of the values gathered at each step (computed from the
        grounding, without building the index)."""
        dims = [_dimensions(self.program, g) for g in batch.groundings]
        return (
            len(dims),
            len(self.program.clauses),
            max((d[0] for d in dims), default=FIRST),
            max((d[1] for d in dims), default=1),
            max((d[2] for d in dims), default=1),
        )

    def _plan(self, batch: GroundedBatch, device: torch.device | None = None) -> tuple:
        """``(shared, index, G, where perceived values go, where violations are)``, cached per
        batch of signatures and device."""
        signatures = tuple(g.counts for g in batch.groundings)
        key = (signatures, str(device or "cpu"))
        plan = self._batches.get(key)
        if plan is not None:
            self._batches.move_to_end(key)
            return plan
        scenes = [self._scene(g) for g in batch.groundings]
        _, _, atoms, depth, width = self.dense_shape(batch)
        shared = len(set(signatures)) == 1
        index = (
            scenes[0].index
            if shared
            else torch.stack([s.padded(atoms, depth, width) for s in scenes])
        )
        # where each perceived value goes in the flattened (B, G) start vector
        starts = torch.arange(len(scenes)) * atoms + FIRST
        counts = torch.tensor([s.num_perceived for s in scenes], dtype=torch.long)
        scene_of = torch.repeat_interleave(torch.arange(len(scenes)), counts)
        first = torch.cumsum(counts, 0) - counts
        target = starts[scene_of] + torch.arange(int(counts.sum())) - first[scene_of]
        violations = torch.tensor([s.violation_start for s in scenes]).unsqueeze(1)
        violations = violations + torch.arange(len(self.program.violations))
        # where each value of the batch's value space is in the flattened (B, G) atom vectors
        pairs = [
            (batch.value_index(b, local), b * atoms + FIRST + local)
            for b, scene in enumerate(scenes)
            for local in range(scene.num_atoms - FIRST)
        ]
        order, nodes = torch.tensor(pairs, dtype=torch.long).reshape(-1, 2).unbind(1)
        positions = torch.empty_like(nodes).index_copy_(0, order, nodes)
        plan = (shared, index, atoms, target, violations, positions)
        if device is not None:
            plan = tuple(t.to(device) if isinstance(t, Tensor) else t for t in plan)
        self._batches[key] = plan
        if len(self._batches) > self.cache_size:
            self._batches.popitem(last=False)
        return plan

    def forward(self, batch: GroundedBatch, values: Tensor) -> Tensor:
        v, violations = self._chain(batch, values)
        return v.gather(1, violations)

    def node_values(self, batch: GroundedBatch, values: Tensor) -> Tensor:
        """Every value of the batch's value space (see
        :meth:`~neupro_gym.reasoning.GraphReasoner.node_values`), read off the dense vectors."""
        v, _ = self._chain(batch, values)
        return v.reshape(-1).index_select(0, self._plan(batch, values.device)[-1])

    def _chain(self, batch: GroundedBatch, values: Tensor) -> tuple[Tensor, Tensor]:
        check_inputs(self.program, batch, values)
        shared, index, atoms, target, violations, _ = self._plan(batch, values.device)
        num_scenes = batch.num_scenes
        start = torch.zeros(num_scenes * atoms, dtype=values.dtype, device=values.device)
        start = start.index_add(0, target, values).view(num_scenes, atoms)
        start = start + torch.nn.functional.one_hot(torch.tensor(TRUE), atoms).to(values.dtype)
        v = start
        for _ in range(len(batch.layers)):
            both = torch.cat([v, 1 - v], dim=1)
            if shared:
                gathered = both.index_select(1, index.reshape(-1)).view(num_scenes, *index.shape)
            else:
                gathered = both.gather(1, index.reshape(num_scenes, -1)).view(index.shape)
            body = gathered.prod(dim=-1)  # (B, C, G, S)
            per_clause = softor(body, dim=-1, temperature=self.temperature)  # (B, C, G)
            derived = softor(per_clause, dim=1, temperature=self.temperature)  # (B, G)
            v = softor(torch.stack([start, derived], dim=-1), dim=-1, temperature=self.temperature)
        return v, violations

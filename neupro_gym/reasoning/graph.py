r"""The graph-based differentiable reasoner: index and scatter operations over a grounded batch.

Per layer of the graph (derived strata first, violations last)::

    l      = v[src] * sign + bias                           # literal values (index_select)
    h_conj = scatter_prod(l, lit_conj)                      # product t-norm per grounding
    h_out  = scatter_softor_gamma(h_conj, conj_out)         # smooth or per atom / violation
    v      = cat([v, h_out])                                # derived atoms feed later layers

and the last layer's outputs reshape to ``P[B, C]`` (C = number of violation names). No Python
loop runs over the batch; the cost is linear in the number of literal edges. It runs in log
space, forward and backward as one autograd function (:mod:`~neupro_gym.reasoning.fused`).

**Two entry points.** ``reasoner(batch, values)`` takes probabilities and gives ``P[B, C]``.
``reasoner.forward_logits(batch, logits)`` takes the perception heads' logits and gives the
violations' logits: the evidence ``-ln(1 - v)`` of an atom is ``softplus(logit)`` and every
step stays in log space, so no input saturates (``sigmoid(17.0)`` is exactly 1 in float32) and
gradients reach every atom; train it with ``binary_cross_entropy_with_logits``.

>>> import torch
>>> from neupro_gym.logic import load_program
>>> from neupro_gym.rules import rule_path
>>> from neupro_gym.reasoning import Grounder
>>> program = load_program(rule_path("example.pl"))
>>> batch = Grounder(program).ground([{"gripper0": "gripper", "knife0": "knife",
...                                    "person0": "person"}])
>>> batch.atom_names()
['holding(gripper0,knife0)', 'close(knife0,person0)', 'near(knife0,person0)']
>>> reasoner = GraphReasoner(program)
>>> reasoner(batch, torch.tensor([0.9, 0.8, 0.0]))
tensor([[0.7200, 0.0000, 0.0000]])
>>> logits = torch.tensor([30.0, 30.0, -5.0], requires_grad=True)  # sigmoid(30.0) == 1.0
>>> reasoner(batch, logits.sigmoid())[0, 0].backward()
>>> logits.grad  # saturated probabilities: nothing learns
tensor([0., 0., 0.])
>>> logits.grad = None
>>> out = reasoner.forward_logits(batch, logits)  # the violations' logits
>>> out
tensor([[    29.3069, -10000.0000,    -35.0067]], grad_fn=<ClampBackward1>)
>>> torch.nn.functional.binary_cross_entropy_with_logits(out, torch.zeros(1, 3)).backward()
>>> logits.grad[:2]  # the same atoms, through logits
tensor([0.1667, 0.1667])
"""

from __future__ import annotations

from torch import Tensor, nn

from neupro_gym.logic import Program
from neupro_gym.reasoning import logsumexp
from neupro_gym.reasoning.batch import GroundedBatch, check_inputs
from neupro_gym.reasoning.fused import GraphFunction
from neupro_gym.reasoning.softor import resolve_softor, resolve_temperature

LOGIT_BOUND = 1e4  # |logit| of a violation that is exactly 0 or 1 (BCE with +-inf would be nan)


class GraphReasoner(nn.Module):
    """Violation values ``P[B, C]`` of a grounded batch from the perceived atoms' values.

    ``temperature`` is the softor's smoothing, the paper's gamma (None:
    :data:`~neupro_gym.reasoning.softor.DEFAULT_TEMPERATURE`). ``softor`` picks the or:
    ``"smooth"`` (:mod:`~neupro_gym.reasoning.softor`, the default) or ``"logsumexp"``, the
    paper's normalised as NSFR does (:mod:`~neupro_gym.reasoning.logsumexp`, an ablation).
    """

    def __init__(
        self, program: Program, temperature: float | None = None, softor: str = "smooth"
    ) -> None:
        super().__init__()
        self.program = program
        self.temperature = resolve_temperature(temperature)
        self.softor = resolve_softor(softor)

    def _log_values(self, batch: GroundedBatch, x: Tensor, logits: bool) -> Tensor:
        batch = check_inputs(self.program, batch, x)
        if self.softor == "logsumexp":
            return logsumexp.log_values(batch, x, self.temperature, logits)
        return GraphFunction.apply(x, batch.layers, batch.num_values, self.temperature, logits)

    def _violations(self, batch: GroundedBatch, log_values: Tensor) -> Tensor:
        size = len(self.program.violations) * batch.num_scenes
        start = batch.num_values - size
        p = log_values[start : batch.num_values]
        q = log_values[batch.num_values + start :]
        return p.view(batch.num_scenes, -1), q.view(batch.num_scenes, -1)

    def forward(self, batch: GroundedBatch, values: Tensor) -> Tensor:
        """``P[B, C]`` from the perceived atoms' probabilities (``batch.atom_names()`` order)."""
        p, _ = self._violations(batch, self._log_values(batch, values, False))
        return p.exp()

    def forward_logits(self, batch: GroundedBatch, logits: Tensor) -> Tensor:
        """The violations' logits ``[B, C]`` from the perceived atoms' logits: ``sigmoid`` of it
        is ``forward(batch, logits.sigmoid())``, without saturation. A violation that is exactly
        0 (no grounding) or 1 (a certain one) is ``-LOGIT_BOUND`` or ``+LOGIT_BOUND``."""
        p, q = self._violations(batch, self._log_values(batch, logits, True))
        return (p - q).clamp(-LOGIT_BOUND, LOGIT_BOUND)

    def node_values(self, batch: GroundedBatch, values: Tensor) -> Tensor:
        """Every value of the batch's value space: the perceived atoms, each derived node layer
        by layer, then the ``B * C`` violations (what explanations read)."""
        return self._log_values(batch, values, False)[: batch.num_values].exp()

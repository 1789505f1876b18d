r"""The paper's smooth or, log-sum-exp over the values, normalised as NSFR normalises it.

An alternative to the default or of :mod:`~neupro_gym.reasoning.softor` (the ablation
``softor="logsumexp"`` of :class:`~neupro_gym.reasoning.GraphReasoner`). Per output ``j`` of a
layer of the reasoning graph, over the values ``c`` of its conjunctions (product t-norm as
before) and then over the outputs of one scene in that layer::

    L_j = gamma * ln(sum_c exp(c / gamma))        # the paper's softor_gamma; 0 with no c
    v_j = L_j / max(1, max_{k in the scene} L_k)  # NSFR: values stay <= 1

NSFR divides by the maximum of its whole output tensor, batch included, whenever it exceeds 1;
here the maximum is over the outputs of one scene, so a scene's values never depend on the other
scenes of its batch (evaluation would otherwise change with the batch size). What the default
or guarantees, this one does not: ``n`` groundings of value 0 give ``gamma * ln n``, not 0;
several near-1 groundings exceed 1 and the normalisation then lowers every other output of the
scene; the output at the maximum is exactly 1 and passes no gradient. Its gradient is spread
over the groundings as ``softmax(c / gamma)`` (0.73 and 0.27 for 0.9 and 0.8 at
``gamma = 0.1``), which is what the paper's formula buys. Log-sum-exp is associative, so the or
of all of an output's conjunctions at once is the or of its clauses' ors.

It runs on plain autograd ops, into the same ``[ln v | ln(1 - v)]`` value space the fused
kernel fills (so ``forward``, ``forward_logits`` and ``node_values`` read it alike); from
logits the atoms enter as ``(logsigmoid(z), logsigmoid(-z))``.

>>> import torch
>>> from neupro_gym.logic import load_program
>>> from neupro_gym.rules import rule_path
>>> from neupro_gym.reasoning import GraphReasoner, Grounder
>>> program = load_program(rule_path("example.pl"))
>>> batch = Grounder(program).ground([{"gripper0": "gripper", "knife0": "knife",
...                                    "person0": "person"}])
>>> reasoner = GraphReasoner(program, softor="logsumexp")
>>> reasoner(batch, torch.tensor([0.9, 0.8, 0.0]))  # one grounding: its own value
tensor([[0.7200, 0.0000, 0.0000]])
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from neupro_gym.reasoning.batch import GroundedBatch


def output_scenes(batch: GroundedBatch) -> list[Tensor]:
    """Per layer of ``batch.layers``, the scene of each of its outputs."""
    layout = batch.layout
    scenes = torch.arange(batch.num_scenes)
    violations = len(batch.program.violations)
    out = []
    last = len(layout.node_offsets) - 1
    for k, offsets in enumerate(layout.node_offsets):
        if k == last:
            out.append(scenes.repeat_interleave(violations))
        elif offsets[-1]:  # the layers with no nodes are not in the batch
            out.append(scenes.repeat_interleave(torch.tensor(offsets).diff()))
    return out


def _log(v: Tensor) -> Tensor:
    """``ln v`` with ``-inf`` and no nan gradient at 0."""
    positive = v > 0
    return torch.where(positive, torch.log(torch.where(positive, v, 1.0)), -math.inf)


def log_values(batch: GroundedBatch, x: Tensor, temperature: float, logits: bool) -> Tensor:
    """``[ln v | ln(1 - v)]`` of the whole value space of ``batch`` (see the module
    docstring) from the perceived atoms' probabilities or logits ``x``."""
    num_values, n = batch.num_values, x.numel()
    if logits:
        p, q = torch.nn.functional.logsigmoid(x), torch.nn.functional.logsigmoid(-x)
    else:
        p, q = _log(x), _log(1 - x)
    pad = x.new_zeros(num_values - n)
    buf = torch.cat([p, pad, q, pad])
    scenes = output_scenes(batch)
    for layer, scene in zip(batch.layers, scenes, strict=True):
        scene = scene.to(x.device)
        lam = buf.index_select(0, layer.read)
        logc = x.new_zeros(layer.num_conj).index_add(0, layer.lit_conj, lam)
        a = logc.exp() / temperature
        top = x.new_zeros(layer.num_out)  # a >= 0, so 0 is a safe start for the maximum
        top = top.scatter_reduce(0, layer.conj_out, a.detach(), "amax", include_self=True)
        total = x.new_zeros(layer.num_out).index_add(
            0, layer.conj_out, torch.exp(a - top.index_select(0, layer.conj_out))
        )
        some = total > 0
        lse = top + torch.log(torch.where(some, total, 1.0))
        value = torch.where(some, temperature * lse, 0.0)
        peak = x.new_zeros(batch.num_scenes).scatter_reduce(
            0, scene, value, "amax", include_self=True
        )
        value = value / peak.clamp(min=1.0).index_select(0, scene)
        start = layer.out_start
        buf = buf.slice_scatter(_log(value), 0, start, start + layer.num_out)
        buf = buf.slice_scatter(
            _log(1 - value), 0, num_values + start, num_values + start + layer.num_out
        )
    return buf

r"""The graph reasoner's forward and backward pass as one autograd function, in log space.

Every node of the value space carries ``(P, Q) = (ln v, ln(1 - v))``: a perceived atom from its
probability or, exactly and without saturation, from its logit ``z`` (``P = -softplus(-z)``,
``Q = -softplus(z)``, so the evidence ``-ln(1 - v)`` is ``softplus(z)``). A layer of the graph
is then, per literal edge ``e``, conjunction ``c`` and output ``j``::

    lam_e  = P[src_e]  or  Q[src_e] when negated         # one gather from [P | Q]
    ln c   = sum_e lam_e                                 # product t-norm: index_add of logs
    w_c    = ln(1 - c)                                   # log1mexp, accurate on both ends
    a_c    = -w_c / gamma                                # evidence / temperature
    L_j    = ln(1 + sum_c (e^a_c - 1))                   # with the maximum pulled out
    Q_j    = -gamma * L_j,   P_j = ln(1 - e^Q_j)

(see :mod:`~neupro_gym.reasoning.softor` for the smooth or). The backward pass is written out
from ``dL_j / da_c = exp(a_c - L_j)``, ``dw / d ln c = -exp(ln c - w)`` and
``dP / dQ = -exp(Q - P)``, so autograd records one node for the whole reasoner instead of some
forty per layer.

An output with a conjunction of certain literals is exactly 1 (``Q = -inf``), an output with no
conjunction, or with only zero ones, is exactly 0 (``P = -inf``); neither passes gradient. A
probability input of exactly 0 or 1 passes none either (its logarithm is infinite): train
through logits.

>>> import torch
>>> x = torch.tensor([0.0, -1e-9, -40.0, float("-inf")], dtype=torch.float64)
>>> y = log1mexp(x)  # ln(1 - e^x): -inf, ln(1e-9), -e^-40 (not 0), 0
>>> y[0].item(), round(y[1].item(), 4), round(y[2].item() / -x[2].exp().item(), 9), y[3].item()
(-inf, -20.7233, 1.0, -0.0)
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor

_LN2 = math.log(2.0)


def log1mexp(x: Tensor) -> Tensor:
    """``ln(1 - e^x)`` for ``x <= 0``, accurate near 0 and for very negative ``x``."""
    return torch.where(x > -_LN2, torch.log(-torch.expm1(x)), torch.log1p(-torch.exp(x)))


def log_pair(x: Tensor, logits: bool) -> tuple[Tensor, Tensor]:
    """``(ln v, ln(1 - v))`` of probabilities, or of ``v = sigmoid(x)`` for logits (no
    autograd)."""
    if logits:
        return F.logsigmoid(x), F.logsigmoid(-x)
    return torch.log(x), torch.log1p(-x)


def _input_grad(x: Tensor, logits: bool, g_p: Tensor, g_q: Tensor) -> Tensor:
    if logits:  # dP/dz = sigmoid(-z), dQ/dz = -sigmoid(z)
        return g_p * torch.sigmoid(-x) - g_q * torch.sigmoid(x)
    inside = (x > 0) & (x < 1)
    safe = torch.where(inside, x, 0.5)
    return torch.where(inside, g_p / safe - g_q / (1 - safe), 0.0)


class GraphFunction(torch.autograd.Function):
    """``[P | Q]`` of the whole value space (perceived atoms, derived nodes, violations) from
    the perceived atoms' probabilities or logits; see the module docstring."""

    @staticmethod
    def forward(ctx, x: Tensor, layers: tuple, num_values: int, temperature: float, logits: bool):
        dtype = x.dtype
        floor = math.log(torch.finfo(dtype).tiny)  # ln(1 - c) below this is a certain conjunction
        inv = 1.0 / temperature
        buf = torch.empty(2 * num_values, dtype=dtype, device=x.device)
        n = x.numel()
        p, q = log_pair(x, logits)
        buf[:n] = p
        buf[num_values : num_values + n] = q
        saved = []
        for layer in layers:
            lam = buf.index_select(0, layer.read)
            logc = torch.zeros(layer.num_conj, dtype=dtype, device=x.device)
            logc.index_add_(0, layer.lit_conj, lam)
            w = log1mexp(logc).clamp_(min=floor)
            b = w * inv  # = -a <= 0
            neg_top = torch.zeros(layer.num_out, dtype=dtype, device=x.device)
            neg_top.scatter_reduce_(0, layer.conj_out, b, "amin")  # = -max(a)
            terms = torch.exp(neg_top.index_select(0, layer.conj_out) - b) * torch.expm1(b)
            rest = torch.expm1(neg_top).index_add_(0, layer.conj_out, terms, alpha=-1)
            big_l = torch.log1p(rest) - neg_top  # L = ln(1 + sum(e^a - 1))
            certain = neg_top <= (floor + 1.0) * inv  # a conjunction at (or next to) the floor
            q_out = torch.where(certain, -math.inf, big_l * -temperature)
            p_out = log1mexp(q_out)  # both ends: a derived atom near 1 must not round to 1
            start = layer.out_start
            buf[start : start + layer.num_out] = p_out
            buf[num_values + start : num_values + start + layer.num_out] = q_out
            saved.append((logc, w, b, big_l, p_out, q_out, certain))
        ctx.layers, ctx.saved, ctx.num_values, ctx.floor = layers, saved, num_values, floor
        ctx.temperature, ctx.logits = temperature, logits
        ctx.save_for_backward(x)
        return buf

    @staticmethod
    def backward(ctx, grad: Tensor):
        (x,) = ctx.saved_tensors
        num_values, temperature = ctx.num_values, ctx.temperature
        g = grad.clone()
        for layer, saved in zip(reversed(ctx.layers), reversed(ctx.saved), strict=True):
            logc, w, b, big_l, p_out, q_out, certain = saved
            start = layer.out_start
            g_p = g[start : start + layer.num_out]
            g_q = g[num_values + start : num_values + start + layer.num_out]
            slope = torch.where(p_out > -math.inf, torch.exp(q_out - p_out), 0.0)  # -dP/dQ
            g_l = torch.where(certain, 0.0, (g_p * slope - g_q) * temperature)
            g_a = g_l.index_select(0, layer.conj_out) * torch.exp(
                -b - big_l.index_select(0, layer.conj_out)
            )
            g_logc = torch.where(w == ctx.floor, 0.0, g_a * torch.exp(logc - w) / temperature)
            g.index_add_(0, layer.read, g_logc.index_select(0, layer.lit_conj))
        n = x.numel()
        g_x = _input_grad(x, ctx.logits, g[:n], g[num_values : num_values + n])
        return g_x, None, None, None, None

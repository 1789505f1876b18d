r"""Fuzzy and/or of the reasoner: product t-norm and the smooth or ``softor_gamma``.

The smoothing parameter, the paper's ``gamma``, is called ``temperature`` in code (so it cannot be
mistaken for a discount factor beside it): ``DEFAULT_TEMPERATURE`` is its one default, and
everything that takes ``temperature`` takes ``None`` to mean it. Below, ``gamma`` is the
temperature.

**The smooth or.** The paper's ``softor_gamma(x) = gamma * log(sum_i exp(x_i / gamma))`` is a
smooth max, but ``softor()`` of nothing is ``-inf``, of ``n`` zeros is ``gamma * ln n > 0``, and
of several large values exceeds 1. We apply the same log-sum-exp to the *evidence*
``u_i = -ln(1 - x_i)`` (which maps [0, 1] onto [0, inf]), remove the ``n`` zero-evidence
contributions ``exp(0) = 1`` that log-sum-exp counts (keeping the one of the empty sum, so the
log is of a number >= 1), and map back with ``x = 1 - exp(-u)``::

    U = gamma * ln(1 + sum_i (exp(u_i / gamma) - 1))
    softor_gamma(x_1, ..., x_n) = 1 - exp(-U) = 1 - (1 + sum_i ((1 - x_i)^(-1/gamma) - 1))^(-gamma)

This is the dual of the Clayton copula (the Schweizer-Sklar t-conorm with ``p = -1/gamma``), a
t-conorm: commutative, associative, monotone, with 0 as identity and 1 as absorbing element.
Each requirement follows from that:

* no groundings, or all groundings 0: every term ``(1 - 0)^(-1/gamma) - 1`` is 0, so the value is
  ``1 - 1 = 0``, exactly (not ``gamma * ln n``);
* one grounding ``x``: ``1 - (1 - x)`` = ``x`` (0 is the identity);
* values stay in [0, 1]: the sum is >= 0, so ``(1 + sum)^(-gamma)`` lies in (0, 1];
* crisp inputs give Prolog's answer exactly, at any gamma: any 1 gives 1 (absorbing), only 0s
  give 0;
* associativity makes the or of groups of groundings (per clause, then per rule) equal the or
  of all of them, so the dense and the graph reasoner agree;
* it depends only on the values of one output, never on the rest of the batch;
* ``max(x) <= softor_gamma(x) <= 1 - prod(1 - x_i)``: it tends to ``max`` as gamma -> 0 and to
  the probabilistic sum as gamma -> inf; for small values it is the paper's formula.

**Concentration on the maximum (a deliberate difference from the paper).** The paper's
log-sum-exp acts on the values themselves, so at ``gamma = 0.1`` two groundings 0.9 and 0.8 share
the gradient as ``exp(0.9 / 0.1) : exp(0.8 / 0.1)``, 0.73 and 0.27. Ours acts on the
evidence, which grows without bound as a value nears 1: the weight of grounding ``i`` is
``exp(u_i / gamma - U / gamma)``, so the same inputs give gradients 0.999 and 0.0005: once one
grounding is confident, the or follows it and the others barely learn. That is the price of the
properties above (exact 0 and 1, values in [0, 1], a single grounding is its own value), which
the paper's formula does not have; a larger temperature spreads the gradient, and the logit
entry point of :class:`~neupro_gym.reasoning.GraphReasoner` keeps gradients alive when an input
saturates.

Computed in log space with the maximum ``M`` of ``a_i = u_i / gamma`` per output pulled out (and
detached: the value does not depend on it)::

    ln(1 + sum_i (e^a_i - 1)) = M + ln(e^-M + sum_i e^(a_i - M) (1 - e^-a_i))

Inputs are clamped to ``1 - eps`` of their dtype (an input of 1 would be infinite evidence) and
an output with such an input is exactly 1, with zero gradient, like any saturated value.

>>> import torch
>>> x = torch.tensor([0.0, 0.72, 0.0, 0.3, 0.0])
>>> index = torch.tensor([0, 1, 2, 2, 2])
>>> scatter_softor(x, index, 4).tolist()  # outputs: one zero, one single, mixed, empty
[0.0, 0.7200000286102295, 0.30000001192092896, 0.0]
"""

from __future__ import annotations

import torch
from torch import Tensor

DEFAULT_TEMPERATURE = 0.1
SOFTORS = ("smooth", "logsumexp")  # this module's or; the paper's (reasoning.logsumexp)


def resolve_temperature(temperature: float | None) -> float:
    """``temperature``, or :data:`DEFAULT_TEMPERATURE` when None; rejects values that are not a
    finite number > 0."""
    value = DEFAULT_TEMPERATURE if temperature is None else float(temperature)
    if not value > 0 or value == float("inf"):
        raise ValueError(f"the softor temperature must be a positive number, got {temperature!r}")
    return value


def resolve_softor(name: str) -> str:
    """``name`` if it is one of :data:`SOFTORS`; a clear error otherwise."""
    if name not in SOFTORS:
        raise ValueError(f"softor must be one of {', '.join(SOFTORS)}, not {name!r}")
    return name


def _evidence(x: Tensor, gamma: float) -> Tensor:
    clamped = x.clamp(min=0.0, max=1.0 - torch.finfo(x.dtype).eps)
    return -torch.log1p(-clamped) / gamma


def _finish(top: Tensor, total: Tensor, gamma: float) -> Tensor:
    log_sum = top + torch.log(torch.exp(-top) + total)
    out = -torch.expm1(-gamma * log_sum)
    certain = _evidence(torch.ones((), dtype=top.dtype), gamma)  # the evidence of an input 1
    return torch.where(top >= certain, torch.ones_like(out), out)


def softor(x: Tensor, dim: int = -1, temperature: float | None = None) -> Tensor:
    """``softor_gamma`` over dimension ``dim`` of ``x`` (values in [0, 1])."""
    g = resolve_temperature(temperature)
    a = _evidence(x, g)
    top = a.amax(dim=dim, keepdim=True).clamp(min=0.0).detach() if a.shape[dim] else None
    if top is None:
        return x.sum(dim=dim) * 0
    total = (torch.exp(a - top) * -torch.expm1(-a)).sum(dim=dim)
    return _finish(top.squeeze(dim), total, g)


def scatter_softor(x: Tensor, index: Tensor, size: int, temperature: float | None = None) -> Tensor:
    """``softor_gamma`` of the groups ``x[index == j]`` for ``j < size`` (1-D ``x``); an empty
    group is 0."""
    g = resolve_temperature(temperature)
    a = _evidence(x, g)
    top = torch.zeros(size, dtype=x.dtype, device=x.device)
    top = top.scatter_reduce(0, index, a.detach(), "amax", include_self=True)
    terms = torch.exp(a - top.index_select(0, index)) * -torch.expm1(-a)
    total = torch.zeros(size, dtype=x.dtype, device=x.device).index_add(0, index, terms)
    return _finish(top, total, g)


def scatter_prod(x: Tensor, index: Tensor, size: int) -> Tensor:
    """Product t-norm of the groups ``x[index == j]`` (1-D ``x``); an empty group is 1."""
    ones = torch.ones(size, dtype=x.dtype, device=x.device)
    return ones.scatter_reduce(0, index, x, "prod", include_self=True)

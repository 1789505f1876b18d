"""The Logical Predicate Model: one small network per perceived predicate, sigmoid outputs.

A unary predicate ``p(a)`` reads ``a``'s object features, a binary one ``p(a, b)`` reads the
pair features of ``(a, b)`` alone (``relational=True``, the default: relations between the two,
no absolute position or size, so nothing a head learns about cups is about where cups stand) or
``[u(a), u(b), pair(a, b)]``. All inputs are standardised with statistics fixed at training
time (buffers, saved with the weights). With a ``crop_encoder`` (a :class:`CropEncoder`, the RGB
ablation) each object's features get its RGB embedding appended, and a relational binary head
reads both objects' embeddings after the pair features (a head that reads pair features alone
could not see the crops). The heads score every atom of a grounded batch in one
pass per predicate, with no Python loop over scenes or atoms.

>>> import torch
>>> heads = PredicateHeads({"near": 2, "big": 1}, unary_dim=4, pair_dim=3, hidden=8)
>>> unary, pair = torch.randn(5, 4), torch.randn(3, 3)
>>> pred, args = torch.tensor([0, 1, 0]), torch.tensor([[0, 1], [2, -1], [3, 4]])
>>> heads(unary, pair, pred, args).shape
torch.Size([3])
"""

from __future__ import annotations

from collections.abc import Mapping

import torch
from torch import Tensor, nn

from neupro_gym.perception.crops import CropEncoder


class Standardise(nn.Module):
    """``(x - mean) / std`` with statistics set once by :meth:`fit` (saved as buffers)."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.register_buffer("mean", torch.zeros(dim))
        self.register_buffer("std", torch.ones(dim))

    def fit(self, x: Tensor) -> None:
        if len(x):
            self.mean.copy_(x.mean(0))
            self.std.copy_(x.std(0, unbiased=False).clamp(min=1e-3))

    def forward(self, x: Tensor) -> Tensor:
        return (x - self.mean) / self.std


def mlp(inputs: int, hidden: int, layers: int = 2) -> nn.Sequential:
    """``layers`` hidden layers of width ``hidden`` with SiLU, then one logit."""
    parts: list[nn.Module] = []
    width = inputs
    for _ in range(layers):
        parts += [nn.Linear(width, hidden), nn.SiLU()]
        width = hidden
    parts.append(nn.Linear(width, 1))
    return nn.Sequential(*parts)


class PredicateHeads(nn.Module):
    """Logits of perceived atoms from object and pair features.

    ``predicates``: name -> arity (1 or 2), in the program's order (``atom_pred`` indexes it).
    ``forward(unary, pair, atom_pred, atom_args)``: ``unary`` (objects, unary_dim) for every
    object of the batch, ``pair`` (atoms, pair_dim) one row per atom (ignored for unary
    predicates), ``atom_args`` (atoms, 2) indices into ``unary`` (``-1`` pads unary atoms), and
    with a ``crop_encoder`` ``crops`` (objects, cameras, 3, S, S) uint8, rows as ``unary``.
    Returns one logit per atom.
    """

    def __init__(
        self,
        predicates: Mapping[str, int],
        unary_dim: int,
        pair_dim: int,
        hidden: int = 64,
        layers: int = 2,
        relational: bool = True,
        crop_encoder: CropEncoder | None = None,
    ) -> None:
        super().__init__()
        self.relational = relational
        self.crop_encoder = crop_encoder
        embed = crop_encoder.dim if crop_encoder is not None else 0
        bad = {p: k for p, k in predicates.items() if k not in (1, 2)}
        if bad:
            raise ValueError(f"perceived predicates must be unary or binary; got {bad}")
        self.predicates = dict(predicates)
        self.unary_norm = Standardise(unary_dim)
        self.pair_norm = Standardise(pair_dim)
        self.heads = nn.ModuleDict(
            {
                p: mlp(
                    unary_dim + embed
                    if k == 1
                    else pair_dim + 2 * (embed if relational else unary_dim + embed),
                    hidden,
                    layers,
                )
                for p, k in self.predicates.items()
            }
        )

    def forward(
        self,
        unary: Tensor,
        pair: Tensor,
        atom_pred: Tensor,
        atom_args: Tensor,
        crops: Tensor | None = None,
    ) -> Tensor:
        u = self.unary_norm(unary)
        embedding = None
        if self.crop_encoder is not None:
            if crops is None or len(crops) != len(unary):
                raise ValueError("these heads read RGB crops: one per object, rows as unary")
            embedding = self.crop_encoder(crops)
            u = torch.cat([u, embedding], 1)
        out = unary.new_zeros(len(atom_pred))
        for i, (name, arity) in enumerate(self.predicates.items()):
            rows = (atom_pred == i).nonzero().squeeze(1)
            if not len(rows):
                continue
            args = atom_args.index_select(0, rows)
            if arity == 1:
                x = u.index_select(0, args[:, 0])
            elif self.relational:
                x = self.pair_norm(pair.index_select(0, rows))
                if embedding is not None:  # [e(a), e(b)] per row
                    ends = embedding.index_select(0, args.reshape(-1)).reshape(len(rows), -1)
                    x = torch.cat([x, ends], 1)
            else:
                p = self.pair_norm(pair.index_select(0, rows))
                x = torch.cat([u.index_select(0, args[:, 0]), u.index_select(0, args[:, 1]), p], 1)
            out = out.index_copy(0, rows, self.heads[name](x).squeeze(1))
        return out

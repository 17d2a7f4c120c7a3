"""First layers on compact inputs: only the features a batch uses.

Most features of a lossless Overcooked encoding are 0 in every state of a layout (a chef never
stands on a counter, a pot never moves): coordination_ring uses about 170 of its 650.  A first
layer that multiplies only the weight columns of the features in use gives the outputs and the
parameter gradients of the full product (the left-out inputs are 0), up to the order of float
sums, at ``kept / all`` of its cost.  The zoo's PPO trainer and the continual learners both use it.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F


def nonzero_columns(x: np.ndarray) -> np.ndarray:
    """The indices of the columns of ``x`` ``[n, D]`` that are non-zero in at least one row (NaN
    counts as non-zero; numpy's ``any`` along this axis is about 4x torch's reductions here)."""
    return np.flatnonzero(x.any(0))


def compact(x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
    """``x`` without the last-axis features that are zero in every row: ``(x[..., cols], cols)``,
    or ``(x, None)`` when more than three quarters of them are in use (too few zeros to be worth a
    gather).  Most of a lossless Overcooked encoding is such features (a chef never stands on a
    counter, a pot never moves): a first layer on the compact input (:func:`sparse_linear`) costs
    ``kept / all`` of the full one.  Rows of a compact batch are compact inputs with the same
    ``cols``, so a batch is compacted once for all its minibatches."""
    if x.numel() == 0 or x.shape[-1] < 32:
        return x, None
    cols = torch.from_numpy(nonzero_columns(x.detach().reshape(-1, x.shape[-1]).numpy()))
    if cols.numel() > 0.75 * x.shape[-1]:
        return x, None
    return x.index_select(-1, cols), cols


def sparse_linear(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None,
                  cols: torch.Tensor | None = None) -> torch.Tensor:
    """``F.linear(full, weight, bias)`` for inputs given as their features ``cols`` only,
    ``x = full[..., cols]``, the others being zero (see :func:`compact`; None: ``x`` is the full
    input).  Outputs and gradients are those of the full product, up to the order of float sums."""
    if cols is None:
        return F.linear(x, weight, bias)
    return F.linear(x, weight.index_select(-1, cols), bias)


def sequential(layers: torch.nn.Sequential, x: torch.Tensor, cols: torch.Tensor | None = None) -> torch.Tensor:
    """``layers(full)`` for a stack whose first module is a ``Linear``, given the compact ``x``
    (its first layer through :func:`sparse_linear`; None: ``x`` is the full input)."""
    if cols is None:
        return layers(x)
    first, *rest = layers
    h = sparse_linear(x, first.weight, first.bias, cols)
    for layer in rest:
        h = layer(h)
    return h

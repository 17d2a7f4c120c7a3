"""Continual-coordination metrics as pure functions of a saved P matrix (the paper's App. D.1, FACTS 4).

``P`` is a float array of shape ``[N, T]``: row ``i`` is teammate ``i + 1`` of the stream, column ``t``
the checkpoint after training on task ``t + 1`` (the paper's Fig. 12), NaN where a cell is missing.
Normally ``T == N``; a multi-task run (Oracle) may have a single checkpoint (``T == 1``), for which only
the average is defined.  In 1-based notation, with ``N`` teammates:

- average ``1/N sum_i P_i(N)`` (the last column),
- forgetting ``1/(N-1) sum_{i<N} (P_i(N) - P_i(i))`` (negative = forgot),
- forward transfer ``1/(N-1) sum_{i>=2} P_i(i-1)`` (play with a teammate before training on it),
- plasticity ``1/N sum_i P_i(i)`` (the diagonal: each teammate right after its own turn; not one of the
  paper's metrics, but a learner that does not learn a teammate has nothing to keep or forget).

A metric whose cells include a NaN, or that is undefined for the shape (``N == 1``, ``T != N``), is
NaN from the functions and ``None`` from :func:`all_metrics`.
"""

from __future__ import annotations

import math
from typing import Optional, Sequence

import numpy as np
from scipy.stats import ranksums

__all__ = ["as_matrix", "average", "forgetting", "forward_transfer", "plasticity", "max_forgetting_per_teammate",
           "all_metrics", "wilcoxon_test", "wilcoxon_mark"]


def as_matrix(P) -> np.ndarray:
    """``P`` as a 2-D float array (``None`` becomes NaN); ValueError unless it is ``[N, T]`` with N, T >= 1."""
    if isinstance(P, (list, tuple)):  # JSON rows: null -> NaN
        P = [[np.nan if v is None else v for v in row] if isinstance(row, (list, tuple)) else row for row in P]
    arr = np.array(P, dtype=float)
    if arr.ndim != 2 or arr.shape[0] < 1 or arr.shape[1] < 1:
        raise ValueError(f"P must be a non-empty 2-D matrix, got shape {arr.shape}")
    return arr


def _square(P) -> Optional[np.ndarray]:
    arr = as_matrix(P)
    return arr if arr.shape[0] == arr.shape[1] and arr.shape[0] >= 2 else None


def average(P) -> float:
    """Average coordination performance after the whole stream: ``1/N sum_i P_i(N)`` (last column)."""
    return float(np.mean(as_matrix(P)[:, -1]))


def forgetting(P) -> float:
    """``1/(N-1) sum_{i<N} (P_i(N) - P_i(i))``: how much the final agent lost with each earlier teammate
    against right after training on it (negative = forgot).  NaN unless ``P`` is square with N >= 2."""
    arr = _square(P)
    if arr is None:
        return math.nan
    n = arr.shape[0]
    return float(np.mean(arr[: n - 1, n - 1] - np.diag(arr)[: n - 1]))


def forward_transfer(P) -> float:
    """``1/(N-1) sum_{i>=2} P_i(i-1)``: performance with each teammate before training on it (the
    sub-diagonal, row ``i`` column ``i - 1`` 1-based).  NaN unless ``P`` is square with N >= 2."""
    arr = _square(P)
    if arr is None:
        return math.nan
    return float(np.mean(np.diagonal(arr, offset=-1)))


def plasticity(P) -> float:
    """``1/N sum_i P_i(i)``: each teammate's score at the checkpoint right after training on it (the
    diagonal), i.e. how well the learner learned the teammate in its own turn.  NaN unless ``P`` is
    square (a one-teammate stream's single cell counts), or where a diagonal cell is NaN."""
    arr = as_matrix(P)
    if arr.shape[0] != arr.shape[1]:
        return math.nan
    return float(np.mean(np.diag(arr)))


def max_forgetting_per_teammate(P) -> np.ndarray:
    """Per teammate ``i``: ``max_{t>=i} P_i(t) - P_i(N)``, the highest test score from the checkpoint
    after training on it onwards minus the final one (the paper's Fig. 4b; >= 0, 0 for the last
    teammate).  NaN for a row with a missing cell in ``t >= i``; all NaN unless ``P`` is square."""
    arr = as_matrix(P)
    n = arr.shape[0]
    if arr.shape[1] != n:
        return np.full(n, np.nan)
    out = np.empty(n)
    for i in range(n):
        tail = arr[i, i:]
        out[i] = tail.max() - tail[-1] if np.isfinite(tail).all() else np.nan
    return out


def all_metrics(P) -> dict[str, Optional[float]]:
    """``{"average", "forgetting", "forward_transfer"}``; ``None`` where undefined or a needed cell is NaN."""
    values = {"average": average(P), "forgetting": forgetting(P), "forward_transfer": forward_transfer(P)}
    return {k: (v if math.isfinite(v) else None) for k, v in values.items()}


def wilcoxon_test(values: Sequence[float], reference: Sequence[float], higher_is_better: bool = True,
                  level: float = 0.05) -> tuple[str, float]:
    """Wilcoxon rank-sum test (``scipy.stats.ranksums``, two-sided) of ``values`` against ``reference``:
    ``("+", p)`` when ``values`` are significantly better (``p < level``), ``("-", p)`` significantly
    worse, ``("~", p)`` otherwise.  Non-finite values are ignored; with an empty side the test is not
    possible and the answer is ``("~", nan)``.  The reference algorithm itself gets no mark: the
    report leaves its cell unmarked rather than testing it against itself (which would give ``"~"``).
    With 3 vs 3 seeds only complete separation is significant (p = 0.0495); 5 vs 5 reach p = 0.009."""
    a = np.asarray([v for v in values if v is not None and math.isfinite(v)], dtype=float)
    b = np.asarray([v for v in reference if v is not None and math.isfinite(v)], dtype=float)
    if a.size == 0 or b.size == 0:
        return "~", math.nan
    stat, p = ranksums(a, b)
    if not (math.isfinite(p) and p < level):
        return "~", float(p)
    better = stat > 0 if higher_is_better else stat < 0
    return ("+" if better else "-"), float(p)


def wilcoxon_mark(values: Sequence[float], reference: Sequence[float], higher_is_better: bool = True,
                  level: float = 0.05) -> str:
    """The mark of :func:`wilcoxon_test`: ``"+"`` better than the reference (Concord), ``"-"`` worse,
    ``"~"`` no significant difference at ``level``.  All three metrics are higher-is-better
    (forgetting is negative when the agent forgets)."""
    return wilcoxon_test(values, reference, higher_is_better, level)[0]

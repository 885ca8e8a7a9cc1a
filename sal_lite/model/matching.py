"""Bipartite matching of queries to (pseudo-)label instances (paper App. A.2).

As in DETR / Mask2Former / MaskPLS, predictions and targets are matched one-to-one by the
Hungarian algorithm (``scipy.optimize.linear_sum_assignment``) on a cost matrix. SAL uses
the *class-agnostic* costs only — objectness + mask BCE + Dice, **not** the token
("Empirically, we obtain better results if this matching only relies on the class-agnostic
segmentation and does not incorporate the image token prediction", App. A.2). The cost
weights are the loss weights of Table A.1 (obj 2, mask BCE 5, Dice 5).
"""
from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from scipy.optimize import linear_sum_assignment


def pairwise_bce(logits: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
    """Mean binary cross-entropy of every prediction row against every target row.

    logits: (Q, P) mask logits at P sampled points; targets: (T, P) in {0, 1}.
    Returns (Q, T): ``mean_p BCE(logits[q, p], targets[t, p])``, using
    ``BCE(x, y) = softplus(x) - x·y``.
    """
    P = max(logits.shape[1], 1)
    pos = F.softplus(logits).sum(1, keepdim=True)                          # (Q, 1)
    return (pos - logits @ targets.T) / P


def pairwise_dice(logits: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
    """Dice cost (Q, T): ``1 - (2 Σ p·y + 1) / (Σ p + Σ y + 1)`` with p = sigmoid(logits)."""
    p = logits.sigmoid()
    num = 2 * p @ targets.T + 1
    den = p.sum(1)[:, None] + targets.sum(1)[None, :] + 1
    return 1 - num / den


def matched_bce_dice(logits: torch.Tensor, targets: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Mean over the M matched pairs of :func:`pairwise_bce` and :func:`pairwise_dice` of row m
    of ``logits`` (M, P) against row m of ``targets`` (M, P) — the diagonals of the pairwise
    matrices, computed pair by pair (O(M·P), not O(M²·P))."""
    P = max(logits.shape[1], 1)
    bce = (F.softplus(logits).sum(1) - (logits * targets).sum(1)) / P
    p = logits.sigmoid()
    dice = 1 - (2 * (p * targets).sum(1) + 1) / (p.sum(1) + targets.sum(1) + 1)
    return bce.mean(), dice.mean()


def matching_cost(obj_logits: torch.Tensor, mask_logits: torch.Tensor, targets: torch.Tensor,
                  weights: tuple[float, float, float]) -> torch.Tensor:
    """Class-agnostic cost (Q, T) = w_obj · BCE(obj, 1) + w_bce · mask BCE + w_dice · Dice.

    obj_logits: (Q,); mask_logits: (Q, P); targets: (T, P); weights (w_obj, w_bce, w_dice).
    """
    c_obj = F.softplus(-obj_logits)[:, None]                               # BCE against "object"
    return (weights[0] * c_obj + weights[1] * pairwise_bce(mask_logits, targets)
            + weights[2] * pairwise_dice(mask_logits, targets))


def hungarian(cost: torch.Tensor | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Minimum-cost one-to-one assignment of rows (queries) to columns (targets).

    cost: (Q, T). Returns (rows, cols) int64 arrays of length min(Q, T), sorted by row.
    """
    c = cost.detach().cpu().double().numpy() if isinstance(cost, torch.Tensor) else np.asarray(cost, float)
    if not np.isfinite(c).all():
        raise ValueError(f"matching cost of shape {c.shape} contains non-finite values")
    rows, cols = linear_sum_assignment(c)
    return rows.astype(np.int64), cols.astype(np.int64)

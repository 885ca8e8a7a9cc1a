"""How well class-agnostic segments cover GT objects: a diagnostic beside PQ.

PQ counts a GT object as found only when one segment overlaps it with IoU > 0.5. When it is
not found, was the object split into pieces (over-segmentation) or merged with its
surroundings (under-segmentation)? For every GT thing instance of the chosen classes (at
least ``min_points`` points, optionally inside a mask such as the camera frustum):

* ``best_iou``: IoU of the segment holding most of its points (0 if those are unlabelled);
* ``best_precision``: share of that segment's points that belong to the object (low = merged);
* ``pieces``: segments holding at least ``piece_share`` of the object's points (> 1 = split).
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from .oracle import gt_learning


def object_coverage(pred_inst: np.ndarray, gt_labels, classes: Sequence[int] = (1,), mask: np.ndarray | None = None,
                    min_points: int = 50, piece_share: float = 0.1, source: str = "scan") -> np.ndarray:
    """One row per GT object: (points, best_iou, best_precision, pieces), float64 (M, 4).

    pred_inst: (N,) int segment ids (0 = none); gt_labels: (N,) uint32 SemanticKITTI labels or a
    (sem learning ids, inst) pair; classes: learning ids of the objects (default 1 = car)."""
    sem, inst = gt_learning(gt_labels, source)
    pred = np.asarray(pred_inst)
    if len(pred) != len(sem):
        raise ValueError(f"{source}: {len(pred)} predicted ids for {len(sem)} GT points")
    keep = np.ones(len(sem), bool) if mask is None else np.asarray(mask, bool)
    pred, sem, inst = pred[keep], sem[keep], inst[keep]
    sizes = np.bincount(pred[pred > 0]) if (pred > 0).any() else np.zeros(1, np.int64)
    rows = []
    for c in classes:
        for g in np.unique(inst[sem == c]):
            m = (sem == c) & (inst == g)
            n = int(m.sum())
            if n < min_points:
                continue
            ids, cnt = np.unique(pred[m], return_counts=True)
            lab = ids > 0
            pieces = int((cnt[lab] >= piece_share * n).sum())
            if not lab.any():
                rows.append((n, 0.0, 0.0, 0))
                continue
            j = np.argmax(np.where(lab, cnt, -1))
            inter, seg = cnt[j], sizes[ids[j]]
            rows.append((n, inter / (n + seg - inter), inter / seg, pieces))
    return np.asarray(rows, np.float64).reshape(-1, 4)


def coverage_summary(rows: np.ndarray) -> dict[str, float]:
    """Means of :func:`object_coverage` rows: objects, mean best IoU, share with IoU > 0.5,
    mean precision of the best segment, mean pieces."""
    if len(rows) == 0:
        return {"objects": 0, "best_iou": float("nan"), "found": float("nan"),
                "best_precision": float("nan"), "pieces": float("nan")}
    return {"objects": int(len(rows)), "best_iou": float(rows[:, 1].mean()), "found": float((rows[:, 1] > 0.5).mean()),
            "best_precision": float(rows[:, 2].mean()), "pieces": float(rows[:, 3].mean())}


def coverage_table(rows: dict[str, dict], title: str = "objects") -> str:
    """Text table of named :func:`coverage_summary` dicts."""
    out = [f"{title:32s}{'objects':>8s}{'IoU>0.5':>9s}{'best IoU':>9s}{'precision':>10s}{'pieces':>8s}"]
    for name, s in rows.items():
        out.append(f"{name:32s}{s['objects']:8d}{s['found']:9.2f}{s['best_iou']:9.2f}"
                   f"{s['best_precision']:10.2f}{s['pieces']:8.2f}")
    return "\n".join(out)

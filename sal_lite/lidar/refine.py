"""Refinement of lidar masks with the DBSCAN pool: ``replace`` and ``filter`` (paper §3.2,
App. A.1, Alg. 1 L11, Table 4 rows "SAM+DBS (filter / replace)").

``replace``: each lidar mask is replaced by its best-IoU cluster of the DBSCAN ensemble
pool when that IoU exceeds the *DBSCAN IoU overlap threshold* (0.5, Table A.1), else kept
— the set keeps its cardinality and its tokens. ``filter``: masks without such a cluster
are dropped, the others are kept *unchanged* (our reading of App. A.1: "we filter the pool
of SAM-generated segments, only retaining those that have a sufficient overlap").
The paper's third alternative, eroding the image masks before unprojection, lives in the
image domain (``sal_lite.masks.erode_masks``) and is switched on by the engine's
``erode_px``.

IoU between M lidar masks and C pool clusters is one sparse product of incidence
matrices (:func:`sal_lite.lidar.unproject.pairwise_iou`). Conflicts, resolved as follows:

* identical clusters (the same point set found at several radii) are de-duplicated first;
* two masks picking the same cluster: the higher IoU takes it (ties: lower index), the other
  is kept as it was. With a threshold >= 0.5 this cannot happen for *disjoint* masks
  (IoU > 0.5 with cluster c needs more than half of c; two disjoint masks cannot both have
  that), so it only arises for overlapping input;
* replaced clusters may overlap each other (DBSCAN clusters of different radii are nested)
  and kept masks: a point claimed by several masks goes to a replaced cluster before a kept
  original (the cluster is geometrically coherent: this is how bleeding points are taken
  back from background masks), then to the smaller mask. ``replace`` returns disjoint masks;
  a kept mask swallowed entirely by clusters disappears (counted in the statistics).
"""
from __future__ import annotations

import numpy as np

from .unproject import LidarMasks, ids_to_masks, pairwise_iou, to_instance

MODES = ("replace", "filter", "none")


def unique_clusters(pool: LidarMasks) -> LidarMasks:
    """Drop exact duplicates (same point set) from the pool, keeping the first occurrence."""
    seen: set[bytes] = set()
    out = []
    for c in pool:
        key = np.asarray(c, np.int64).tobytes()
        if key not in seen:
            seen.add(key)
            out.append(np.asarray(c, np.int64))
    return out


def best_match(masks: LidarMasks, pool: LidarMasks, n_points: int) -> tuple[np.ndarray, np.ndarray]:
    """Best-IoU pool cluster of every mask: (best (M,) int64, -1 if no overlap; iou (M,) float64).

    Ties go to the lower cluster index.
    """
    best = np.full(len(masks), -1, np.int64)
    iou = np.zeros(len(masks))
    if not len(masks) or not len(pool):
        return best, iou
    m = pairwise_iou(masks, pool, n_points)                      # (M, C) sparse
    order = np.lexsort((m.col, -m.data, m.row))                  # per row: best IoU, then low col
    row, first = np.unique(m.row[order], return_index=True)
    best[row], iou[row] = m.col[order][first], m.data[order][first]
    return best, iou


def _claim(best: np.ndarray, iou: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """(M,) bool: masks that get their cluster; one winner per cluster (highest IoU, then index)."""
    win = np.zeros(len(best), bool)
    cand = np.flatnonzero(ok)
    order = cand[np.lexsort((cand, -iou[cand]))]
    taken: set[int] = set()
    for i in order:
        if best[i] not in taken:
            taken.add(int(best[i]))
            win[i] = True
    return win


def replace(masks: LidarMasks, pool: LidarMasks, n_points: int, iou_threshold: float = 0.5
            ) -> tuple[LidarMasks, np.ndarray, np.ndarray]:
    """Paper "DBSCAN replace". Returns (refined masks, kept (K,) int64 index into ``masks`` of
    each refined mask, replaced (K,) bool). Refined masks are disjoint (see module docstring).
    """
    pool = unique_clusters(pool)
    best, iou = best_match(masks, pool, n_points)
    win = _claim(best, iou, (best >= 0) & (iou > iou_threshold))
    cand = [pool[best[i]] if win[i] else np.asarray(masks[i], np.int64) for i in range(len(masks))]
    sizes = np.array([len(c) for c in cand], np.float64)
    priority = sizes + np.where(win, 0.0, n_points + 1.0)       # clusters first, then smaller
    inst, kept = to_instance(cand, n_points, priority)
    return ids_to_masks(inst, len(kept)), kept, win[kept]


def filter_masks(masks: LidarMasks, pool: LidarMasks, n_points: int, iou_threshold: float = 0.5
                 ) -> tuple[LidarMasks, np.ndarray]:
    """Paper "DBSCAN filter": keep (unchanged) only masks whose best cluster IoU > threshold.

    Returns (kept masks, kept (K,) int64 index into ``masks``).
    """
    best, iou = best_match(masks, unique_clusters(pool), n_points)
    kept = np.flatnonzero((best >= 0) & (iou > iou_threshold)).astype(np.int64)
    return [np.asarray(masks[i], np.int64) for i in kept], kept


def refine(masks: LidarMasks, pool: LidarMasks, n_points: int, mode: str = "replace",
           iou_threshold: float = 0.5) -> tuple[LidarMasks, np.ndarray, int]:
    """Dispatch on ``mode`` ("replace" | "filter" | "none") -> (masks, kept index, n replaced)."""
    if mode not in MODES:
        raise ValueError(f"refine mode must be one of {MODES}, got {mode!r}")
    if mode == "none":
        return list(masks), np.arange(len(masks), dtype=np.int64), 0
    if mode == "filter":
        out, kept = filter_masks(masks, pool, n_points, iou_threshold)
        return out, kept, 0
    out, kept, replaced = replace(masks, pool, n_points, iou_threshold)
    return out, kept, int(replaced.sum())

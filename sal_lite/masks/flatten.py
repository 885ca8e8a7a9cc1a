"""Mask flattening: ``NMS`` of paper Alg. 1 L7 (§3.2 "Mask generation", App. A.1).

SAM returns an *overlapping* hierarchy (sub-parts, parts, wholes). SAL flattens it
"by non-maxima suppression (NMS) with a minimal overlap threshold to ensure mutually
exclusive masks", sorting masks "based on the mask area (rather than score, usually
done in NMS) -- this criterion favors objects over their parts and subparts"
(App. A.1); NMS IoU threshold 0.01 (Table A.1).

What :func:`flatten_masks` does, exactly:

1. **Order** the masks: by ``area`` descending (paper) or by ``predicted_iou``
   descending (``sort_by="score"``, the usual NMS and SAM's own box-NMS score).
   Ties keep the input order (stable sort).
2. **Suppress** greedily: walk the order, keep a mask unless its IoU with an
   already-kept mask is ``> iou_threshold``. The IoU of all pairs is computed at
   once (:func:`pairwise_iou`, a sparse mask-by-pixel product).
3. **Make disjoint.** IoU ≤ 0.01 does *not* imply disjoint: a 100 px part lying
   inside a 20 000 px whole has IoU 0.005 and survives step 2. The paper asks for
   mutually exclusive masks (§3.2, "non-overlapping binary masks"), so each pixel
   still claimed by two kept masks goes to the one earlier in the order (the
   larger one for ``area``, i.e. the object wins over its part, as App. A.1
   intends); later masks lose those pixels, get area and bbox recomputed, and are
   dropped when fewer than ``min_area`` pixels remain (default 100, SAM's
   ``min_mask_region_area`` in Table A.1). Dropped masks do not un-suppress others.

The output is pixel-disjoint by construction; each record keeps its keys plus
``source`` (index in the input list) and ``area_before`` (area before step 3).
"""
from __future__ import annotations

from typing import Sequence

import numpy as np
import scipy.sparse as sp

from .records import validate_masks, with_segmentation

SORT_KEYS = ("area", "score")


def _pixel_indices(rec: dict) -> np.ndarray:
    """Flat pixel indices of a record's mask, scanning only inside its bbox when it is right."""
    seg = rec["segmentation"]
    x, y, w, h = (int(v) for v in rec["bbox"])
    if w > 0 and h > 0 and 0 <= x and 0 <= y and x + w <= seg.shape[1] and y + h <= seg.shape[0]:
        rows, cols = np.nonzero(seg[y:y + h, x:x + w])
        if rows.size == rec["area"]:  # bbox and area agree with the mask: the crop holds it all
            return (rows + y) * seg.shape[1] + (cols + x)
    return np.flatnonzero(seg)


def _as_sparse(masks: Sequence[dict]) -> sp.csr_matrix:
    """(M, H*W) int32 CSR matrix: row i has a 1 at every pixel of mask i."""
    flat = [_pixel_indices(m) for m in masks]
    indptr = np.concatenate([[0], np.cumsum([f.size for f in flat])])
    cols = np.concatenate(flat) if flat else np.zeros(0, dtype=np.int64)
    n_pix = masks[0]["segmentation"].size if masks else 0
    return sp.csr_matrix((np.ones(cols.size, np.int32), cols, indptr), shape=(len(masks), n_pix))


def _intersections(masks: Sequence[dict]) -> tuple[np.ndarray, np.ndarray]:
    """(M, M) pixel counts of every pair's intersection (the sparse product ``A @ A.T`` of the
    (M, pixels) indicator matrix) and (M,) areas."""
    validate_masks(masks)
    a = _as_sparse(masks)
    inter = (a @ a.T).toarray().astype(np.float64)
    return inter, np.diag(inter).copy()


def nested_pairs(masks: Sequence[dict], inside: float = 0.9) -> np.ndarray:
    """(P, 2) int64 (child, parent) index pairs: the parent is the *smallest* larger mask that
    holds at least ``inside`` of the child's pixels (a part and the whole it lies in)."""
    if len(masks) < 2:
        validate_masks(masks)
        return np.zeros((0, 2), np.int64)
    inter, area = _intersections(masks)
    holds = (inter >= inside * area[:, None]) & (area[None, :] > area[:, None])   # [child, parent]
    out = []
    for c in np.nonzero(holds.any(1))[0]:
        cand = np.nonzero(holds[c])[0]
        out.append((int(c), int(cand[np.argmin(area[cand])])))
    return np.array(out, np.int64).reshape(-1, 2)


def pairwise_iou(masks: Sequence[dict]) -> np.ndarray:
    """(M, M) float64 IoU of every pair of masks, all at once.

    Intersections are the sparse product ``A @ A.T`` of the (M, pixels) indicator
    matrix, so the cost grows with the overlap actually present, not with M² · H·W.
    """
    inter, area = _intersections(masks)
    union = area[:, None] + area[None, :] - inter
    return np.divide(inter, union, out=np.zeros_like(inter), where=union > 0)


def sort_order(masks: Sequence[dict], sort_by: str = "area") -> np.ndarray:
    """Indices of ``masks`` in suppression priority order (stable, descending key)."""
    if sort_by not in SORT_KEYS:
        raise ValueError(f"sort_by: expected one of {SORT_KEYS}, got {sort_by!r}")
    key = "area" if sort_by == "area" else "predicted_iou"
    values = np.array([float(m[key]) for m in masks], dtype=np.float64)
    return np.argsort(-values, kind="stable")


def nms_indices(masks: Sequence[dict], sort_by: str = "area", iou_threshold: float = 0.01) -> list[int]:
    """Greedy NMS on the precomputed all-pairs IoU; indices of kept masks in priority order."""
    if not 0.0 <= iou_threshold <= 1.0:
        raise ValueError(f"iou_threshold: expected a value in [0, 1], got {iou_threshold}")
    if len(masks) == 0:
        return []
    iou = pairwise_iou(masks)
    suppressed = np.zeros(len(masks), dtype=bool)
    keep = []
    for i in sort_order(masks, sort_by):
        if not suppressed[i]:
            keep.append(int(i))
            suppressed |= iou[i] > iou_threshold
    return keep


def nms_indices_loop(masks: Sequence[dict], sort_by: str = "area", iou_threshold: float = 0.01) -> list[int]:
    """Reference NMS: a plain loop computing one dense pair IoU at a time (for tests/benchmarks)."""
    keep: list[int] = []
    for i in sort_order(masks, sort_by):
        a = masks[i]["segmentation"]
        for j in keep:
            b = masks[j]["segmentation"]
            union = np.logical_or(a, b).sum()
            if union and np.logical_and(a, b).sum() / union > iou_threshold:
                break
        else:
            keep.append(int(i))
    return keep


def make_disjoint(masks: Sequence[dict], keep: Sequence[int], min_area: int = 100) -> list[dict]:
    """Step 3: give every pixel to the first kept mask covering it; drop masks < ``min_area`` px."""
    if not keep:
        return []
    claimed = np.zeros(masks[keep[0]]["segmentation"].shape, dtype=bool)
    out = []
    for i in keep:
        seg = masks[i]["segmentation"] & ~claimed
        if seg.sum() < max(min_area, 1):
            continue
        claimed |= seg
        out.append(with_segmentation(masks[i], seg, source=int(i), area_before=int(masks[i]["area"])))
    return out


def flatten_masks(masks: Sequence[dict], sort_by: str = "area", iou_threshold: float = 0.01,
                  min_area: int = 100) -> list[dict]:
    """Flatten overlapping mask records into pixel-disjoint ones (see the module docstring).

    ``masks``: list of mask records (:mod:`sal_lite.masks.records`), all (H, W).
    ``sort_by``: ``"area"`` (paper, App. A.1) or ``"score"`` (``predicted_iou``).
    ``iou_threshold``: suppress a mask whose IoU with a kept one is above this (Table A.1: 0.01).
    ``min_area``: drop a kept mask left with fewer pixels after making masks disjoint.
    Returns the kept records in priority order; no pixel is in two of them.
    """
    validate_masks(masks)
    keep = nms_indices(masks, sort_by, iou_threshold)
    return make_disjoint(masks, keep, min_area)


def max_overlap(masks: Sequence[dict]) -> int:
    """Largest number of masks covering one pixel (1 = pixel-disjoint; 0 = no masks)."""
    if len(masks) == 0:
        return 0
    count = np.zeros(masks[0]["segmentation"].shape, dtype=np.int32)
    for m in masks:
        count += m["segmentation"]
    return int(count.max())

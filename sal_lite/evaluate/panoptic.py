"""Lidar panoptic quality, with the definitions of the SemanticKITTI panoptic evaluator.

Pipeline stage: evaluation (paper §4.1 "Metrics"; docs/design.md §4). Definitions follow
the panoptic-quality paper (Kirillov et al., "Panoptic Segmentation", CVPR 2019) as
implemented by the SemanticKITTI panoptic evaluator (semantic-kitti-api
``evaluate_panoptic.py``, Behley et al.); this is an independent implementation of
the same definitions:

* points whose **GT** class is ignored (class 0, unlabelled) are removed from both sides;
* a *segment* is the set of points sharing a (class, instance id) pair, on each side
  separately; this holds for stuff too (SemanticKITTI stuff has instance id 0, so each
  stuff class is one segment per scan), and for thing points with instance id 0;
* per class, a predicted and a GT segment match iff IoU > 0.5 (strict); such matches
  are unique, so no assignment problem arises. Each match is a TP whatever its size;
  unmatched predicted (FP) and GT (FN) segments count only with >= ``min_points``
  points (the SemanticKITTI CLI uses 50);
* SQ = sum IoU / TP, RQ = TP / (TP + FP/2 + FN/2), PQ = SQ * RQ; a class with no TP,
  FP, FN scores 0; semantic IoU from the point confusion matrix; means over the
  non-ignored classes; counts accumulate over all scans before the ratios are taken.

Speed: one pass of ``np.unique`` per side and one over the (pred, GT) pairs, so a
scan costs O(N log N) whatever the number of segments (``python -m sal_lite bench
evaluate`` measures it against a segment-by-segment double loop).
"""
from __future__ import annotations

from typing import Iterable

import numpy as np

from ..data.labels import CLASS_NAMES, STUFF_IDS, THING_IDS
from .table import PanopticResult

#: instance ids are packed with the class into one int64 key: ``inst << 16 | class``
_MAX_INST = 1 << 40


def _check_ids(name: str, a: np.ndarray, n: int, hi: int, scan: str) -> np.ndarray:
    a = np.asarray(a)
    if a.ndim != 1:
        raise ValueError(f"scan {scan!r}: {name} must be (N,), got shape {a.shape}")
    if a.dtype.kind not in "iu" and not (a.dtype.kind == "b" and name == "mask"):
        raise ValueError(f"scan {scan!r}: {name} must be integer ids, got dtype {a.dtype}")
    if len(a) != n:
        raise ValueError(f"scan {scan!r}: {name} has {len(a)} points, expected {n} "
                         f"(as many as gt_sem)")
    if a.size and a.dtype.kind != "b" and (a.min() < 0 or a.max() >= hi):
        raise ValueError(f"scan {scan!r}: {name} must lie in [0, {hi}), "
                         f"got [{a.min()}, {a.max()}]")
    return a


def segments(sem: np.ndarray, inst: np.ndarray, valid: np.ndarray):
    """Segments of one side: the distinct (class, instance) pairs among ``valid`` points.

    sem, inst: (N,) int64; valid: (N,) bool (points of an evaluated class).
    Returns ``index`` (N,) int64 segment of each point (-1 where not valid),
    ``cls`` (S,) int64 class of each segment, ``area`` (S,) int64 points per segment.
    """
    key = (inst[valid] << 16) | sem[valid]
    uniq, inv, area = np.unique(key, return_inverse=True, return_counts=True)
    index = np.full(len(sem), -1, np.int64)
    index[valid] = inv.ravel()
    return index, uniq & 0xFFFF, area


def match_segments(p_index, p_area, g_index, g_area, same_class):
    """Intersections of predicted and GT segments of the same class, and their IoU.

    p_index, g_index: (N,) segment of each point (-1 = none); p_area (P,), g_area (G,);
    same_class: (N,) bool, predicted class == GT class.
    Returns ``(p, g, iou)``: (M,) int64, (M,) int64, (M,) float64 for every overlapping pair.
    """
    both = same_class & (p_index >= 0) & (g_index >= 0)
    n_g = max(len(g_area), 1)
    pairs, inter = np.unique(p_index[both] * n_g + g_index[both], return_counts=True)
    p, g = pairs // n_g, pairs % n_g
    iou = inter / (p_area[p] + g_area[g] - inter).astype(np.float64)
    return p, g, iou


class PanopticEvaluator:
    """Accumulates panoptic (TP/FP/FN/IoU) and semantic (confusion) counts over scans.

    n_classes: learning ids ``0 .. n_classes-1`` (SemanticKITTI: 20, 0 = unlabelled).
    ignore: classes removed by the GT (their points are dropped from both sides).
    min_points: unmatched segments with fewer points are neither FP nor FN (CLI: 50).
    things / stuff: the non-ignored classes split for PQ-things, PQ-stuff and PQ†
    (default: SemanticKITTI ``THING_IDS`` 1-8 / ``STUFF_IDS`` 9-19 when n_classes == 20).
    class_names: one name per non-ignored class, in id order (default: ``CLASS_NAMES``).
    """

    def __init__(self, n_classes: int = 20, ignore: Iterable[int] = (0,), min_points: int = 50,
                 things: Iterable[int] | None = None, stuff: Iterable[int] | None = None,
                 class_names: Iterable[str] | None = None) -> None:
        self.n_classes = int(n_classes)
        if not 1 <= self.n_classes <= 1 << 16:
            raise ValueError(f"n_classes must be in [1, 65536], got {n_classes}")
        self.ignore = tuple(sorted(int(c) for c in ignore))
        self.include = tuple(c for c in range(self.n_classes) if c not in self.ignore)
        if min_points < 0:
            raise ValueError(f"min_points must be >= 0, got {min_points}")
        self.min_points = int(min_points)
        self.things, self.stuff = self._split(things, stuff)
        names = tuple(CLASS_NAMES) if class_names is None and self.n_classes == 20 else class_names
        self.class_names = tuple(names) if names is not None else tuple(f"class {c}" for c in self.include)
        if len(self.class_names) != len(self.include):
            raise ValueError(f"class_names has {len(self.class_names)} names, "
                             f"expected {len(self.include)} (one per non-ignored class)")
        self.reset()

    def _split(self, things, stuff) -> tuple[tuple[int, ...], tuple[int, ...]]:
        if things is None and stuff is None and self.n_classes == 20:
            things, stuff = THING_IDS, STUFF_IDS
        things = tuple(int(c) for c in (things or ()))
        stuff = tuple(int(c) for c in stuff) if stuff is not None else \
            tuple(c for c in self.include if c not in things)
        if sorted(things + stuff) != list(self.include):
            raise ValueError(f"things {things} and stuff {stuff} must partition the "
                             f"non-ignored classes {self.include}")
        return things, stuff

    def reset(self) -> None:
        """Forget all accumulated scans."""
        n = self.n_classes
        self.confusion = np.zeros((n, n), np.int64)   # rows = predicted class, cols = GT class
        self.tp = np.zeros(n, np.int64)
        self.fp = np.zeros(n, np.int64)
        self.fn = np.zeros(n, np.int64)
        self.iou_sum = np.zeros(n, np.float64)
        self.n_scans = 0

    def add(self, pred_sem: np.ndarray, pred_inst: np.ndarray, gt_sem: np.ndarray,
            gt_inst: np.ndarray, mask: np.ndarray | None = None, scan: str = "scan") -> None:
        """Add one scan. All arrays (N,) integer, learning ids for the classes.

        pred_sem, gt_sem: class ids in ``[0, n_classes)``; pred_inst, gt_inst: instance
        ids >= 0 (any values, not necessarily contiguous). mask: (N,) bool, evaluate only
        these points (frustum evaluation) or None for all. ``scan`` names the scan in errors.
        """
        n = len(np.asarray(gt_sem))
        gs = _check_ids("gt_sem", gt_sem, n, self.n_classes, scan).astype(np.int64)
        ps = _check_ids("pred_sem", pred_sem, n, self.n_classes, scan).astype(np.int64)
        pi = _check_ids("pred_inst", pred_inst, n, _MAX_INST, scan).astype(np.int64)
        gi = _check_ids("gt_inst", gt_inst, n, _MAX_INST, scan).astype(np.int64)
        keep = ~np.isin(gs, self.ignore)
        if mask is not None:
            keep &= _check_ids("mask", np.asarray(mask), n, 2, scan).astype(bool)
        ps, pi, gs, gi = ps[keep], pi[keep], gs[keep], gi[keep]
        k = self.n_classes
        self.confusion += np.bincount(ps * k + gs, minlength=k * k).reshape(k, k)
        self._add_panoptic(ps, pi, gs, gi)
        self.n_scans += 1

    def _add_panoptic(self, ps, pi, gs, gi) -> None:
        k = self.n_classes
        p_index, p_cls, p_area = segments(ps, pi, ~np.isin(ps, self.ignore))
        g_index, g_cls, g_area = segments(gs, gi, np.ones(len(gs), bool))
        p, g, iou = match_segments(p_index, p_area, g_index, g_area, ps == gs)
        hit = iou > 0.5
        self.tp += np.bincount(p_cls[p[hit]], minlength=k)
        self.iou_sum += np.bincount(p_cls[p[hit]], weights=iou[hit], minlength=k)
        p_free = np.ones(len(p_area), bool)
        p_free[p[hit]] = False
        g_free = np.ones(len(g_area), bool)
        g_free[g[hit]] = False
        self.fp += np.bincount(p_cls[p_free & (p_area >= self.min_points)], minlength=k)
        self.fn += np.bincount(g_cls[g_free & (g_area >= self.min_points)], minlength=k)

    def result(self) -> PanopticResult:
        """Per-class and mean metrics of everything added so far (see :class:`PanopticResult`)."""
        eps = 1e-15   # a class with no segments anywhere scores 0 (as the reference evaluator)
        sq = self.iou_sum / np.maximum(self.tp, eps)
        rq = self.tp / np.maximum(self.tp + 0.5 * self.fp + 0.5 * self.fn, eps)
        conf = self.confusion.astype(np.float64)
        inter = np.diag(conf)
        union = conf.sum(0) + conf.sum(1) - inter
        inc = list(self.include)
        return PanopticResult(
            class_ids=self.include, class_names=self.class_names, things=self.things,
            stuff=self.stuff, class_pq=(sq * rq)[inc], class_sq=sq[inc], class_rq=rq[inc],
            class_iou=(inter / np.maximum(union, eps))[inc], tp=self.tp[inc].copy(),
            fp=self.fp[inc].copy(), fn=self.fn[inc].copy(),
            gt_points=self.confusion.sum(0)[inc], n_scans=self.n_scans, min_points=self.min_points)

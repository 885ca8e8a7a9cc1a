"""Evaluating class-agnostic segments: semantic oracle, stuff merging, frustum evaluation.

Pipeline stage: evaluation (paper §4.1, "Semantic Oracle (SO)" and "Stuff Merging
(SM)"; docs/design.md §4). Pseudo-labels and the class-agnostic model output instance ids
only. To score them with panoptic quality, the semantic oracle gives each predicted
mask the majority GT class of its points; stuff merging then makes all masks of one
stuff class a single segment, because SemanticKITTI annotates each stuff class as one
segment per scan. Frustum evaluation keeps only the points that project into a camera.

**Unlabelled predicted points** (instance id 0, e.g. pseudo-labels outside every
camera or points no mask covers) are predicted *void*: they get class 0, belong to no
predicted segment, and so a GT segment lying there is a false negative (if it has
>= ``min_points`` points) and its points count against that class's IoU.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from ..data.labels import STUFF_IDS, decode_labels, to_learning
from .panoptic import PanopticEvaluator
from .table import PanopticResult


def semantic_oracle(pred_inst: np.ndarray, gt_sem: np.ndarray, ignore: Sequence[int] = (0,),
                    n_classes: int = 20) -> np.ndarray:
    """Class of each predicted mask by majority vote of the GT classes of its points.

    pred_inst: (N,) int instance ids, 0 = unlabelled; gt_sem: (N,) int learning ids.
    Votes come from points whose GT class is not ignored (ignored points are removed by
    the evaluator anyway); ties go to the lowest class id. A mask with no such point,
    and every point with instance 0, gets class 0 ("no prediction").
    Returns (N,) int64 predicted learning ids.
    """
    pred_inst = np.asarray(pred_inst)
    gt_sem = np.asarray(gt_sem).astype(np.int64)
    if pred_inst.shape != gt_sem.shape or pred_inst.ndim != 1:
        raise ValueError(f"pred_inst {pred_inst.shape} and gt_sem {gt_sem.shape} must be equal (N,)")
    ids, inv = np.unique(pred_inst, return_inverse=True)
    inv = inv.ravel()
    voter = ~np.isin(gt_sem, ignore)
    votes = np.bincount(inv[voter] * n_classes + gt_sem[voter],
                        minlength=len(ids) * n_classes).reshape(len(ids), n_classes)  # (M, C)
    cls = np.argmax(votes, axis=1)
    cls[(votes.max(axis=1) == 0) | (ids == 0)] = 0
    return cls[inv]


def merge_stuff(pred_sem: np.ndarray, pred_inst: np.ndarray,
                stuff: Sequence[int] = STUFF_IDS) -> np.ndarray:
    """Make all predicted masks of each stuff class one segment.

    pred_sem: (N,) learning ids; pred_inst: (N,) instance ids. The points of stuff class
    c all get the smallest instance id among them, so ids stay unique per scan (no id
    is shared by two classes if none was before). Returns the new (N,) instance ids.
    """
    pred_sem = np.asarray(pred_sem)
    out = np.array(pred_inst, copy=True)
    if pred_sem.shape != out.shape:
        raise ValueError(f"pred_sem {pred_sem.shape} and pred_inst {out.shape} must have the same shape")
    for c in stuff:
        m = pred_sem == c
        if m.any():
            out[m] = out[m].min()
    return out


def prepare_class_agnostic(pred_inst: np.ndarray, gt_sem: np.ndarray, merge: bool = True,
                           ignore: Sequence[int] = (0,), n_classes: int = 20
                           ) -> tuple[np.ndarray, np.ndarray]:
    """Semantic oracle (+ stuff merging) of one scan: returns (pred_sem, pred_inst), (N,) each."""
    pred_sem = semantic_oracle(pred_inst, gt_sem, ignore, n_classes)
    inst = merge_stuff(pred_sem, pred_inst) if merge else np.asarray(pred_inst)
    return pred_sem, inst


def gt_learning(gt: np.ndarray | tuple[np.ndarray, np.ndarray], source: str) -> tuple[np.ndarray, np.ndarray]:
    """GT as (sem learning ids, inst), from raw SemanticKITTI uint32 labels or a (sem, inst) pair."""
    if isinstance(gt, tuple):
        return np.asarray(gt[0]), np.asarray(gt[1])
    sem, inst = decode_labels(gt)
    return to_learning(sem, source), inst.astype(np.int64)


def evaluate_class_agnostic(pred_inst_list: Sequence[np.ndarray], gt_labels_list: Sequence,
                            masks: Sequence[np.ndarray | None] | None = None,
                            merge_stuff: bool = True, min_points: int = 50,
                            names: Sequence[str] | None = None) -> PanopticResult:
    """Panoptic quality of class-agnostic segmentations under the semantic oracle.

    pred_inst_list: per scan (N_i,) int instance ids (0 = unlabelled, see module doc).
    gt_labels_list: per scan (N_i,) uint32 SemanticKITTI labels (original ids), or a
    ``(sem_learning, inst)`` pair. masks: per scan (N_i,) bool frustum mask or None.
    The frustum restriction comes first: the oracle votes, stuff merges and the
    evaluator counts only inside the mask, as if the scan held only those points.
    names: scan names for error messages (default ``scan 0``, ``scan 1``, ...).
    """
    if len(pred_inst_list) != len(gt_labels_list):
        raise ValueError(f"{len(pred_inst_list)} predictions but {len(gt_labels_list)} GT scans")
    masks = [None] * len(pred_inst_list) if masks is None else masks
    if len(masks) != len(pred_inst_list):
        raise ValueError(f"{len(masks)} masks for {len(pred_inst_list)} scans (expected one per scan)")
    names = [f"scan {i}" for i in range(len(pred_inst_list))] if names is None else names
    ev = PanopticEvaluator(min_points=min_points)
    for pred_inst, gt, mask, name in zip(pred_inst_list, gt_labels_list, masks, names):
        gt_sem, gt_inst = gt_learning(gt, name)
        pred_inst = np.asarray(pred_inst)
        if pred_inst.shape != gt_sem.shape:
            raise ValueError(f"{name}: prediction has shape {pred_inst.shape}, GT has {gt_sem.shape}")
        if mask is not None:
            mask = np.asarray(mask, bool)
            if mask.shape != gt_sem.shape:
                raise ValueError(f"{name}: mask has shape {mask.shape}, expected {gt_sem.shape}")
            pred_inst, gt_sem, gt_inst = pred_inst[mask], gt_sem[mask], gt_inst[mask]
        pred_sem, pred_inst = prepare_class_agnostic(pred_inst, gt_sem, merge_stuff)
        ev.add(pred_sem, pred_inst, gt_sem, gt_inst, scan=name)
    res = ev.result()
    res.settings = {"oracle": True, "merge_stuff": bool(merge_stuff),
                    "frustum": any(m is not None for m in masks)}
    return res

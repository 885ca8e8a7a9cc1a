"""2D mask quality against ground-truth instance masks (for paper App. A.1, "NMS area vs score").

The paper compares flattening by area and by score through lidar PQ (Table 4:
46.0 vs 28.5); before any lidar step, the same question can be asked in the image:
does a flattened mask set contain each object as *one whole* mask, or as parts?
Per GT thing instance g (SemanticKITTI learning ids 1-8, ≥ ``min_px`` pixels):

* ``best_iou[g]`` = max over masks of IoU(mask, g);
* ``recall50`` = fraction of objects with best IoU > 0.5 (the panoptic match rule);
* ``fragments[g]`` = number of masks lying mostly inside g (> 50 % of the mask's
  pixels on g): 1 for a whole object, more when it is split into parts, 0 when missed;
* ``coverage[g]`` = fraction of g's pixels covered by any mask.

:func:`evaluate_variants` applies several flattening variants to the same masks and
:func:`format_table` prints the comparison (notebook 01).
"""
from __future__ import annotations

from typing import Callable, Sequence

import numpy as np

from ..data.labels import THING_IDS, to_learning
from .records import validate_masks


def gt_thing_masks(sem: np.ndarray, inst: np.ndarray, min_px: int = 100,
                   source: str = "gt") -> list[np.ndarray]:
    """(H, W) bool masks of the GT thing instances with at least ``min_px`` pixels.

    ``sem``: (H, W) original SemanticKITTI label ids; ``inst``: (H, W) instance ids
    (0 = none). An instance is one (label id, instance id) pair of thing class.
    """
    if sem.shape != inst.shape or sem.ndim != 2:
        raise ValueError(f"{source}: expected sem and inst images of one (H, W) shape, "
                         f"got {sem.shape} and {inst.shape}")
    thing = np.isin(to_learning(sem, source), THING_IDS) & (inst > 0)
    key = (sem.astype(np.int64) << 32) | inst.astype(np.int64)
    out = []
    for k in np.unique(key[thing]):
        m = key == k
        if m.sum() >= min_px:
            out.append(m)
    return out


def object_scores(masks: Sequence[dict], gt: Sequence[np.ndarray]) -> dict[str, np.ndarray]:
    """Per-GT-object arrays (G,): ``best_iou``, ``fragments``, ``coverage`` (see module doc)."""
    shape = validate_masks(masks)
    if not gt:
        return {k: np.zeros(0) for k in ("best_iou", "fragments", "coverage", "size")}
    if shape is not None and gt[0].shape != shape:
        raise ValueError(f"gt masks have shape {gt[0].shape}, masks have {shape}")
    gt_lab = np.zeros(gt[0].shape, dtype=np.int64)
    for g, m in enumerate(gt):
        gt_lab[m] = g + 1
    g_area = np.bincount(gt_lab.ravel(), minlength=len(gt) + 1)[1:].astype(np.float64)
    inter = np.array([np.bincount(gt_lab[m["segmentation"]], minlength=len(gt) + 1)[1:]
                      for m in masks], dtype=np.float64).reshape(len(masks), len(gt))  # (M, G)
    m_area = np.array([m["area"] for m in masks], dtype=np.float64)[:, None]
    iou = inter / np.maximum(m_area + g_area[None, :] - inter, 1)
    covered = np.zeros(gt[0].shape, dtype=bool)
    for m in masks:
        covered |= m["segmentation"]
    cov = np.array([covered[m].mean() for m in gt])
    return {"best_iou": iou.max(0) if len(masks) else np.zeros(len(gt)),
            "fragments": (inter / np.maximum(m_area, 1) > 0.5).sum(0).astype(np.float64),
            "coverage": cov, "size": g_area}


def summarise(per_image: Sequence[dict[str, np.ndarray]], min_size: int = 0) -> dict[str, float]:
    """Means over all GT objects (of at least ``min_size`` px) of all images.

    Keys: ``objects`` (count), ``mean_best_iou``, ``recall50``, ``fragments``, ``coverage``.
    """
    keys = ("best_iou", "fragments", "coverage")
    size = np.concatenate([s["size"] for s in per_image]) if per_image else np.zeros(0)
    cat = {k: np.concatenate([s[k] for s in per_image])[size >= min_size] for k in keys} \
        if per_image else {k: np.zeros(0) for k in keys}
    n = cat["best_iou"].size
    if n == 0:
        return {"objects": 0, "mean_best_iou": float("nan"), "recall50": float("nan"),
                "fragments": float("nan"), "coverage": float("nan")}
    return {"objects": n, "mean_best_iou": float(cat["best_iou"].mean()),
            "recall50": float((cat["best_iou"] > 0.5).mean()),
            "fragments": float(cat["fragments"].mean()), "coverage": float(cat["coverage"].mean())}


def evaluate_variants(masks_per_image: Sequence[list[dict]], gt_per_image: Sequence[list[np.ndarray]],
                      variants: dict[str, Callable[[list[dict]], list[dict]]],
                      large_px: int = 2000) -> dict[str, dict[str, float]]:
    """Apply each variant (e.g. ``lambda m: flatten_masks(m, "area")``) to every image's masks.

    Returns ``{variant: {masks_per_image, objects, mean_best_iou, recall50, fragments,
    coverage, recall50_large}}``; ``recall50_large`` counts only objects of ≥ ``large_px`` px.
    """
    out = {}
    for name, fn in variants.items():
        per, counts = [], []
        for masks, gt in zip(masks_per_image, gt_per_image, strict=True):
            kept = fn(masks)
            counts.append(len(kept))
            per.append(object_scores(kept, gt))
        out[name] = {"masks_per_image": float(np.mean(counts)), **summarise(per),
                     "recall50_large": summarise(per, large_px)["recall50"]}
    return out


def format_table(results: dict[str, dict[str, float]], digits: int = 2) -> str:
    """A fixed-width text table of :func:`evaluate_variants` results, values rounded."""
    cols = ["masks_per_image", "mean_best_iou", "recall50", "recall50_large", "fragments", "coverage"]
    width = max(len(k) for k in results) + 2
    lines = ["variant".ljust(width) + "".join(f"{c:>16s}" for c in cols)]
    for name, r in results.items():
        lines.append(name.ljust(width) + "".join(f"{r[c]:16.{1 if c == 'masks_per_image' else digits}f}"
                                                  for c in cols))
    return "\n".join(lines)


def load_sample(seq_root, scan_id: int | str, camera: str = "image_2",
                min_px: int = 100) -> tuple[np.ndarray, list[np.ndarray]]:
    """(H, W, 3) uint8 RGB image of one scan's camera and its GT thing masks (:func:`gt_thing_masks`).

    ``seq_root``: a SemanticKITTI-layout ``sequences/XX`` folder with ``gt2d/`` (the samples).
    """
    from pathlib import Path

    from ..data.kitti import read_image
    from ..data.synth import load_gt2d

    sid = f"{scan_id:06d}" if isinstance(scan_id, (int, np.integer)) else str(scan_id)
    image = read_image(Path(seq_root) / camera / f"{sid}.png")
    sem, inst = load_gt2d(seq_root, sid, camera)
    return image, gt_thing_masks(sem, inst, min_px, source=f"{seq_root}/gt2d/{camera}/{sid}")

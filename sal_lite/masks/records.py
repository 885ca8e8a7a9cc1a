"""Mask records: the one format every mask backend returns (paper §3.2, Alg. 1 L6).

A *mask record* is a plain dict, exactly as ``segment_anything``'s
``SamAutomaticMaskGenerator.generate`` returns (so the real SAM output needs no
conversion), with at least these keys:

=================== ========================================================
``segmentation``    (H, W) bool, image pixel grid of the camera, row = v, col = u
``area``            int, number of True pixels of ``segmentation``
``bbox``            [x, y, w, h] ints, XYWH in pixels (x = column, y = row), the
                    tight extent: ``image[y:y+h, x:x+w]`` is the mask's box
                    (SAM's own box has w, h one smaller; see :mod:`.sam`)
``predicted_iou``   float, the backend's own quality estimate (SAM: IoU head)
``stability_score`` float, SAM: IoU of the mask at two logit thresholds
=================== ========================================================

Extra keys are allowed (e.g. ``level`` for the offline hierarchy, ``source``
for flattened masks). :func:`validate_masks` checks a list of records and fails
early with a message naming the record, the key, the expected and the actual.
"""
from __future__ import annotations

from typing import Any, Sequence

import numpy as np

REQUIRED_KEYS = ("segmentation", "area", "bbox", "predicted_iou", "stability_score")


def mask_bbox(seg: np.ndarray) -> list[int]:
    """Tight [x, y, w, h] (ints, pixels) of a (H, W) bool mask; [0, 0, 0, 0] when empty."""
    rows = np.flatnonzero(seg.any(axis=1))
    if rows.size == 0:
        return [0, 0, 0, 0]
    cols = np.flatnonzero(seg.any(axis=0))
    return [int(cols[0]), int(rows[0]), int(cols[-1] - cols[0] + 1), int(rows[-1] - rows[0] + 1)]


def make_record(seg: np.ndarray, predicted_iou: float, stability_score: float, **extra: Any) -> dict:
    """A mask record for the (H, W) bool mask ``seg`` (area and bbox computed from it)."""
    seg = np.asarray(seg, dtype=bool)
    rec = {"segmentation": seg, "area": int(seg.sum()), "bbox": mask_bbox(seg),
           "predicted_iou": float(predicted_iou), "stability_score": float(stability_score)}
    rec.update(extra)
    return rec


def with_segmentation(rec: dict, seg: np.ndarray, **extra: Any) -> dict:
    """A copy of ``rec`` whose mask is replaced by ``seg`` (area and bbox recomputed)."""
    out = dict(rec)
    out.update(segmentation=seg, area=int(seg.sum()), bbox=mask_bbox(seg), **extra)
    return out


def validate_masks(masks: Sequence[dict], shape: tuple[int, int] | None = None,
                   name: str = "masks") -> tuple[int, int] | None:
    """Check a list of mask records; return their common (H, W) (None for an empty list).

    Raises ``TypeError``/``ValueError`` naming the record index, the key, the expected
    and the actual value. ``shape`` forces the expected (H, W).
    """
    if not isinstance(masks, (list, tuple)):
        raise TypeError(f"{name}: expected a list of mask records (dicts), got {type(masks).__name__}")
    for i, rec in enumerate(masks):
        shape = _validate_one(rec, shape, f"{name}[{i}]")
    return shape


def _validate_one(rec: Any, shape: tuple[int, int] | None, where: str) -> tuple[int, int]:
    if not isinstance(rec, dict):
        raise TypeError(f"{where}: expected a dict mask record, got {type(rec).__name__}")
    missing = [k for k in REQUIRED_KEYS if k not in rec]
    if missing:
        raise ValueError(f"{where}: missing keys {missing}; a mask record needs {list(REQUIRED_KEYS)}")
    seg = rec["segmentation"]
    if not isinstance(seg, np.ndarray) or seg.dtype != bool or seg.ndim != 2:
        got = f"{type(seg).__name__} {getattr(seg, 'dtype', '')} {getattr(seg, 'shape', '')}"
        raise ValueError(f"{where}['segmentation']: expected a (H, W) bool numpy array, got {got}")
    if shape is not None and seg.shape != tuple(shape):
        raise ValueError(f"{where}['segmentation']: expected shape {tuple(shape)}, got {seg.shape}")
    if len(rec["bbox"]) != 4:
        raise ValueError(f"{where}['bbox']: expected [x, y, w, h], got {rec['bbox']!r}")
    return seg.shape


def check_image(image: Any, name: str = "image") -> np.ndarray:
    """Check a (H, W, 3) uint8 RGB image; return it as a numpy array."""
    if not isinstance(image, np.ndarray) or image.ndim != 3 or image.shape[2] != 3 \
            or image.dtype != np.uint8:
        got = f"{type(image).__name__} {getattr(image, 'dtype', '')} {getattr(image, 'shape', '')}"
        raise ValueError(f"{name}: expected a (H, W, 3) uint8 RGB array, got {got}")
    if image.shape[0] == 0 or image.shape[1] == 0:
        raise ValueError(f"{name}: expected a non-empty (H, W, 3) uint8 RGB image, got an empty one {image.shape}")
    return image


def stack_masks(masks: Sequence[dict]) -> np.ndarray:
    """(M, H, W) bool stack of the records' segmentations (M = 0 gives shape (0, 0, 0))."""
    if len(masks) == 0:
        return np.zeros((0, 0, 0), dtype=bool)
    return np.stack([m["segmentation"] for m in masks])


def label_image(masks: Sequence[dict], shape: tuple[int, int] | None = None) -> np.ndarray:
    """(H, W) int32 image: pixel -> 1 + index of the *first* record covering it, 0 = none."""
    shape = validate_masks(masks, shape) or shape
    if shape is None:
        raise ValueError("label_image: empty mask list and no shape given")
    lab = np.zeros(shape, dtype=np.int32)
    for i in range(len(masks) - 1, -1, -1):  # paint last first so the first record wins
        lab[masks[i]["segmentation"]] = i + 1
    return lab


#: the preset every mask generator and :func:`sal_lite.lidar.engine.get_config` use when none is named:
#: the engine's classroom preset (Table A.1 values with LiteSAM's score filters off)
DEFAULT_PRESET = "classroom"


def preset_params(presets: dict[str, dict], preset: str, overrides: dict, owner: str) -> dict:
    """A mask generator's parameters: ``presets[preset]`` with ``overrides`` replacing values.

    ValueError for an unknown preset, TypeError naming ``owner`` for an unknown parameter.
    """
    if preset not in presets:
        raise ValueError(f"preset: expected one of {sorted(presets)}, got {preset!r}")
    unknown = set(overrides) - set(presets[preset])
    if unknown:
        raise TypeError(f"{owner}: unknown parameters {sorted(unknown)}; known: {sorted(presets[preset])}")
    return {**presets[preset], **overrides}

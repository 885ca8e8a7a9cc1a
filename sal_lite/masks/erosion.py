"""Mask erosion: the "SAM + erosion" baseline of paper Table 4 (§4.1, App. A.1).

The paper erodes SAM masks "slightly" in the image domain to reduce the bleeding
edges that calibration error causes after unprojection, and reports that it *lowers*
PQ (46.0 → 42.2), "likely because smaller segments after erosion fail to pass >0.5
overlap". The paper does not give the kernel size, so it is an argument here.
"""
from __future__ import annotations

from typing import Sequence

import cv2
import numpy as np

from .records import validate_masks, with_segmentation


def erosion_kernel(kernel_px: int) -> np.ndarray:
    """(k, k) uint8 elliptical structuring element; k = ``kernel_px`` (odd, ≥ 1)."""
    if not isinstance(kernel_px, (int, np.integer)) or kernel_px < 1 or kernel_px % 2 == 0:
        raise ValueError(f"kernel_px: expected an odd int >= 1 (kernel side in px), got {kernel_px!r}")
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (int(kernel_px), int(kernel_px)))


def erode_masks(masks: Sequence[dict], kernel_px: int, min_area: int = 1) -> list[dict]:
    """Erode every mask with a ``kernel_px``-wide ellipse (removes ≈ kernel_px // 2 px per side).

    The image border is not treated as an edge (pixels outside the image count as
    inside the mask), so a mask touching the border is not eaten from it. Masks left
    with fewer than ``min_area`` px are dropped; the rest keep their order and keys,
    with area and bbox recomputed and ``area_before`` added.
    """
    validate_masks(masks)
    kernel = erosion_kernel(kernel_px)
    out = []
    for m in masks:
        seg = cv2.erode(m["segmentation"].astype(np.uint8), kernel).astype(bool)
        if seg.sum() >= min_area:
            out.append(with_segmentation(m, seg, area_before=int(m["area"])))
    return out

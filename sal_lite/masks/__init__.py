"""Mask stage of the pseudo-label engine (paper §3.2, Alg. 1 L6-L7, App. A.1).

``get_mask_generator`` returns an object with ``generate(image) -> list[mask record]``:
LiteSAM, a learned offline stand-in for SAM with SAM's automatic mask generator
(``backend="litesam"``, the default; :mod:`.litesam`, :mod:`.amg`, weights shipped in
``sal_lite/assets/litesam.pt``, measured in ``sal_lite/assets/README.md``), the classical
colour/edge hierarchy (``backend="classical"``, the teaching baseline it replaced;
``"offline"`` is a deprecated alias of it, kept so old scripts run), or the real SAM
(``backend="sam"``, optional extra, local checkpoint). ``flatten_masks`` is the paper's
NMS (sort by area, IoU 0.01) that turns SAM's overlapping hierarchy into disjoint masks;
``erode_masks`` is the "SAM + erosion" baseline of paper Table 4. The record format is
documented in :mod:`sal_lite.masks.records`.
"""
from __future__ import annotations

import os

from .erosion import erode_masks
from .flatten import flatten_masks, max_overlap, pairwise_iou
from .records import DEFAULT_PRESET, make_record, mask_bbox, validate_masks

ENV_BACKEND = "SAL_MASK_BACKEND"
BACKENDS = ("litesam", "classical", "sam")
ALIASES = {"offline": "classical"}   # deprecated name of the classical hierarchy (before LiteSAM)
DEFAULT_BACKEND = "litesam"         # the learned stand-in (measured against classical: sal_lite/assets/README.md)

__all__ = ["get_mask_generator", "flatten_masks", "erode_masks", "pairwise_iou", "max_overlap",
           "make_record", "mask_bbox", "validate_masks", "BACKENDS", "ALIASES", "DEFAULT_BACKEND", "DEFAULT_PRESET", "ENV_BACKEND"]


def get_mask_generator(backend: str | None = None, checkpoint: str | None = None,
                       preset: str = DEFAULT_PRESET, **overrides):
    """A mask generator: ``.generate((H, W, 3) uint8 RGB) -> list of mask records``.

    ``backend``: ``"classical"`` (:mod:`.offline`; alias ``"offline"``), ``"litesam"``
    (:mod:`.amg`) or ``"sam"`` (:mod:`.sam`); None reads ``$SAL_MASK_BACKEND`` and falls
    back to ``"litesam"``. ``checkpoint``: LiteSAM or SAM weights (else the shipped LiteSAM
    / ``$SAL_SAM_CHECKPOINT``); ignored by ``classical``. ``preset``: ``"paper"`` (Table A.1)
    or ``"classroom"`` (the default, :data:`DEFAULT_PRESET`, the engine's default too);
    ``overrides`` replace preset values.
    """
    source = "backend" if backend else f"${ENV_BACKEND}"
    backend = backend or os.environ.get(ENV_BACKEND) or DEFAULT_BACKEND
    backend = ALIASES.get(backend, backend)
    if backend == "litesam":
        from .amg import LiteSamMaskGenerator
        return LiteSamMaskGenerator(checkpoint=checkpoint, preset=preset, **overrides)
    if backend == "classical":
        from .offline import OfflineMaskGenerator
        return OfflineMaskGenerator(preset=preset, **overrides)
    if backend == "sam":
        from .sam import SamMaskGenerator
        return SamMaskGenerator(checkpoint=checkpoint, preset=preset, **overrides)
    raise ValueError(f"{source}: expected one of {BACKENDS} (or the alias 'offline'), got {backend!r}")

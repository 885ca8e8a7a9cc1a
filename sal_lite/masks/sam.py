"""Real SAM backend: ``segment_anything``'s automatic mask generator (paper §3.2, Alg. 1 L6).

The paper runs SAM ViT-H (``sam_vit_h_4b8939``) with points_per_side 32,
pred_iou_thresh 0.84, stability_score_thresh 0.86, min_mask_region_area 100
(Table A.1) and gets ~171 masks per image (App. A.1). This adapter loads a *local*
checkpoint (argument, or the environment variable ``SAL_SAM_CHECKPOINT``); nothing is
ever downloaded. ``segment_anything`` (and the torchvision it needs) is an optional
extra: ``bash scripts/setup_foundation.sh`` creates ``.venv-foundation`` with it.

The records SAM returns are already in this project's format
(:mod:`sal_lite.masks.records`); :func:`to_records` only normalises the types (bool
mask, int area, float scores) and the box: SAM's ``bbox`` is XYWH with
w = x_max − x_min (inclusive pixel indices, so one pixel has w = 0); ours is the tight
pixel extent (w = x_max − x_min + 1, so ``image[y:y+h, x:x+w]`` is exactly the mask's
box), recomputed from the mask. SAM's original box is kept as ``bbox_sam``.
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .records import DEFAULT_PRESET, check_image, make_record

ENV_CHECKPOINT = "SAL_SAM_CHECKPOINT"

#: SamAutomaticMaskGenerator parameters.
PRESETS: dict[str, dict] = {
    "paper": dict(
        points_per_side=32,  # Table A.1
        pred_iou_thresh=0.84,  # Table A.1
        stability_score_thresh=0.86,  # Table A.1
        min_mask_region_area=100,  # Table A.1 (SAM removes smaller holes/islands; needs cv2)
    ),
    "classroom": dict(
        points_per_side=8,  # 64 prompts instead of 1024: ~16x fewer decoder passes on a CPU
        pred_iou_thresh=0.84,  # as paper (Table A.1)
        stability_score_thresh=0.86,  # as paper (Table A.1)
        min_mask_region_area=100,  # as paper (Table A.1)
        points_per_batch=32,  # smaller decoder batches: lower peak memory on a laptop
    ),
}

_MISSING = ("backend 'sam' needs the optional package segment_anything (and torchvision, which on "
            "this project's machines imports only with torch 2.14.1 + torchvision 0.29.1). Install "
            "the foundation extra with `bash scripts/setup_foundation.sh` and run with "
            ".venv-foundation/bin/python, or use backend='offline'.")


def import_segment_anything():
    """The ``segment_anything`` module, or ImportError with the install instructions."""
    try:
        import segment_anything
    except ImportError as e:  # also torchvision import errors raised from inside it
        raise ImportError(f"{_MISSING} (import error: {e})") from e
    return segment_anything


def model_type_from_checkpoint(path: str | os.PathLike) -> str:
    """'vit_h' | 'vit_l' | 'vit_b' from a checkpoint file name such as sam_vit_h_4b8939.pth."""
    name = Path(path).name.lower()
    for kind in ("vit_h", "vit_l", "vit_b"):
        if kind in name:
            return kind
    raise ValueError(f"checkpoint {path}: cannot tell the model type from the file name "
                     f"(expected 'vit_h', 'vit_l' or 'vit_b' in it); pass model_type=")


def load_sam(checkpoint: str | os.PathLike | None = None, model_type: str | None = None,
             device: str = "cpu"):
    """A SAM model from a local checkpoint (``checkpoint`` or ``$SAL_SAM_CHECKPOINT``)."""
    sa = import_segment_anything()
    checkpoint = checkpoint or os.environ.get(ENV_CHECKPOINT)
    if not checkpoint:
        raise ValueError(f"backend 'sam' needs a checkpoint path: pass checkpoint= or set "
                         f"${ENV_CHECKPOINT} (e.g. to sam_vit_h_4b8939.pth, the paper's model)")
    if not Path(checkpoint).is_file():
        raise FileNotFoundError(f"SAM checkpoint {checkpoint}: no such file")
    model_type = model_type or model_type_from_checkpoint(checkpoint)
    if model_type not in sa.sam_model_registry:
        raise ValueError(f"model_type: expected one of {sorted(sa.sam_model_registry)}, got {model_type!r}")
    return sa.sam_model_registry[model_type](checkpoint=str(checkpoint)).to(device).eval()


def to_records(raw: list[dict]) -> list[dict]:
    """SAM's output dicts -> project mask records (types normalised, SAM's extra keys kept)."""
    out = []
    for r in raw:
        extra = {k: v for k, v in r.items() if k not in
                 ("segmentation", "area", "bbox", "predicted_iou", "stability_score")}
        rec = make_record(np.asarray(r["segmentation"], dtype=bool), r["predicted_iou"],
                          r["stability_score"], **extra)
        rec["bbox_sam"] = [int(round(v)) for v in r["bbox"]]  # SAM's own box: w = x_max - x_min
        out.append(rec)
    return out


class SamMaskGenerator:
    """``generate(image)`` -> mask records from SAM's ``SamAutomaticMaskGenerator``.

    ``model``: an already built SAM model (e.g. randomly initialised in tests); otherwise
    one is loaded by :func:`load_sam`. ``overrides`` replace preset values and may be any
    ``SamAutomaticMaskGenerator`` argument.
    """

    def __init__(self, checkpoint: str | None = None, preset: str = DEFAULT_PRESET, model=None,
                 model_type: str | None = None, device: str = "cpu", **overrides):
        if preset not in PRESETS:
            raise ValueError(f"preset: expected one of {sorted(PRESETS)}, got {preset!r}")
        sa = import_segment_anything()
        self.model = model if model is not None else load_sam(checkpoint, model_type, device)
        self.params = {**PRESETS[preset], **overrides}
        self.preset = preset
        self.generator = sa.SamAutomaticMaskGenerator(self.model, **self.params)

    def generate(self, image: np.ndarray) -> list[dict]:
        """Mask records of one (H, W, 3) uint8 RGB image (SAM's order)."""
        return to_records(self.generator.generate(check_image(image)))

"""Image-text encoder interface (paper §3.2 "CLIP image token generation"); the factory is :mod:`.encoders`.

Every encoder maps image crops and text prompts into one joint embedding space:

* ``encoder.dim``  (int) token size D (LiteCLIP 128; OpenCLIP ViT-B/16 512; the paper's
  MaskCLIP ViT-L/14 768),
* ``encoder.name`` (str) e.g. ``"liteclip"`` or ``"openclip:ViT-B-16"``,
* ``encoder.encode_image(crops)`` -> (M, D) float32, rows L2-normalised; ``crops`` is a
  list of (h, w, 3) uint8 RGB arrays of any size,
* ``encoder.encode_text(prompts)`` -> (P, D) float32, rows L2-normalised,
* ``encoder.input_size`` (int) side of the square image the encoder sees (LiteCLIP 48,
  ViT-B/16 224), ``encoder.logit_scale`` (float) its softmax scale 1 / temperature.

Backends: ``"liteclip"`` (default, offline, weights shipped in ``sal_lite/assets``) and
``"openclip"`` (the real CLIP, optional dependency ``open_clip``). Environment variables
``SAL_CLIP_BACKEND`` and ``SAL_CLIP_CHECKPOINT`` choose them when arguments are left out.
"""
from __future__ import annotations

from typing import Protocol, Sequence

import numpy as np

BACKENDS = ("liteclip", "openclip")


class Encoder(Protocol):
    dim: int
    name: str

    def encode_image(self, crops: Sequence[np.ndarray]) -> np.ndarray: ...

    def encode_text(self, prompts: Sequence[str]) -> np.ndarray: ...


def check_crops(crops: Sequence[np.ndarray]) -> None:
    """Fail early unless every crop is an (h, w, 3) uint8 array with h, w >= 1."""
    for i, c in enumerate(crops):
        if not isinstance(c, np.ndarray) or c.dtype != np.uint8 or c.ndim != 3 \
                or c.shape[2] != 3 or min(c.shape[:2]) < 1:
            got = (type(c).__name__, getattr(c, "shape", None), getattr(c, "dtype", None))
            raise ValueError(f"crop {i}: expected (h, w, 3) uint8 RGB array, got {got}")


def l2_normalise(x: np.ndarray) -> np.ndarray:
    """Rows of (N, D) scaled to unit L2 norm (float32); zero rows stay zero."""
    x = np.asarray(x, np.float32)
    n = np.linalg.norm(x, axis=1, keepdims=True)
    return x / np.maximum(n, 1e-12)

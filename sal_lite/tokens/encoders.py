"""The encoder factory: ``get_encoder(backend, checkpoint)`` -> a LiteCLIP or OpenCLIP encoder
(interface in :mod:`.base`; paper §3.2 "CLIP image token generation")."""
from __future__ import annotations

import os

from .base import BACKENDS, Encoder


def get_encoder(backend: str | None = None, checkpoint: str | None = None, **kw) -> Encoder:
    """Build an encoder. ``backend`` defaults to ``$SAL_CLIP_BACKEND`` or ``"liteclip"``;
    ``checkpoint`` to ``$SAL_CLIP_CHECKPOINT`` or the backend's default (LiteCLIP: the shipped
    ``sal_lite/assets/liteclip.pt``; OpenCLIP: random weights when None). Extra keywords go to
    the backend (OpenCLIP: ``model_name``, ``device``)."""
    backend = backend or os.environ.get("SAL_CLIP_BACKEND") or "liteclip"
    checkpoint = checkpoint or os.environ.get("SAL_CLIP_CHECKPOINT") or None
    if backend == "liteclip":
        from .liteclip import LiteCLIPEncoder
        return LiteCLIPEncoder.load(checkpoint, **kw)
    if backend == "openclip":
        from .openclip import OpenCLIPEncoder
        return OpenCLIPEncoder(pretrained=checkpoint, **kw)
    raise ValueError(f"backend must be one of {BACKENDS} (argument or $SAL_CLIP_BACKEND), "
                     f"got {backend!r}")

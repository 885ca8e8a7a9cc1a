"""Image-text tokens (paper §3.2 "CLIP image token generation", App. A.1; docs/design.md §5).

``get_encoder(backend="liteclip" | "openclip", checkpoint=None)`` -> an encoder with ``dim``,
``name``, ``encode_image(crops) -> (M, D)`` and ``encode_text(prompts) -> (P, D)``
(float32, L2-normalised rows); ``mask_tokens(encoder, image, masks, mode)`` -> one token per
flattened SAM mask, from one crop per mask (App. A.1). Backends: LiteCLIP (offline default,
weights shipped in ``sal_lite/assets/liteclip.pt``) and OpenCLIP (optional dependency).
"""
from .base import BACKENDS, Encoder, l2_normalise
from .encoders import get_encoder
from .crops import CROP_MODES, mask_crop, mask_crops, mask_tokens, record_from_mask
from .zeroshot import class_scores, classify, prompt_embeddings, top1_accuracy

__all__ = ["BACKENDS", "Encoder", "get_encoder", "l2_normalise", "CROP_MODES", "mask_crop",
           "mask_crops", "mask_tokens", "record_from_mask", "class_scores", "classify",
           "prompt_embeddings", "top1_accuracy"]

"""The real CLIP backend: OpenCLIP (Ilharco et al.; CLIP, Radford et al. 2021), paper §3.2.

The paper computes per-mask tokens with MaskCLIP on CLIP ViT-L/14 (768-d, App. A.1);
sal_lite defaults to ``ViT-B-16`` (512-d), which a laptop can run. ``open_clip`` is an
optional dependency (``scripts/setup_foundation.sh`` makes ``.venv-foundation``), loaded
from a local checkpoint file or a cached pretrained tag — never downloaded at test time.
With ``pretrained=None`` the model has random weights (used by the tests: the loading and
encoding code is real, only the weights are not).
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from ..errors import MissingPackageError
from .base import check_crops, l2_normalise

DEFAULT_MODEL = "ViT-B-16"


class OpenCLIPEncoder:
    """:mod:`sal_lite.tokens` encoder around ``open_clip.create_model_and_transforms``.

    model_name: OpenCLIP architecture (e.g. "ViT-B-16", "ViT-L-14").
    pretrained: path to a local checkpoint (.pt / .bin / .safetensors), a pretrained tag
                already in the cache (``cache_dir``), or None for random weights.
    """

    def __init__(self, model_name: str = DEFAULT_MODEL, pretrained: str | None = None,
                 device: str = "cpu", batch_size: int = 32, cache_dir: str | None = None):
        try:
            import open_clip
        except ImportError as e:
            raise MissingPackageError("the 'openclip' backend needs open_clip (pip install open-clip-torch;"
                              " see scripts/setup_foundation.sh)") from e
        import torch
        torch.manual_seed(0)   # random-weight models (pretrained=None) are reproducible
        model, _, preprocess = open_clip.create_model_and_transforms(
            model_name, pretrained=pretrained, device=device, cache_dir=cache_dir)
        self.model, self.preprocess = model.eval(), preprocess
        self.tokenizer = open_clip.get_tokenizer(model_name)
        self.device, self.batch_size = device, batch_size
        self.dim = int(model.visual.output_dim)
        size = getattr(model.visual, "image_size", 224)
        self.input_size = int(size[0] if isinstance(size, (tuple, list)) else size)
        self.logit_scale = float(model.logit_scale.detach().exp())
        self.name = f"openclip:{model_name}" + (f":{pretrained}" if pretrained else ":random")

    def encode_image(self, crops: Sequence[np.ndarray]) -> np.ndarray:
        """(M, D) float32 L2-normalised tokens of M (h, w, 3) uint8 RGB crops."""
        import torch
        from PIL import Image
        check_crops(crops)
        if len(crops) == 0:
            return np.zeros((0, self.dim), np.float32)
        out = []
        with torch.no_grad():
            for i in range(0, len(crops), self.batch_size):
                x = torch.stack([self.preprocess(Image.fromarray(c)) for c in crops[i:i + self.batch_size]])
                out.append(self.model.encode_image(x.to(self.device)).float().cpu().numpy())
        return l2_normalise(np.concatenate(out))

    def encode_text(self, prompts: Sequence[str]) -> np.ndarray:
        """(P, D) float32 L2-normalised text embeddings (CLIP BPE tokenizer, 77 tokens)."""
        import torch
        if isinstance(prompts, str):
            raise TypeError("encode_text takes a list of prompts, got one str")
        if len(prompts) == 0:
            return np.zeros((0, self.dim), np.float32)
        with torch.no_grad():
            emb = self.model.encode_text(self.tokenizer(list(prompts)).to(self.device))
        return l2_normalise(emb.float().cpu().numpy())

"""LiteCLIP: the small offline stand-in for CLIP (docs/design.md §5; paper §3.2 uses CLIP).

A contrastive image-text model (Radford et al. 2021) small enough to train in minutes on
a CPU, trained by ``python -m sal_lite train-clip`` (:mod:`sal_lite.tokens.train`) on
captioned crops of synthetic photos only (never lidar, never lidar labels).

* **Tokenizer** — word level with a fixed vocabulary (:func:`build_vocabulary`: the paper's
  prompt table, the templates, the caption grammar, names and colours). Lower-cased, split
  on anything that is not a letter (``"traffic-sign"`` -> traffic, sign). Words outside the
  vocabulary are dropped with a warning naming them.
* **Image tower** — a 5-conv CNN on 48x48 RGB crops -> D.
* **Text tower** — bag of word embeddings pooled with a learned per-word weight
  (softmax attention over the words of a prompt), then an MLP -> D.
* Both outputs L2-normalised; logits = exp(t) * cos, with learned temperature t.
"""
from __future__ import annotations

import re
import warnings
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Sequence

import cv2
import numpy as np
import torch
from torch import nn

from ..data import samples
from .base import check_crops

ASSET = samples.asset("liteclip.pt", must_exist=False)   # the shipped weights
PAD, UNK = "<pad>", "<unk>"


@dataclass(frozen=True)
class LiteCLIPConfig:
    dim: int = 128          # joint embedding size D (the paper's MaskCLIP: 768)
    image_size: int = 48    # crops are resized to image_size x image_size (CPU budget)
    width: int = 32         # channels of the CNN stem (2x, then 4x in later stages)
    word_dim: int = 96      # word embedding size of the text tower
    max_words: int = 16     # prompts are truncated to this many known words


def split_words(text: str) -> list[str]:
    """Lower-case words of ``text``: runs of letters (``"a photo of a SUV."`` -> a photo of a suv)."""
    return re.findall(r"[a-z]+", text.lower())


class WordTokenizer:
    """Fixed word vocabulary -> (P, max_words) int64 ids, 0 = padding."""

    def __init__(self, words: Sequence[str], max_words: int = 16):
        self.words = [PAD, UNK] + sorted(set(words) - {PAD, UNK})
        self.index = {w: i for i, w in enumerate(self.words)}
        self.max_words = max_words

    def unknown(self, prompts: Sequence[str]) -> list[str]:
        """Sorted words of ``prompts`` outside the vocabulary."""
        return sorted({w for p in prompts for w in split_words(p) if w not in self.index})

    def __call__(self, prompts: Sequence[str], warn: bool = True) -> torch.Tensor:
        unk = self.unknown(prompts)
        if unk and warn:
            warnings.warn(f"LiteCLIP: words outside its vocabulary are ignored: {unk}", stacklevel=3)
        ids = torch.zeros(len(prompts), self.max_words, dtype=torch.long)
        for i, p in enumerate(prompts):
            known = [self.index[w] for w in split_words(p) if w in self.index][:self.max_words]
            known = known or [self.index[UNK]]      # an all-unknown prompt -> one <unk>
            ids[i, :len(known)] = torch.tensor(known)
        return ids


def _conv(cin: int, cout: int, stride: int = 1) -> list[nn.Module]:
    return [nn.Conv2d(cin, cout, 3, stride=stride, padding=1, bias=False), nn.BatchNorm2d(cout),
            nn.ReLU(inplace=True)]


class ImageTower(nn.Module):
    """(B, 3, S, S) float in [-1, 1] -> (B, D): strided stem, 3 conv+pool stages, a last conv
    on the S/16 grid, mean+max pooling, MLP head."""

    def __init__(self, cfg: LiteCLIPConfig):
        super().__init__()
        w = cfg.width
        self.stages = nn.Sequential(
            *_conv(3, w, 2),                                    # (B, w, S/2, S/2)
            *_conv(w, 2 * w), nn.MaxPool2d(2),                  # (B, 2w, S/4, S/4)
            *_conv(2 * w, 4 * w), nn.MaxPool2d(2),              # (B, 4w, S/8, S/8)
            *_conv(4 * w, 4 * w), nn.MaxPool2d(2),              # (B, 4w, S/16, S/16)
            *_conv(4 * w, 4 * w))
        self.head = nn.Sequential(nn.Linear(8 * w, 2 * cfg.dim), nn.ReLU(inplace=True),
                                  nn.Linear(2 * cfg.dim, cfg.dim))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        f = self.stages(x)                                        # (B, 4w, S/16, S/16)
        f = torch.cat([f.mean((2, 3)), f.amax((2, 3))], 1)        # (B, 8w)
        return self.head(f)


class TextTower(nn.Module):
    """(P, L) word ids -> (P, D): attention-weighted bag of word embeddings + MLP."""

    def __init__(self, n_words: int, cfg: LiteCLIPConfig):
        super().__init__()
        self.embed = nn.Embedding(n_words, cfg.word_dim, padding_idx=0)
        self.weight = nn.Embedding(n_words, 1)   # learned importance of each word
        self.head = nn.Sequential(nn.Linear(cfg.word_dim, 2 * cfg.dim), nn.ReLU(inplace=True),
                                  nn.Linear(2 * cfg.dim, cfg.dim))

    def forward(self, ids: torch.Tensor) -> torch.Tensor:
        logit = self.weight(ids).squeeze(-1).masked_fill(ids == 0, float("-inf"))  # (P, L)
        att = torch.softmax(logit, dim=1)
        pooled = (att.unsqueeze(-1) * self.embed(ids)).sum(1)                      # (P, E)
        return self.head(pooled)


class LiteCLIP(nn.Module):
    """Image tower + text tower + learned temperature (init 1/0.07 as in CLIP)."""

    def __init__(self, vocab: Sequence[str], cfg: LiteCLIPConfig = LiteCLIPConfig()):
        super().__init__()
        self.cfg = cfg
        self.tokenizer = WordTokenizer(vocab, cfg.max_words)
        self.image = ImageTower(cfg)
        self.text = TextTower(len(self.tokenizer.words), cfg)
        self.logit_scale = nn.Parameter(torch.tensor(float(np.log(1 / 0.07))))

    def embed_images(self, x: torch.Tensor) -> torch.Tensor:
        return nn.functional.normalize(self.image(x), dim=1)

    def embed_texts(self, ids: torch.Tensor) -> torch.Tensor:
        return nn.functional.normalize(self.text(ids), dim=1)


def preprocess(crops: Sequence[np.ndarray], size: int) -> torch.Tensor:
    """List of (h, w, 3) uint8 RGB -> (M, 3, size, size) float32 in [-1, 1] (area resize)."""
    check_crops(crops)
    arr = np.stack([cv2.resize(c, (size, size), interpolation=cv2.INTER_AREA) for c in crops])
    return torch.from_numpy(arr).permute(0, 3, 1, 2).float().div_(127.5).sub_(1.0)


class LiteCLIPEncoder:
    """The :mod:`sal_lite.tokens` encoder interface around a trained :class:`LiteCLIP`."""

    def __init__(self, model: LiteCLIP, meta: dict | None = None, batch_size: int = 256):
        self.model = model.eval()
        self.meta = meta or {}
        self.dim = model.cfg.dim
        self.name = "liteclip"
        self.input_size = model.cfg.image_size                        # crops are resized to this
        self.logit_scale = float(model.logit_scale.detach().clamp(max=np.log(100)).exp())
        self.batch_size = batch_size

    @classmethod
    def load(cls, checkpoint: str | Path | None = None, **kw) -> "LiteCLIPEncoder":
        """Load weights (default: the shipped ``sal_lite/assets/liteclip.pt``)."""
        path = Path(checkpoint) if checkpoint else ASSET
        if not path.is_file():
            raise FileNotFoundError(f"LiteCLIP checkpoint {path} not found; train one with "
                                    f"'python -m sal_lite train-clip --out {path}'")
        from ..utils import load_checkpoint
        ckpt = load_checkpoint(path, "LiteCLIP checkpoint")
        missing = [k for k in ("vocab", "config", "state_dict") if k not in ckpt]
        if missing:
            raise ValueError(f"{path}: expected a LiteCLIP checkpoint (keys state_dict, vocab, "
                             f"config), got keys {sorted(ckpt)[:6]}")
        model = LiteCLIP(ckpt["vocab"], LiteCLIPConfig(**ckpt["config"]))
        model.load_state_dict(ckpt["state_dict"])
        return cls(model, ckpt.get("meta", {}), **kw)

    @torch.no_grad()
    def encode_image(self, crops: Sequence[np.ndarray]) -> np.ndarray:
        """(M, D) float32 L2-normalised tokens of M RGB uint8 crops."""
        if len(crops) == 0:
            return np.zeros((0, self.dim), np.float32)
        out = [self.model.embed_images(preprocess(crops[i:i + self.batch_size],
                                                  self.model.cfg.image_size))
               for i in range(0, len(crops), self.batch_size)]
        return torch.cat(out).numpy().astype(np.float32)

    @torch.no_grad()
    def encode_text(self, prompts: Sequence[str]) -> np.ndarray:
        """(P, D) float32 L2-normalised text embeddings; warns about unknown words."""
        if isinstance(prompts, str):
            raise TypeError("encode_text takes a list of prompts, got one str")
        if len(prompts) == 0:
            return np.zeros((0, self.dim), np.float32)
        return self.model.embed_texts(self.model.tokenizer(prompts)).numpy().astype(np.float32)


def save(model: LiteCLIP, path: str | Path, meta: dict) -> Path:
    """Write ``{state_dict, vocab, config, meta}`` to ``path`` (atomically)."""
    from ..utils import atomic_write
    ckpt = {"state_dict": {k: v.detach().clone() for k, v in model.state_dict().items()},
            "vocab": model.tokenizer.words[2:], "config": asdict(model.cfg), "meta": meta}
    return atomic_write(path, lambda tmp: torch.save(ckpt, tmp))

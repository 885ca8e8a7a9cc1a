"""Training LiteCLIP: ``python -m sal_lite train-clip`` (docs/design.md §5; CLIP, Radford et al. 2021).

Symmetric InfoNCE over a batch of B (crop, caption) pairs with a learned temperature
:math:`\\tau = 1/\\exp(t)` (CLIP §2.5). Captions that are the same string are the same text,
so their targets are shared (soft targets) instead of counted as negatives:

$$ \\mathcal{L} = \\tfrac12\\big[\\mathrm{CE}(e^{t}\\, F G^\\top, Y) + \\mathrm{CE}(e^{t}\\, G F^\\top, Y^\\top)\\big],
   \\quad Y_{ij} \\propto [\\text{caption}_i = \\text{caption}_j] . $$

Deterministic: ``torch.manual_seed(seed)``, one numpy Generator for shuffling, captions
and augmentation, ``torch.use_deterministic_algorithms(True)``, a fixed thread count
(the same seed and thread count give the same weights).
"""
from __future__ import annotations

import hashlib
import math
import sys
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch
from torch import nn

from .captions import sample_caption, vocabulary_words
from .dataset import EVAL_SEED0, TRAIN_SEED0, CropSet
from .liteclip import LiteCLIP, LiteCLIPConfig
from ..utils import ensure_writable_file

#: training presets (the paper uses a pretrained CLIP and trains none, so no "paper" preset)
PRESETS: dict[str, dict] = {
    "classroom": dict(
        scenes=30,        # synthetic training scenes (seeds TRAIN_SEED0 + i), six cameras each
        views=2,          # crops per GT region (random context margin and crop mode)
        epochs=20,        # passes over the crops (captions re-sampled each pass)
        batch=128,        # InfoNCE batch size B
        lr=2e-3,          # AdamW peak learning rate (cosine decay, 1 epoch warm-up)
        weight_decay=1e-4,
    ),
    "smoke": dict(scenes=2, views=1, epochs=2, batch=32, lr=2e-3, weight_decay=1e-4),  # tests
}
MAX_LOGIT_SCALE = math.log(100.0)   # CLIP clips the temperature at 1/100


def contrastive_loss(f: torch.Tensor, g: torch.Tensor, logit_scale: torch.Tensor,
                     ids: torch.Tensor) -> torch.Tensor:
    """Symmetric InfoNCE of (B, D) image / text embeddings (L2-normalised); ``ids`` (B, L)
    word ids of the captions (equal rows = equal captions share the target)."""
    logits = logit_scale.clamp(max=MAX_LOGIT_SCALE).exp() * f @ g.T      # (B, B)
    same = (ids[:, None, :] == ids[None, :, :]).all(-1).float()          # (B, B)
    target = same / same.sum(1, keepdim=True)
    ce = nn.functional.cross_entropy
    return 0.5 * (ce(logits, target) + ce(logits.T, target))


def augment(x: torch.Tensor, rng: np.random.Generator) -> torch.Tensor:
    """(B, S, S, 3) uint8 -> (B, 3, S, S) float in [-1, 1]: random horizontal flip and a
    brightness factor in [0.8, 1.2] (no hue change: colours are caption words)."""
    flip = torch.from_numpy(rng.random(len(x)) < 0.5)
    gain = torch.from_numpy(rng.uniform(0.8, 1.2, (len(x), 1, 1, 1))).float()
    x = x.permute(0, 3, 1, 2).float()
    x = torch.where(flip[:, None, None, None], x.flip(3), x)
    return (x * gain).clamp_(0, 255).div_(127.5).sub_(1.0)


def _lr_at(step: int, total: int, warm: int, peak: float) -> float:
    if step < warm:
        return peak * (step + 1) / warm
    return 0.5 * peak * (1 + math.cos(math.pi * (step - warm) / max(1, total - warm)))


def train_liteclip(data: CropSet, epochs: int, batch: int, lr: float, weight_decay: float,
                   seed: int = 0, cfg: LiteCLIPConfig = LiteCLIPConfig(), log=None,
                   threads: int | None = 2, **_) -> tuple:
    """Train a LiteCLIP on ``data`` (crops must be cfg.image_size square); returns
    ``(model, history)`` with history = per-epoch mean loss and final temperature.
    ``threads``: sets torch's (process-wide) thread count — fixed for determinism, and torch's
    unset default was measured 10-20x slower here; None leaves it as it is."""
    if len(data) < 2 or data.crops.shape[1:] != (cfg.image_size, cfg.image_size, 3):
        raise ValueError(f"need >= 2 crops of shape ({cfg.image_size}, {cfg.image_size}, 3), "
                         f"got {data.crops.shape}")
    if threads:
        torch.set_num_threads(threads)
    torch.manual_seed(seed)
    torch.use_deterministic_algorithms(True)
    rng = np.random.default_rng(seed)
    model = LiteCLIP(vocabulary_words(), cfg).train()
    opt = torch.optim.AdamW(model.parameters(), lr=lr, weight_decay=weight_decay)
    x_all = torch.from_numpy(data.crops)
    per_epoch = max(1, len(data) // batch)
    total, history = epochs * per_epoch, {"loss": []}
    for epoch in range(epochs):
        order = rng.permutation(len(data))
        losses = []
        for b in range(per_epoch):
            idx = order[b * batch:(b + 1) * batch]
            caps = [sample_caption(data.names[i], data.klasses[i], rng, data.colours[i]) for i in idx]
            ids = model.tokenizer(caps, warn=False)
            for grp in opt.param_groups:
                grp["lr"] = _lr_at(epoch * per_epoch + b, total, per_epoch, lr)
            loss = contrastive_loss(model.embed_images(augment(x_all[idx], rng)),
                                    model.embed_texts(ids), model.logit_scale, ids)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            losses.append(loss.item())
        history["loss"].append(float(np.mean(losses)))
        if log:
            log(f"epoch {epoch + 1}/{epochs}  loss {history['loss'][-1]:.3f}  "
                f"T {1 / model.logit_scale.exp().item():.4f}")
    history["temperature"] = float(1 / model.logit_scale.clamp(max=MAX_LOGIT_SCALE).exp().item())
    return model.eval(), history


# ----------------------------------------------------------------------------- CLI
def add_arguments(p) -> None:
    p.add_argument("--preset", choices=sorted(PRESETS), default="classroom")
    p.add_argument("--seed", type=int, default=0, help="torch / numpy seed of the training run")
    p.add_argument("--threads", type=int, default=2, help="torch threads (fixed: determinism)")
    p.add_argument("--source", choices=("synth", "drawn"), default="synth",
                   help="synth: the synthetic world's photos; drawn: cv2 shapes (smoke runs)")
    p.add_argument("--out", default=None, help="checkpoint path (default: out/liteclip.pt; with --ship the shipped asset)")
    p.add_argument("--ship", action="store_true", help="write the shipped sal_lite/assets/liteclip.pt (unless --out)")
    p.add_argument("--eval-scenes", type=int, default=4,
                   help="rendered held-out scenes (seeds EVAL_SEED0+) for the report (0: none)")


def _build(source: str, scenes: int, seed0: int, views: int | None, size: int) -> CropSet:
    from .dataset import drawn_scene, image_cropset
    if source == "synth":
        from .dataset import synthetic_cropset
        return synthetic_cropset(range(seed0, seed0 + scenes), size, views)
    rng = np.random.default_rng(seed0)
    return CropSet.concat([image_cropset(*drawn_scene(rng), size, rng if views else None,
                                         views=views or 1) for _ in range(scenes)], size)


def _report(enc, size: int, eval_scenes: int) -> dict:
    """Held-out top-1 tables (data_samples/kitti, and ``eval_scenes`` rendered EVAL seeds)."""
    from . import heldout as H
    sets = {"data_samples/kitti (seed 0)": H.sample_images()}
    if eval_scenes:
        sets[f"rendered seeds {EVAL_SEED0}+ ({eval_scenes} scenes)"] = H.rendered_images(eval_scenes)
    out = {}
    for name, images in sets.items():
        cs = H.heldout_cropsets(images, size)
        out[name] = H.accuracy_table(enc, cs)
        print(f"held-out crops, {name}:\n" + H.format_table(out[name], {m: len(c) for m, c in cs.items()}))
    return out


def train_and_save(preset: str = "classroom", seed: int = 0, threads: int = 2, source: str = "synth",
                   out: str | Path | None = None, eval_scenes: int = 4, command: str = "") -> Path:
    """Train LiteCLIP (preset of :data:`PRESETS`) and save it with its meta to ``out``
    (None: the shipped asset ``sal_lite/assets/liteclip.pt``); returns the path written."""
    from .liteclip import ASSET, LiteCLIPEncoder, save
    ensure_writable_file(out or ASSET, "--out")                   # before training
    torch.set_num_threads(threads)
    pre, cfg = PRESETS[preset], LiteCLIPConfig()
    t0, c0 = time.perf_counter(), time.process_time()
    data = _build(source, pre["scenes"], TRAIN_SEED0, pre["views"], cfg.image_size)
    t_data = time.perf_counter() - t0
    print(f"{len(data)} training crops from {pre['scenes']} scenes in {t_data:.1f} s", flush=True)
    model, hist = train_liteclip(data, seed=seed, cfg=cfg, log=lambda m: print(m, flush=True),
                                 threads=threads, **pre)
    t_train, cpu = time.perf_counter() - t0 - t_data, time.process_time() - c0
    acc = _report(LiteCLIPEncoder(model), cfg.image_size, eval_scenes) if source == "synth" else {}
    from ..data.synth.render import GENERATOR_VERSION
    meta = dict(command=command.strip(), seed=seed, preset=preset, preset_values=pre,
                threads=threads, source=source, n_train_crops=len(data),
                world=GENERATOR_VERSION, train_crops_sha256=hashlib.sha256(data.crops.tobytes()).hexdigest(),
                train_seeds=[TRAIN_SEED0, TRAIN_SEED0 + pre["scenes"] - 1], data_s=round(t_data, 1),
                train_s=round(t_train, 1), cpu_s=round(cpu, 1), history=hist, heldout_top1=acc,
                torch=str(torch.__version__), config=asdict(cfg))
    path = save(model, out or ASSET, meta)
    print(f"wrote {path} ({path.stat().st_size / 1e6:.2f} MB); data {t_data:.0f} s + training "
          f"{t_train:.0f} s wall ({cpu:.0f} s CPU) on {threads} threads, seed {seed}")
    return path


def run(args) -> int:
    cmd = "python -m sal_lite train-clip " + " ".join(sys.argv[2:] if sys.argv[1:2] == ["train-clip"] else [])
    out = args.out or (None if args.ship else "out/liteclip.pt")          # None: the shipped asset
    train_and_save(args.preset, args.seed, args.threads, args.source, out, args.eval_scenes, cmd)
    return 0

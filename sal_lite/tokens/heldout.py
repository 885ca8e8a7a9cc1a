"""Held-out crop classification: how well LiteCLIP (or CLIP) names GT regions zero-shot.

For the notebook and the training report only — the paper never classifies image
segments (App. B, "for visualisation purposes only"); it distils tokens to lidar.
Top-1 accuracy over the 19 SemanticKITTI classes, with and without prompt engineering
(App. A.3, Table A.2): class name only vs the Table E.1 prompts wrapped in templates.

Held-out sets (both disjoint from LiteCLIP's training seeds ``TRAIN_SEED0 + i``):
``data_samples/kitti`` (seed 0, the repo's shipped sample: no rendering needed) and
freshly rendered streets ``EVAL_SEED0 + i``.
"""
from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from .vocab import SEMANTIC_KITTI, TEMPLATES
from .captions import gt_regions
from .crops import CROP_MODES
from .dataset import CropSet, image_cropset, scene_images
from .zeroshot import classify, top1_accuracy


#: prompt settings of the ablation: name -> (use Table E.1 prompts, use templates)
SETTINGS: dict[str, tuple[bool, bool]] = {
    "class name only": (False, False),
    "name + templates": (False, True),
    "prompts, no templates": (True, False),
    "prompts + templates": (True, True),
}


def sample_images(seq: str | Path | None = None, camera: str = "image_2", min_area: int = 150
                  ) -> list[tuple[np.ndarray, list]]:
    """[(image (H, W, 3) uint8 RGB, GT regions)] of every scan of a synthetic sequence
    (default: the shipped KITTI-like sample)."""
    from ..data import samples
    from ..data.synth import load_gt2d
    seq = Path(seq) if seq is not None else samples.kitti_sequence()
    if not (seq / camera).is_dir():
        raise FileNotFoundError(f"{seq / camera}: no images (expected a sal_lite synth sequence)")
    out = []
    for png in sorted((seq / camera).glob("*.png")):
        sid = png.stem
        meta = json.loads((seq / "meta" / f"{sid}.json").read_text())
        image = cv2.cvtColor(cv2.imread(str(png)), cv2.COLOR_BGR2RGB)
        sem, inst = load_gt2d(seq, sid, camera)
        out.append((image, gt_regions(sem, inst, meta["instances"], min_area, image)))
    return out


def rendered_images(n_scenes: int, seed0: int | None = None) -> list[tuple[np.ndarray, list]]:
    """GT regions of ``n_scenes`` freshly rendered KITTI-rig streets (seeds EVAL_SEED0 + i)."""
    from .dataset import EVAL_SEED0
    s0 = EVAL_SEED0 if seed0 is None else seed0
    return [x for s in range(s0, s0 + n_scenes) for x in scene_images(s, "kitti", 1.0, 150)]


def heldout_cropsets(images: list, size: int, modes=CROP_MODES) -> dict[str, CropSet]:
    """mode -> one crop per GT region of the 19 classes (OOV objects left out)."""
    out = {}
    for mode in modes:
        cs = CropSet.concat([image_cropset(img, [r for r in regs if r[2]], size, None, mode=mode)
                             for img, regs in images], size)
        out[mode] = cs
    return out


def crop_accuracy(encoder, crops: CropSet, prompts: bool, templates: bool,
                  tokens: np.ndarray | None = None) -> float:
    """Top-1 accuracy of zero-shot crop classification over the 19 SemanticKITTI classes
    (``tokens``: the crops' image tokens if already computed)."""
    vocab = SEMANTIC_KITTI if prompts else {c: (c,) for c in SEMANTIC_KITTI}
    tokens = encoder.encode_image(list(crops.crops)) if tokens is None else tokens
    pred = classify(encoder, tokens, vocab, TEMPLATES if templates else None)
    return top1_accuracy(pred, crops.class_index())


def accuracy_table(encoder, cropsets: dict[str, CropSet]) -> dict[str, dict[str, float]]:
    """mode -> setting (:data:`SETTINGS`) -> top-1 accuracy (fraction)."""
    out = {}
    for mode, cs in cropsets.items():
        tokens = encoder.encode_image(list(cs.crops))
        out[mode] = {name: crop_accuracy(encoder, cs, *flags, tokens=tokens)
                     for name, flags in SETTINGS.items()}
    return out


def format_table(table: dict[str, dict[str, float]], n: dict[str, int] | None = None) -> str:
    """Rows = prompt settings, columns = crop modes, values in % rounded to 0.1."""
    modes = list(table)
    head = f"{'prompt setting':<24}" + "".join(f"{'crop ' + m:>12}" for m in modes)
    rows = [f"{s:<24}" + "".join(f"{100 * table[m][s]:>11.1f}%" for m in modes) for s in SETTINGS]
    tail = [f"({', '.join(f'{m}: {n[m]} crops' for m in modes)})"] if n else []
    return "\n".join([head] + rows + tail)

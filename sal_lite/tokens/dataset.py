"""Captioned crop sets for LiteCLIP: training pairs and held-out evaluation crops.

docs/design.md §5: LiteCLIP learns from synthetic *photos* only (the role CLIP's web data plays);
it never sees lidar or lidar labels. Regions come from the world's 2D ground truth
(:func:`sal_lite.tokens.captions.gt_regions`); crops are made by the same
:func:`sal_lite.tokens.crops.mask_crop` that makes per-mask tokens in the pipeline.

Seeds (disjoint from every sample used elsewhere in sal_lite, whose scenes use seeds
< 10 000): training scenes ``TRAIN_SEED0 + i``, held-out evaluation scenes ``EVAL_SEED0 + i``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from ..data.labels import CLASS_NAMES
from .captions import gt_regions
from .crops import CROP_MODES, mask_crop

TRAIN_SEED0 = 10_000   # LiteCLIP training scenes: 10 000, 10 001, ...
EVAL_SEED0 = 20_000    # held-out evaluation scenes: 20 000, 20 001, ...


@dataclass
class CropSet:
    """N crops (N, S, S, 3) uint8 RGB with region name, SemanticKITTI class (or None for
    out-of-vocabulary objects) and colour word (or None) per crop."""

    crops: np.ndarray
    names: list[str] = field(default_factory=list)
    klasses: list[str | None] = field(default_factory=list)
    colours: list[str | None] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.crops)

    def class_index(self) -> np.ndarray:
        """(N,) int64 index into CLASS_NAMES (-1 for out-of-vocabulary crops)."""
        return np.array([CLASS_NAMES.index(k) if k else -1 for k in self.klasses], np.int64)

    @staticmethod
    def concat(sets: list["CropSet"], size: int) -> "CropSet":
        sets = [s for s in sets if len(s)]
        if not sets:
            return CropSet(np.zeros((0, size, size, 3), np.uint8))
        return CropSet(np.concatenate([s.crops for s in sets]), sum([s.names for s in sets], []),
                       sum([s.klasses for s in sets], []), sum([s.colours for s in sets], []))


def image_cropset(image: np.ndarray, regions: list, size: int, rng: np.random.Generator | None,
                  views: int = 1, mode: str = "dim") -> CropSet:
    """Crops of ``regions`` ([(record, name, class, colour)]) of ``image`` (H, W, 3) uint8.

    With ``rng`` (training): ``views`` crops per region, each with a random context margin
    in [0.05, 0.5] and a random mode (dim / keep). Without (evaluation): one crop per region
    in ``mode`` with the default margin. Crops are resized to (size, size) (area filter).
    """
    crops, names, klasses, colours = [], [], [], []
    for rec, name, klass, colour in regions:
        for _ in range(views if rng is not None else 1):
            if rng is None:
                crop = mask_crop(image, rec, mode)
            else:
                crop = mask_crop(image, rec, CROP_MODES[rng.integers(2)], rng.uniform(0.05, 0.5))
            crops.append(cv2.resize(crop, (size, size), interpolation=cv2.INTER_AREA))
            names.append(name); klasses.append(klass); colours.append(colour)
    arr = np.stack(crops) if crops else np.zeros((0, size, size, 3), np.uint8)
    return CropSet(arr, names, klasses, colours)


def scene_images(seed: int, rig: str = "kitti", image_scale: float = 1.0, min_area: int = 150
                 ) -> list[tuple[np.ndarray, list]]:
    """[(image (H, W, 3) uint8, GT regions)] of every camera of scan 0 of synthetic street ``seed``
    (:func:`sal_lite.data.synth.render_frame_gt`; the lidar is cast coarsely, it is not used)."""
    from ..data.synth import render_frame_gt
    frame, gt2d = render_frame_gt(rig=rig, seed=seed, scan_index=0, azimuth_steps=32,
                                  image_scale=image_scale)
    out = []
    for cam in frame.cameras:
        sem, inst = gt2d[cam.name]
        out.append((cam.image, gt_regions(sem, inst, frame.meta["instances"], min_area, cam.image)))
    return out


def synthetic_cropset(seeds, size: int, views: int | None, rig: str | None = None,
                      image_scale: float | None = None, mode: str = "dim") -> CropSet:
    """Crops of the GT regions of the synthetic streets ``seeds``. Training (``views`` given):
    the six-camera "nuscenes" rig at image scale 0.6 (more viewpoints per render), ``views``
    random crops per region; evaluation (``views=None``): the "kitti" rig at full scale, one
    crop per region in ``mode``."""
    train = views is not None
    rig = rig or ("nuscenes" if train else "kitti")
    scale = image_scale or (0.6 if train else 1.0)
    rng = np.random.default_rng(int(seeds[0])) if train else None
    sets = [image_cropset(img, regs, size, rng, views or 1, mode)
            for s in seeds for img, regs in scene_images(int(s), rig, scale, int(150 * scale ** 2))]
    return CropSet.concat(sets, size)


def drawn_scene(rng: np.random.Generator, size: tuple[int, int] = (160, 240)):
    """A tiny cv2-drawn street for smoke tests: (image (H, W, 3) uint8, regions).

    Road (grey lower band), building (brown block), vegetation (green disc), car (red or
    blue rectangle) and pole (thin dark bar), each a region ``(record, name, class, colour)``.
    """
    from .crops import record_from_mask
    H, W = size
    img = np.full((H, W, 3), (135, 180, 230), np.uint8)            # sky
    layers = {"road": np.zeros((H, W), np.uint8)}
    layers["road"][int(H * rng.uniform(0.6, 0.75)):] = 1
    shapes = [("building", (150, 100, 60)), ("vegetation", (40, 150, 40)),
              ("car", None), ("pole", (40, 40, 40))]
    for name, col in shapes:
        m = np.zeros((H, W), np.uint8)
        x, y = int(rng.uniform(0.05, 0.7) * W), int(rng.uniform(0.1, 0.5) * H)
        if name == "building":
            cv2.rectangle(m, (x, y), (x + int(W * 0.25), int(H * 0.65)), 1, -1)
        elif name == "vegetation":
            cv2.circle(m, (x, y), int(H * rng.uniform(0.1, 0.2)), 1, -1)
        elif name == "car":
            cv2.rectangle(m, (x, int(H * 0.55)), (x + int(W * 0.2), int(H * 0.72)), 1, -1)
        else:
            cv2.rectangle(m, (x, y), (x + 3, int(H * 0.7)), 1, -1)
        layers[name] = m
    colours = {"road": (90, 90, 95)}
    cname = ("red", (200, 30, 30)) if rng.random() < 0.5 else ("blue", (30, 50, 200))
    regions, claimed = [], np.zeros((H, W), bool)
    for name in ["pole", "car", "vegetation", "building", "road"]:   # front to back
        seg = layers[name].astype(bool) & ~claimed
        col = cname[1] if name == "car" else colours.get(name) or dict(shapes)[name]
        img[seg & ~claimed] = np.clip(np.array(col) + rng.normal(0, 8, (seg.sum(), 3)), 0, 255)
        claimed |= seg
        if seg.sum() >= 20:
            regions.append((record_from_mask(seg), name, name, cname[0] if name == "car" else None))
    return img, regions

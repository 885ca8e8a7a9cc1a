"""LiteSAM's training data: synthetic street images and nested class-agnostic 2D masks.

Part of the offline stand-in for SAM (paper §3.2, Alg. 1 L6; docs/design.md §5). SAM was
trained on SA-1B: images and class-agnostic masks at several granularities, no class
names. LiteSAM gets the same kind of supervision from the synthetic world, and only
that: **images and their 2D masks**, never lidar, never a class id, from streets whose
seeds (:data:`TRAIN_SEED0` + i) no sample, test, benchmark or evaluation uses.

For every pixel three nested ids (:func:`nested_targets`), the three answers SAM gives
to one click (its "multimask" sub-part / part / whole ambiguity, SAM §3):

* **whole**: the object instance (things *and* objects outside the dataset vocabulary:
  trash bins, hydrants, benches, ...; the renderer's instance buffer), or a connected
  stuff region: one building with its windows and door, one tree canopy, one fence, one
  pole with its sign (the mesh's *group* buffer), or a connected stretch of one ground
  surface or of sky (label buffer, 4-connected components);
* **part**: the primitive of the mesh the pixel sees (a car's body, cabin, a wheel; a
  window; a trunk), inside its whole;
* **sub-part**: a SLIC superpixel (:mod:`.superpixels`) inside its part.

Sizes: the model works at half the camera resolution (:data:`WORK_SCALE`); images are
rendered at full resolution and reduced with area averaging, exactly as
:func:`sal_lite.masks.litesam.prepare_image` reduces a real input; id maps are reduced
by taking every second pixel (nearest). Label ids are used only to tell regions apart,
never stored.
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy import ndimage

from .superpixels import slic, to_lab

TRAIN_SEED0 = 30_000   # LiteSAM training streets: 30 000, 30 001, ... (disjoint from all others)
EVAL_SEED0 = 40_000    # held-out streets of `bench masks`: 40 000, 40 001, ...
WORK_SCALE = 0.5       # the network sees images at half resolution (see litesam.prepare_image)
LEVELS = ("sub-part", "part", "whole")


def _relabel(key: np.ndarray) -> np.ndarray:
    """(H, W) int64 keys -> (H, W) int32 consecutive ids >= 1 (same key, same id)."""
    _, inv = np.unique(key, return_inverse=True)
    return (inv.reshape(key.shape) + 1).astype(np.int32)


def _components(ids: np.ndarray) -> np.ndarray:
    """Split every id of (H, W) int32 ``ids`` into its 4-connected components: new ids >= 1."""
    out = np.zeros(ids.shape, np.int32)
    nxt = 1
    for k, sl in enumerate(ndimage.find_objects(ids), start=1):
        if sl is None:
            continue
        m = ids[sl] == k
        lab, n = ndimage.label(m)
        out[sl][m] = lab[m] + (nxt - 1)
        nxt += n
    return out


def nested_targets(sem: np.ndarray, inst: np.ndarray, part: np.ndarray, group: np.ndarray,
                   image: np.ndarray, n_superpixels: int = 600) -> np.ndarray:
    """(3, H, W) int32 ids per pixel: sub-part, part, whole (see the module docstring).

    ``sem`` / ``inst`` (H, W) uint16 label and instance buffers, ``part`` / ``group`` (H, W)
    uint32 mesh buffers (:func:`sal_lite.data.synth.render.render_camera_views`), ``image``
    (H, W, 3) uint8 RGB of the same size (for the superpixels). Ids are >= 1 and unique
    within their level; a part never crosses a whole, a sub-part never crosses a part.
    """
    sem, inst = sem.astype(np.int64), inst.astype(np.int64)
    thing = inst > 0
    # whole: instance for objects; (group, label) for structures; label for ground and sky,
    # then connected components for everything that is not an object instance
    key = np.where(thing, inst, np.where(group > 0, (group.astype(np.int64) << 16) | sem, sem))
    key = np.where(thing, key, key + (1 << 48))            # objects and stuff never share a key
    stuff_cc = _components(_relabel(np.where(thing, -1, key)))
    whole = _relabel(np.where(thing, key, -stuff_cc.astype(np.int64)))
    part_id = _relabel((whole.astype(np.int64) << 32) | part.astype(np.int64))
    sp = slic(to_lab(image, 1.0), n_superpixels, 10.0, 3)
    sub = _relabel((part_id.astype(np.int64) << 24) | sp.astype(np.int64))
    return np.stack([sub, part_id, whole])


def reduce_view(image: np.ndarray, bufs: dict[str, np.ndarray], scale: float = WORK_SCALE):
    """Full-resolution view -> working size: image by area averaging, buffers by nearest."""
    H, W = image.shape[:2]
    w, h = int(round(W * scale)), int(round(H * scale))
    img = cv2.resize(image, (w, h), interpolation=cv2.INTER_AREA)
    ys = np.minimum(((np.arange(h) + 0.5) / scale).astype(int), H - 1)
    xs = np.minimum(((np.arange(w) + 0.5) / scale).astype(int), W - 1)
    return img, {k: v[ys][:, xs] for k, v in bufs.items()}


@dataclass
class MaskSet:
    """Training images at working size and their nested ids.

    ``images``: list of (h, w, 3) uint8 RGB; ``targets``: list of (3, h, w) int32
    (sub-part, part, whole ids, :func:`nested_targets`); ``sources``: (rig, seed, scan,
    camera) of each image.
    """

    images: list = field(default_factory=list)
    targets: list = field(default_factory=list)
    sources: list = field(default_factory=list)

    def fingerprint(self) -> str:
        """sha256 (16 hex) over every image and target: the same data, the same string."""
        h = hashlib.sha256()
        for im, t in zip(self.images, self.targets):
            h.update(np.ascontiguousarray(im).tobytes())
            h.update(np.ascontiguousarray(t).tobytes())
        return h.hexdigest()[:16]

    def __len__(self) -> int:
        return len(self.images)


def _render_one(job: tuple) -> list[tuple]:
    """One scan's views -> [(source, image, targets)] at working size (picklable for a Pool)."""
    from ..data.synth.render import render_camera_views

    rig, seed, scan, n_sp = job
    out = []
    for v in render_camera_views(rig, seed, scan):
        img, b = reduce_view(v["image"], {k: v[k] for k in ("sem", "inst", "part", "group")})
        out.append(((rig, seed, scan, v["name"]), img, nested_targets(b["sem"], b["inst"], b["part"],
                                                                       b["group"], img, n_sp)))
    return out


def scan_jobs(streets: int, scans_per_street: int, seed0: int, rigs=("kitti", "nuscenes"),
              scan_step: int = 8, n_superpixels: int = 600) -> list[tuple]:
    """(rig, seed, scan, n_superpixels) jobs: street i uses seed ``seed0 + i`` and, alternately,
    the KITTI-like or the six-camera rig; scans ``0, scan_step, 2·scan_step, ...`` (40 m apart)."""
    return [(rigs[i % len(rigs)], seed0 + i, k * scan_step, n_superpixels)
            for i in range(streets) for k in range(scans_per_street)]


def build_maskset(jobs: list[tuple], workers: int = 1, progress: bool = False) -> MaskSet:
    """Render every job's views and their targets (in ``workers`` processes; same output either way)."""
    it = map(_render_one, jobs)
    pool = None
    if workers > 1:
        import multiprocessing as mp
        pool = mp.get_context("spawn").Pool(workers)
        it = pool.imap(_render_one, jobs)
    if progress:
        from tqdm import tqdm
        it = tqdm(it, total=len(jobs), desc="render LiteSAM data", unit="scan")
    data = MaskSet()
    try:
        for views in it:
            for src, img, t in views:
                data.sources.append(src)
                data.images.append(img)
                data.targets.append(t)
    finally:
        if pool is not None:
            pool.close()
            pool.join()
    return data

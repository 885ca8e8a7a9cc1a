"""Training augmentations for partial labels (paper §3.4 "How to train with partial labels?",
App. A.4 "FrankenFrustum").

* :func:`remove_unlabelled` — drop unlabelled points (otherwise L_obj teaches the model to
  ignore them).
* :func:`unlabel_non_targets` — segments that will not be targets (too small, or beyond the
  ``max_targets`` largest) become unlabelled, so they are removed with the unlabelled points
  instead of staying in the cloud as points every mask must reject.
* :func:`standard_augment` — rotation about z, x/y flips, isotropic scaling, translation.
* :func:`frankenfrustum` — replicate the labelled frustum around the vertical axis until the
  cloud covers 360°; copies are the same scan or, with ``mix``, other scans. Each copy keeps
  its labels and tokens under fresh instance ids; the last copy is cropped at the seam so
  copies never overlap.
"""
from __future__ import annotations

import numpy as np
import torch

from .data import Sample, compact_ids
from .losses import target_segments

TWO_PI = 2 * np.pi


def remove_unlabelled(s: Sample) -> Sample:
    """Keep only points with instance > 0 (ids stay contiguous after :func:`compact_ids`)."""
    keep = s.instance > 0
    inst, tok = compact_ids(s.instance[keep], s.tokens)
    return Sample(s.points[keep], inst, tok, s.scan_id, s.partial)


def unlabel_non_targets(s: Sample, min_points: int = 0, max_targets: int = 0) -> Sample:
    """Segments that are no target of the loss (:func:`sal_lite.model.losses.target_segments`:
    fewer than ``min_points`` points, or with ``max_targets`` > 0 beyond the largest ``max_targets``)
    get id 0; ids and tokens compacted. The loss's own selection, applied to the cloud."""
    k = int(s.instance.max()) if len(s.instance) else 0
    if k == 0:
        return s
    size = torch.from_numpy(np.bincount(s.instance, minlength=k + 1)[1:])
    keep = target_segments(size, min_points, max_targets).numpy()
    if keep.all():
        return s
    inst = np.where(keep[np.maximum(s.instance, 1) - 1] & (s.instance > 0), s.instance, 0)
    inst, tok = compact_ids(inst, s.tokens)
    return Sample(s.points, inst, tok, s.scan_id, s.partial)


def rotate_z(points: np.ndarray, angle: float) -> np.ndarray:
    """(N, 4) points rotated by ``angle`` radians about the lidar z axis (copy)."""
    c, s = np.cos(angle), np.sin(angle)
    out = points.copy()
    out[:, 0] = c * points[:, 0] - s * points[:, 1]
    out[:, 1] = s * points[:, 0] + c * points[:, 1]
    return out


def standard_augment(s: Sample, rng: np.random.Generator, rot: bool = True, flip: bool = True,
                     scale: tuple = (0.95, 1.05), translate: float = 0.2) -> Sample:
    """Random rotation about z (uniform), x / y flips (p = 0.5 each), isotropic scale
    (uniform in ``scale``) and xyz translation (normal, std ``translate`` metres). Labels unchanged."""
    p = rotate_z(s.points, rng.uniform(0, TWO_PI)) if rot else s.points.copy()
    if flip:
        for axis in (0, 1):
            if rng.random() < 0.5:
                p[:, axis] = -p[:, axis]
    p[:, :3] *= rng.uniform(*scale)
    p[:, :3] += rng.normal(0, translate, 3) if translate > 0 else 0
    return Sample(p.astype(np.float32), s.instance, s.tokens, s.scan_id, s.partial)


def azimuth_extent(xyz: np.ndarray) -> tuple[float, float]:
    """Angular sector covered by points: (start angle, width), radians, start in (-π, π].

    Measured about the circular mean direction, so a frustum straddling ±π works.
    """
    az = np.arctan2(xyz[:, 1], xyz[:, 0])
    centre = np.arctan2(np.sin(az).mean(), np.cos(az).mean())
    rel = np.angle(np.exp(1j * (az - centre)))                          # (-π, π]
    return float(centre + rel.min()), float(rel.max() - rel.min())


def _in_sector(p: np.ndarray, at: float, width: float) -> np.ndarray:
    """(N,) bool: which points of ``p`` (N, ≥2) lie in the azimuth sector ``at`` .. ``at + width`` radians."""
    return np.mod(np.arctan2(p[:, 1], p[:, 0]) - at + 1e-9, TWO_PI) < width


def _place(s: Sample, at: float, room: float) -> tuple[Sample, float]:
    """Rotate ``s`` so its sector starts at angle ``at``; crop to ``room`` radians."""
    start, width = azimuth_extent(s.points)
    p = rotate_z(s.points, at - start)
    keep = _in_sector(p, at, room) if width > room else np.ones(len(p), bool)
    return Sample(p[keep], s.instance[keep], s.tokens, s.scan_id, s.partial), min(width, room)


def concat_samples(parts: list[Sample]) -> Sample:
    """Concatenate samples, offsetting instance ids so every part's instances stay distinct."""
    pts, inst, toks, offset = [], [], [], 0
    for s in parts:
        pts.append(s.points)
        inst.append(np.where(s.instance > 0, s.instance + offset, 0))
        k = int(s.instance.max()) if len(s.instance) else 0
        offset += k
        if s.tokens is not None:
            toks.append(s.tokens[:k] if len(s.tokens) >= k else s.tokens)
    tokens = np.concatenate(toks) if toks and len(toks) == len(parts) else None
    i, t = compact_ids(np.concatenate(inst), tokens)
    return Sample(np.concatenate(pts), i, t, parts[0].scan_id, False)


def frankenfrustum(base: Sample, rng: np.random.Generator, pool: list[Sample] | None = None,
                   mix: bool = False, max_copies: int = 16) -> Sample:
    """FrankenFrustum (App. A.4): tile labelled frusta around z until 360° are covered.

    base: a sample with unlabelled points already removed. pool: candidate samples for "mix"
    (copies drawn uniformly from it, their unlabelled points removed); without ``mix`` every
    copy is ``base``. Copies are
    placed edge to edge counter-clockwise from ``base``'s sector; the last is cropped.
    A base already covering ≥ 270° (or with < 2 points) is returned unchanged.
    """
    if len(base.points) < 2:
        return base
    start, width = azimuth_extent(base.points)
    if width >= 1.5 * np.pi or width <= 1e-3:
        return base
    parts, cursor = [base], width
    while cursor < TWO_PI - 1e-6 and len(parts) < max_copies:
        src = pool[rng.integers(len(pool))] if mix and pool else base
        if (src.instance == 0).any():
            src = remove_unlabelled(src)
        if len(src.points) < 2 or azimuth_extent(src.points)[1] <= 1e-3:
            break
        placed, used = _place(src, start + cursor, TWO_PI - cursor)
        parts.append(placed)
        cursor += used
    return concat_samples(parts)


def sector_coverage(xyz: np.ndarray, n_sectors: int = 36, min_points: int = 1) -> np.ndarray:
    """(n_sectors,) bool: which equal azimuth sectors about z (sector 0 starts at -π) hold at
    least ``min_points`` points of ``xyz`` (N, ≥2) lidar frame, metres."""
    az = np.arctan2(np.asarray(xyz)[:, 1], np.asarray(xyz)[:, 0])
    idx = np.clip(((az + np.pi) / TWO_PI * n_sectors).astype(int), 0, n_sectors - 1)
    return np.bincount(idx, minlength=n_sectors) >= min_points

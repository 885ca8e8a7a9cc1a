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


def merge_small_segments(s: Sample, min_points: int) -> Sample:
    """Segments of fewer than ``min_points`` points become one segment (the last id), its token the
    normalised mean of theirs: an experiment (``TrainConfig.small_as_one``) — the pieces a teacher
    leaves (a tree cut below the target minimum) stay a target as one "rest" segment, so other masks
    learn to stop at them. Unchanged when fewer than two segments are that small."""
    k = int(s.instance.max()) if len(s.instance) else 0
    if k == 0:
        return s
    size = np.bincount(s.instance, minlength=k + 1)[1:]
    small = np.flatnonzero((size > 0) & (size < min_points)) + 1
    if len(small) < 2:
        return s
    inst = np.where(np.isin(s.instance, small), k + 1, s.instance)
    tok = s.tokens
    if tok is not None:
        m = tok[small - 1].mean(0)
        tok = np.concatenate([tok[:k], (m / max(np.linalg.norm(m), 1e-12))[None].astype(tok.dtype)])
    inst, tok = compact_ids(inst, tok)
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


def shift_inward(s: Sample, at: float, width: float, near_quantile: float = 0.01) -> Sample:
    """Slide a placed copy (sector ``at`` .. ``at + width`` radians) toward the sensor along the
    sector's bisector by its near range (the ``near_quantile`` of its points' horizontal range:
    where the camera's view of the ground begins, 4-7 m for the KITTI-like rig), then keep the points
    inside the sector again. The stitched cloud then holds labelled points down to the sensor, where
    a real 360° scan has half its points (within 8 m), instead of an empty ring. Heights unchanged; an
    experiment (``TrainConfig.franken_inward``; not in the paper)."""
    if len(s.points) < 2:
        return s
    r0 = float(np.quantile(np.hypot(s.points[:, 0], s.points[:, 1]), near_quantile))
    c = at + width / 2
    p = s.points.copy()
    p[:, 0] -= r0 * np.cos(c)
    p[:, 1] -= r0 * np.sin(c)
    keep = _in_sector(p, at, width)
    return Sample(p[keep], s.instance[keep], s.tokens, s.scan_id, s.partial)


def concat_samples(parts: list[Sample], shared=()) -> Sample:
    """Concatenate samples, offsetting instance ids so every part's instances stay distinct —
    except ids in ``shared``, which in every part keep the first part's id (one instance across
    the parts; for copies of one scan)."""
    pts, inst, toks, offset = [], [], [], 0
    shared = np.asarray(sorted(shared), np.int64)
    for j, s in enumerate(parts):
        pts.append(s.points)
        keep = np.isin(s.instance, shared) if j and len(shared) else np.zeros(len(s.instance), bool)
        inst.append(np.where(s.instance > 0, np.where(keep, s.instance, s.instance + offset), 0))
        offset += int(s.instance.max()) if len(s.instance) else 0
        k = int(s.instance.max()) if len(s.instance) else 0
        if s.tokens is not None:
            toks.append(s.tokens[:k] if len(s.tokens) >= k else s.tokens)
    tokens = np.concatenate(toks) if toks and len(toks) == len(parts) else None
    i, t = compact_ids(np.concatenate(inst), tokens)
    return Sample(np.concatenate(pts), i, t, parts[0].scan_id, False)


def wide_segments(s: Sample, share: float) -> set[int]:
    """Ids of the segments of ``s`` whose azimuth width is at least ``share`` of the width of all
    its labelled points (a road or a row of facades crossing the whole frustum; a car does not)."""
    lab = s.instance > 0
    if share <= 0 or not lab.any():
        return set()
    full = azimuth_extent(s.points[lab])[1]
    return {int(i) for i in np.unique(s.instance[lab])
            if (s.instance == i).sum() >= 2 and azimuth_extent(s.points[s.instance == i])[1] >= share * full}


def frankenfrustum(base: Sample, rng: np.random.Generator, pool: list[Sample] | None = None,
                   mix: bool = False, max_copies: int = 16, join_wide: float = 0.0,
                   inward: float = 0.0) -> Sample:
    """FrankenFrustum (App. A.4): tile labelled frusta around z until 360° are covered.

    base: a sample with unlabelled points already removed. pool: candidate samples for "mix"
    (copies drawn uniformly from it, their unlabelled points removed); without ``mix`` every
    copy is ``base``. Copies are
    placed edge to edge counter-clockwise from ``base``'s sector; the last is cropped.
    A base already covering ≥ 270° (or with < 2 points) is returned unchanged. ``join_wide`` > 0
    (an experiment, off in the presets): without ``mix``, a segment at least that share of the
    frustum wide keeps one id in every copy, so a road continues around the stitched cloud
    instead of ending at each seam. ``inward`` > 0 (an experiment, off in the presets): with that
    probability per copy (``base`` included) the copy slides toward the sensor (:func:`shift_inward`).
    """
    if len(base.points) < 2:
        return base
    start, width = azimuth_extent(base.points)
    if width >= 1.5 * np.pi or width <= 1e-3:
        return base
    first = shift_inward(base, start, width) if inward > 0 and rng.random() < inward else base
    parts, cursor = [first], width
    while cursor < TWO_PI - 1e-6 and len(parts) < max_copies:
        src = pool[rng.integers(len(pool))] if mix and pool else base
        if (src.instance == 0).any():
            src = remove_unlabelled(src)
        if len(src.points) < 2 or azimuth_extent(src.points)[1] <= 1e-3:
            break
        placed, used = _place(src, start + cursor, TWO_PI - cursor)
        if inward > 0 and rng.random() < inward:
            placed = shift_inward(placed, start + cursor, used)
        parts.append(placed)
        cursor += used
    return concat_samples(parts, wide_segments(base, join_wide) if join_wide > 0 and not mix else ())


def _to_bisector(s: Sample, start: float, width: float) -> Sample:
    """``s``, whose sector is ``start`` .. ``start + width`` radians, rotated about z so the sector's
    bisector points along +x (copy)."""
    return Sample(rotate_z(s.points, -(start + width / 2)), s.instance, s.tokens, s.scan_id, s.partial)


def frankenslide(base: Sample, rng: np.random.Generator, pool: list[Sample] | None = None, mix: bool = False,
                 slide: tuple = (4.0, 12.0), cut: float = 2.0) -> Sample:
    """A 360° training cloud from two frusta by sliding instead of rotating (an experiment,
    ``TrainConfig.franken_slide``; not in the paper). The frustum looks along the street, so the
    strips of a street (road, kerb, sidewalk, terrain, facades) run radially through it; rotated copies
    keep them radial, while beside a real sensor they run tangentially. Here ``base`` is turned to face
    +x and slid back by d ~ U(``slide``) metres: the sensor then stands inside the scene the camera saw,
    with the street's strips passing beside it as in a real scan; it keeps x ≥ c (c ~ U(±``cut``)).
    The half x < c is a second frustum (``base``, or with ``mix`` a scan of ``pool``) turned to face
    +x, mirrored to face −x (the right side stays right, as behind a real car) and slid forward by its
    own d. Heights unchanged (a flat street). Labels and tokens as :func:`frankenfrustum` (fresh ids per
    half). A base already covering ≥ 270° (or with < 2 points) is returned unchanged."""
    if len(base.points) < 2:
        return base
    start, width = azimuth_extent(base.points)
    if width >= 1.5 * np.pi or width <= 1e-3:
        return base
    src = pool[rng.integers(len(pool))] if mix and pool else base
    if (src.instance == 0).any():
        src = remove_unlabelled(src)
    if len(src.points) < 2:
        return base
    c = rng.uniform(-cut, cut)
    front = _to_bisector(base, start, width)
    front.points[:, 0] -= rng.uniform(*slide)
    back = _to_bisector(src, *azimuth_extent(src.points))
    back.points[:, 0] = rng.uniform(*slide) - back.points[:, 0]         # mirrored (x -> -x), slid forward
    keep_f, keep_b = front.points[:, 0] >= c, back.points[:, 0] < c
    parts = [Sample(h.points[k], h.instance[k], h.tokens, h.scan_id, h.partial)
             for h, k in ((front, keep_f), (back, keep_b))]
    out = concat_samples(parts)
    return Sample(rotate_z(out.points, start + width / 2), out.instance, out.tokens, out.scan_id, False)


def sector_coverage(xyz: np.ndarray, n_sectors: int = 36, min_points: int = 1) -> np.ndarray:
    """(n_sectors,) bool: which equal azimuth sectors about z (sector 0 starts at -π) hold at
    least ``min_points`` points of ``xyz`` (N, ≥2) lidar frame, metres."""
    az = np.arctan2(np.asarray(xyz)[:, 1], np.asarray(xyz)[:, 0])
    idx = np.clip(((az + np.pi) / TWO_PI * n_sectors).astype(int), 0, n_sectors - 1)
    return np.bincount(idx, minlength=n_sectors) >= min_points

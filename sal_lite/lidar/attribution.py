"""Where does a point in view lose its label? A diagnostic of the pseudo-label engine (ours, not in
the paper; issue #40).

:func:`trace_scan` runs :func:`sal_lite.lidar.engine.pseudo_label_scan` with its ``trace`` (the result
is the engine's, unchanged) and :func:`attribute` gives every point in view one **cause**, read in the
order of the engine's stages:

* ``kept`` — the point ends in a segment whose majority class (over the segment's points in view) is
  its own: not lost;
* ``no_mask`` — no flattened image mask covers its pixel (the 2D masks);
* ``small_mask`` — a mask covers its pixel but has fewer than ``min_points`` lidar points (the size
  filter of the unprojection);
* ``ground`` — it reached a lidar mask, then the DBSCAN step left it in no segment, and the ground
  removal had marked it ground (the pool holds non-ground points only: a replaced mask loses them);
* ``dbscan`` — the same, off the ground: the mask's best cluster did not hold it;
* ``pixel_class`` — it ends in a segment of another class, and it projects onto a pixel that the 2D
  ground truth gives another class (only where that is known, e.g. rendered streets): the lidar sees
  it where the camera sees something else (parallax, occlusion, calibration or motion);
* ``mask_class`` — it ends in a segment of another class, and already every lidar mask it reached had
  another majority class (the 2D mask took it into another object's mask);
* ``refine_class`` — it ends in a segment of another class although a lidar mask of its own class held
  it (or none did): the DBSCAN step (a replacing cluster, or the priority of clusters over masks) put
  it there;
* ``fusion_class`` — after the DBSCAN step its mask was still of its class; the cross-camera fusion
  (or the final overlap resolution) made it another.

Majority classes come from the GT classes of the points (0 = unlabelled ignored; ties: the lower
class). :func:`attribution_counts` sums the causes per class; the share ``kept`` of a stuff class is
the issue's *in-view stuff coverage*. The measurement on streets is
:func:`sal_lite.experiments.stuff_attribution.attribution_on_streets`.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from .unproject import ids_to_masks

CAUSES = ("kept", "no_mask", "small_mask", "ground", "dbscan", "pixel_class", "mask_class", "refine_class",
          "fusion_class")
#: what each cause says, for tables and figures
CAUSE_TEXT = {
    "kept": "in a segment of its class",
    "no_mask": "no 2D mask covers its pixel",
    "small_mask": "its mask has < min_points lidar points",
    "ground": "DBSCAN step left it unlabelled (ground point)",
    "dbscan": "DBSCAN step left it unlabelled (off the ground)",
    "pixel_class": "it projects onto another class's pixels",
    "mask_class": "its 2D mask is of another class",
    "refine_class": "DBSCAN step put it in another class's segment",
    "fusion_class": "fusion put it in another class's segment",
}


def trace_scan(frame, stages, config=None, **kw):
    """(PseudoLabel, trace) of one scan: the engine's result and what each stage did to each point
    (``kw``: :func:`sal_lite.lidar.engine.pseudo_label_scan`'s ``sequence`` and ``cache``)."""
    from .engine import pseudo_label_scan
    trace: dict = {}
    return pseudo_label_scan(frame, stages, config, trace=trace, **kw), trace


def mask_majority(masks: Sequence[np.ndarray], sem: np.ndarray, n_classes: int = 20,
                  valid: np.ndarray | None = None) -> np.ndarray:
    """(M,) majority GT class of each mask (index arrays into the scan) over its ``valid`` points with
    class > 0; 0 for a mask with none. Ties go to the lower class."""
    sem = np.asarray(sem, np.int64)
    out = np.zeros(len(masks), np.int64)
    if not len(masks):
        return out
    idx = np.concatenate([np.asarray(m, np.int64) for m in masks])
    row = np.repeat(np.arange(len(masks)), [len(m) for m in masks])
    ok = sem[idx] > 0
    if valid is not None:
        ok &= np.asarray(valid, bool)[idx]
    votes = np.bincount(row[ok] * n_classes + sem[idx[ok]], minlength=len(masks) * n_classes)
    votes = votes.reshape(len(masks), n_classes)
    out[:] = np.where(votes.max(1) > 0, votes.argmax(1), 0)
    return out


def _in_own_class(masks: Sequence[np.ndarray], sem: np.ndarray, valid: np.ndarray, n_classes: int
                  ) -> tuple[np.ndarray, np.ndarray]:
    """(member (N,) bool: in any of the masks; own (N,) bool: in one whose majority is the point's class)."""
    n = len(sem)
    member, own = np.zeros(n, bool), np.zeros(n, bool)
    maj = mask_majority(masks, sem, n_classes, valid)
    for m, c in zip(masks, maj):
        m = np.asarray(m, np.int64)
        member[m] = True
        own[m[sem[m] == c]] = True
    return member, own


def attribute(instance: np.ndarray, trace: dict, sem: np.ndarray, in_view: np.ndarray,
              pixel_class: np.ndarray | None = None, n_classes: int = 20) -> np.ndarray:
    """(N,) int8 index into :data:`CAUSES` of each point in view with a GT class (> 0); -1 elsewhere.

    instance: the engine's (N,) ids; trace: what :func:`trace_scan` returns with it; sem: (N,) GT
    learning classes; in_view: (N,) bool, the points in at least one camera (the frustum);
    pixel_class: (N,) the 2D GT class of the pixel each point projects to, -1 where not known (None:
    nowhere; the cause ``pixel_class`` is then never given)."""
    sem, in_view = np.asarray(sem, np.int64), np.asarray(in_view, bool)
    instance = np.asarray(instance, np.int64)
    n = len(sem)
    if instance.shape != (n,) or in_view.shape != (n,):
        raise ValueError(f"attribute: instance {instance.shape}, sem {sem.shape} and in_view {in_view.shape} "
                         f"must all be (N,)")
    cams = trace.get("cameras", [])
    covered = np.zeros(n, bool)
    for c in cams:
        covered |= c["covered"]
    unproj = [m for c in cams for m in c["unprojected"]]
    refined = [m for c in cams for m in c.get("refined", [])]
    in_unproj, own_unproj = _in_own_class(unproj, sem, in_view, n_classes)
    _, own_refined = _in_own_class(refined, sem, in_view, n_classes)
    seg_class = mask_majority(ids_to_masks(instance), sem, n_classes, in_view)
    final = np.where(instance > 0, np.concatenate([[0], seg_class])[instance], -1)
    ground = np.asarray(trace.get("ground", np.zeros(n, bool)), bool)
    pix = np.full(n, -1, np.int64) if pixel_class is None else np.asarray(pixel_class, np.int64)

    code = np.full(n, -1, np.int8)
    todo = in_view & (sem > 0)
    lost = instance == 0
    rules = [                                                   # first matching rule wins
        ("kept", final == sem),
        ("no_mask", lost & ~covered),
        ("small_mask", lost & ~in_unproj),
        ("ground", lost & ground),
        ("dbscan", lost),
        ("pixel_class", (pix >= 0) & (pix != sem)),
        ("mask_class", in_unproj & ~own_unproj),
        ("fusion_class", own_refined),
        ("refine_class", np.ones(n, bool)),
    ]
    for name, hit in rules:
        sel = todo & hit
        code[sel] = CAUSES.index(name)
        todo &= ~sel
    return code


def attribution_counts(codes: np.ndarray, sem: np.ndarray, n_classes: int = 20) -> np.ndarray:
    """(n_classes, len(CAUSES)) int64 point counts per GT class and cause (``codes`` from :func:`attribute`)."""
    codes, sem = np.asarray(codes), np.asarray(sem, np.int64)
    ok = codes >= 0
    return np.bincount(sem[ok] * len(CAUSES) + codes[ok],
                       minlength=n_classes * len(CAUSES)).reshape(n_classes, len(CAUSES)).astype(np.int64)

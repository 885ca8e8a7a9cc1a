"""How well predicted CLIP tokens follow their teacher (paper §3.4, L_token; issue: token collapse).

For a model trained on pseudo-labels, each predicted segment that overlaps a pseudo-label
segment with IoU > 0.5 (the same test as a PQ match; one-to-one because IoU > 0.5 is unique)
has a *teacher token*: the CLIP token the label engine gave that segment. Two numbers say
whether the distillation worked:

* ``cos_matched``: mean cosine between each matched predicted token and its teacher token
  (1 = the token was copied; the value a token head reaches on its training scans is the
  ceiling);
* ``spread``: mean pairwise cosine among tokens of the same scan, for the predicted tokens
  and for the teacher tokens. Predicted tokens that sit closer together than the teacher's
  (higher mean pairwise cosine) have *collapsed* towards a common direction, and a text
  query then separates them less well than it separates the teacher's.

Both restricted to a point mask (e.g. the camera frustum, where pseudo-labels exist).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Sequence

import numpy as np


@dataclass
class TokenAgreement:
    cos_matched: float        # mean cos(predicted, teacher) over matched segments
    n_matched: int            # matched segments (IoU > 0.5)
    n_teacher: int            # teacher segments with ≥ min_points points in the mask
    spread_pred: float        # mean pairwise cos among predicted tokens (per scan, pooled)
    spread_teacher: float     # the same for the teacher tokens
    cos_matched_centred: float  # cos after removing each side's mean token (direction beyond the common one)

    def to_dict(self) -> dict:
        return {k: (round(v, 4) if isinstance(v, float) else v) for k, v in asdict(self).items()}


def _unit(t: np.ndarray) -> np.ndarray:
    t = np.asarray(t, np.float64)
    return t / np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-12)


def match_segments(pred: np.ndarray, teacher: np.ndarray, min_points: int = 50) -> list[tuple[int, int]]:
    """(predicted id, teacher id) pairs with IoU > 0.5 (ids ≥ 1; teacher segments with fewer
    than ``min_points`` points are skipped). pred, teacher: (N,) int ids, 0 = none."""
    from .panoptic import match_segments as overlaps
    pred, teacher = np.asarray(pred, np.int64), np.asarray(teacher, np.int64)
    p_area = np.bincount(pred, minlength=int(pred.max(initial=0)) + 1)[1:]     # index = id - 1
    t_area = np.bincount(teacher, minlength=int(teacher.max(initial=0)) + 1)[1:]
    p, t, iou = overlaps(pred - 1, p_area, teacher - 1, t_area, np.ones(len(pred), bool))
    keep = (iou > 0.5) & (t_area[t] >= min_points)
    return [(int(a) + 1, int(b) + 1) for a, b in zip(p[keep], t[keep])]


def _mean_pairwise(t: np.ndarray) -> float:
    if len(t) < 2:
        return float("nan")
    g = t @ t.T
    return float((g.sum() - np.trace(g)) / (len(t) * (len(t) - 1)))


def token_agreement(preds: Sequence[tuple[np.ndarray, np.ndarray]],
                    teachers: Sequence[tuple[np.ndarray, np.ndarray]],
                    masks: Sequence[np.ndarray | None] | None = None, min_points: int = 50) -> TokenAgreement:
    """preds / teachers: per scan (instance (N,) int 0..K, tokens (K, D)); masks: per scan (N,)
    bool or None (all points). Spreads are per-scan mean pairwise cosines, averaged over scans
    weighted by pairs; only segments with ≥ ``min_points`` points in the mask count."""
    masks = [None] * len(preds) if masks is None else masks
    if not (len(preds) == len(teachers) == len(masks)):
        raise ValueError(f"{len(preds)} predictions, {len(teachers)} teacher scans, {len(masks)} masks")
    cos, cos_c, n_t, sp, st = [], [], 0, [], []
    matched_p, matched_t = [], []
    for (pi, pt), (ti, tt), m in zip(preds, teachers, masks):
        pi, ti = np.asarray(pi, np.int64), np.asarray(ti, np.int64)
        if pi.shape != ti.shape:
            raise ValueError(f"prediction has {len(pi)} points, teacher {len(ti)}")
        if m is not None:
            pi, ti = np.where(m, pi, 0), np.where(m, ti, 0)
        pt, tt = _unit(pt), _unit(tt)
        big_p = np.nonzero(np.bincount(pi)[1:] >= min_points)[0] + 1                # ids with enough points
        big_t = np.nonzero(np.bincount(ti)[1:] >= min_points)[0] + 1
        n_t += len(big_t)
        for ids, tok, acc in ((big_p, pt, sp), (big_t, tt, st)):
            if len(ids) >= 2:
                acc.append((_mean_pairwise(tok[ids - 1]), len(ids) * (len(ids) - 1)))
        for p, t in match_segments(pi, ti, min_points):
            matched_p.append(pt[p - 1])
            matched_t.append(tt[t - 1])
    if matched_p:
        a, b = np.stack(matched_p), np.stack(matched_t)
        cos = (a * b).sum(1)
        ac, bc = _unit(a - a.mean(0)), _unit(b - b.mean(0))
        cos_c = (ac * bc).sum(1)
    wmean = lambda rows: float(sum(v * w for v, w in rows) / sum(w for _, w in rows)) if rows else float("nan")  # noqa: E731
    return TokenAgreement(float(np.mean(cos)) if len(cos) else float("nan"), len(cos), n_t,
                          wmean(sp), wmean(st), float(np.mean(cos_c)) if len(cos_c) else float("nan"))


def mean_token(tokens: Sequence[np.ndarray]) -> np.ndarray:
    """(D,) mean of the unit rows of several (K_i, D) token arrays (e.g. one per training scan)."""
    rows = [_unit(t) for t in tokens if len(t)]
    if not rows:
        raise ValueError("mean_token: no tokens")
    return np.concatenate(rows).mean(0)


def recentre(tokens: np.ndarray, from_mean: np.ndarray, to_mean: np.ndarray) -> np.ndarray:
    """Unit rows of ``unit(tokens) - from_mean + to_mean``: move a token set's shared offset
    (e.g. the model's mean token on its training scans) onto another's (the teacher's mean token
    on the same scans). A diagnostic of token collapse, not part of the paper's method."""
    return _unit(_unit(tokens) - np.asarray(from_mean) + np.asarray(to_mean)).astype(np.float32)

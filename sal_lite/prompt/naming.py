"""Do the student's tokens name objects as well as its teacher's? (the token benchmark)

A SAL model trained on pseudo-labels predicts one CLIP token per segment; zero-shot prompting
(paper §3.5, Table 4) is only as good as those tokens. This compares them with the tokens they
were distilled from, segment by segment, on the segments where the comparison is fair: each
predicted segment that overlaps a pseudo-label segment with IoU > 0.5 inside a point mask (the
camera frustum, where pseudo-labels exist; :func:`sal_lite.evaluate.tokens.match_segments`). For
each such pair the GT says what the object is (the majority GT class of the predicted segment's
points, and its synthetic object name where that is an out-of-vocabulary name such as "trash bin"),
and both tokens are prompted the way :mod:`sal_lite.prompt.lps` prompts them:

* **class accuracy**: the 19 SemanticKITTI classes, each token's best class equal to the GT class;
  per class, then the mean over the classes present (``macro``), and over segments (``instance``);
* **OOV accuracy**: segments of a named object; the token scores its name above the background
  prompt "other" (App. A.3), as an any-text query does;
* **spread** and **centred cosine** of the matched tokens (:func:`~sal_lite.evaluate.tokens.token_agreement`).

The student ÷ teacher ratio of the macro class accuracy is what ``python -m sal_lite bench tokens``
prints: 1.0 means the student names its segments as well as the teacher named the same segments.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from ..data.labels import to_learning
from ..evaluate.tokens import match_segments, token_agreement
from ..tokens.vocab import BACKGROUND_PROMPT, OOV_NAMES
from .query import query_scores
from .zeroshot import classify_tokens, label_space


def _majority(values: np.ndarray) -> int:
    ids, counts = np.unique(values, return_counts=True)
    return int(ids[np.argmax(counts)])


def matched_pairs(preds: Sequence[tuple[np.ndarray, np.ndarray]],
                  teachers: Sequence[tuple[np.ndarray, np.ndarray]], frames,
                  masks: Sequence[np.ndarray | None] | None = None, min_points: int = 50) -> dict:
    """Every matched (predicted, teacher) segment pair of the scans: ``student`` / ``teacher``
    (M, D) tokens, ``gt_class`` (M,) SemanticKITTI learning id, ``name`` (M,) the synthetic object
    name of the segment's majority GT instance ('' if none), ``scan`` (M,) scan index."""
    masks = [None] * len(preds) if masks is None else masks
    if not (len(preds) == len(teachers) == len(frames) == len(masks)):
        raise ValueError(f"{len(preds)} predictions, {len(teachers)} teacher scans, {len(frames)} frames, "
                         f"{len(masks)} masks")
    out = {"student": [], "teacher": [], "gt_class": [], "name": [], "scan": []}
    for s, ((pi, pt), (ti, tt), frame, m) in enumerate(zip(preds, teachers, frames, masks)):
        pi, ti = np.asarray(pi, np.int64), np.asarray(ti, np.int64)
        if m is not None:
            pi, ti = np.where(m, pi, 0), np.where(m, ti, 0)
        learn = to_learning(frame.sem, f"scan {frame.scan_id}")
        inst = frame.inst.astype(np.int64)
        names = {int(i): v.get("name", "") for i, v in frame.meta.get("instances", {}).items()}
        for p, t in match_segments(pi, ti, min_points):
            sel = pi == p
            out["student"].append(np.asarray(pt[p - 1], np.float32))
            out["teacher"].append(np.asarray(tt[t - 1], np.float32))
            out["gt_class"].append(_majority(learn[sel]))
            g = _majority(inst[sel])
            out["name"].append(names.get(g, "") if g > 0 else "")
            out["scan"].append(s)
    d = len(preds[0][1][0]) if preds and len(preds[0][1]) else 0
    return {k: (np.stack(v) if k in ("student", "teacher") and v else
                np.zeros((0, d), np.float32) if k in ("student", "teacher") else np.asarray(v))
            for k, v in out.items()}


def class_accuracy(tokens: np.ndarray, gt_class: np.ndarray, encoder) -> dict:
    """Zero-shot 19-class accuracy of (M, D) tokens against GT learning ids (M,): ``instance``,
    ``macro`` (mean over the classes present) and ``per_class`` {class name: accuracy}."""
    space = label_space("semantic_kitti")
    gt = space.gt(np.asarray(gt_class, np.int64))
    if len(tokens) == 0:
        return {"instance": float("nan"), "macro": float("nan"), "per_class": {}}
    pred = classify_tokens(tokens, "semantic_kitti", encoder)[0] + 1
    ok = pred == gt
    per = {space.class_names[c - 1]: float(ok[gt == c].mean()) for c in np.unique(gt) if c > 0}
    return {"instance": float(ok[gt > 0].mean()) if (gt > 0).any() else float("nan"),
            "macro": float(np.mean(list(per.values()))) if per else float("nan"), "per_class": per}


def oov_accuracy(tokens: np.ndarray, names: np.ndarray, encoder, oov: Sequence[str] = OOV_NAMES) -> dict:
    """Share of the segments named like an out-of-vocabulary query whose token scores that name
    at least as high as the background prompt (ties go to the text, as :func:`~.query.query`):
    ``all`` pooled over names and ``per_name`` {name: (found, segments)}."""
    per, found, total = {}, 0, 0
    for n in oov:
        rows = np.nonzero(np.asarray(names) == n)[0]
        if not len(rows):
            continue
        s = query_scores(tokens[rows], [n], encoder, (BACKGROUND_PROMPT,))
        k = int((s[:, 0] >= s[:, 1]).sum())
        per[n] = (k, len(rows))
        found, total = found + k, total + len(rows)
    return {"all": found / total if total else float("nan"), "per_name": per}


def token_naming(preds, teachers, frames, masks=None, encoder=None, min_points: int = 50) -> dict:
    """The token benchmark of the module docstring: {``n_matched``, ``student`` / ``teacher``
    {``macro``, ``instance``, ``per_class``, ``oov``, ``oov_per_name``}, ``ratio`` (student ÷ teacher
    macro accuracy), ``agreement`` (:class:`~sal_lite.evaluate.tokens.TokenAgreement` as a dict)}."""
    if encoder is None:
        from ..tokens import get_encoder
        encoder = get_encoder()
    pairs = matched_pairs(preds, teachers, frames, masks, min_points)
    out = {"n_matched": int(len(pairs["gt_class"]))}
    for side in ("student", "teacher"):
        acc = class_accuracy(pairs[side], pairs["gt_class"], encoder)
        oov = oov_accuracy(pairs[side], pairs["name"], encoder)
        out[side] = {**acc, "oov": oov["all"], "oov_per_name": oov["per_name"]}
    t = out["teacher"]["macro"]
    out["ratio"] = out["student"]["macro"] / t if t and t == t else float("nan")
    out["agreement"] = token_agreement(preds, teachers, masks, min_points).to_dict()
    return out

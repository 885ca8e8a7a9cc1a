"""Linear probing of the SAL model: features and classifier (paper §4.2 "Semantic distillation", Table 3).

The paper replaces the token head of a trained model by a linear classifier, keeps backbone
and decoder frozen and trains the classifier with GT labels. This module holds the
model-side parts; the experiment (which checkpoints, which scans, the scoring loop, the
paper's numbers) is :mod:`sal_lite.experiments.linear_probe`.

* **features**: the normalised final-layer query embedding that the heads read (``embed``
  of :class:`~sal_lite.model.decoder.Heads`, d values) of every segment the model predicts
  (:func:`~sal_lite.model.infer.predict_segments`, objectness cut and flattening as at
  inference);
* **training examples**: the predicted segments of the training scans, each labelled with
  the majority GT learning class of its points (segments on unlabelled points only are
  skipped);
* **classifier**: scikit-learn's multinomial ``LogisticRegression`` (lbfgs, deterministic),
  C = 1 (our choice; the paper gives no probe settings).
"""
from __future__ import annotations

import numpy as np

from ..evaluate.oracle import gt_learning
from .infer import predict_segments

N_CLASSES = 19


def segment_features(model, frame) -> tuple[np.ndarray, np.ndarray]:
    """(instance (N,) int32 0..K, features (K, d) float32) of the model's segments of ``frame``."""
    inst, final, kept = predict_segments(model, frame.points)
    if not final:
        return inst, np.zeros((0, model.cfg.d_model), np.float32)
    return inst, final["embed"][kept].numpy().astype(np.float32)


def majority_classes(instance: np.ndarray, gt_sem: np.ndarray, k: int) -> np.ndarray:
    """(k,) majority GT learning class (1..19) of each segment 1..k; 0 where a segment has
    no labelled point."""
    lab = (instance > 0) & (gt_sem > 0)
    counts = np.zeros((k + 1, N_CLASSES + 1), np.int64)
    np.add.at(counts, (instance[lab], gt_sem[lab]), 1)
    cls = counts[1:].argmax(1)
    return np.where(counts[1:].sum(1) > 0, cls, 0)


def probe_examples(model, frames) -> tuple[np.ndarray, np.ndarray]:
    """(X (M, d), y (M,)) over all labelled predicted segments of ``frames``."""
    xs, ys = [], []
    for f in frames:
        inst, feats = segment_features(model, f)
        y = majority_classes(inst, gt_learning(f.labels, f"scan {f.scan_id!r} GT")[0], len(feats))
        xs.append(feats[y > 0])
        ys.append(y[y > 0])
    return np.concatenate(xs), np.concatenate(ys)


def fit_probe(X: np.ndarray, y: np.ndarray, C: float = 1.0, seed: int = 0):
    """Multinomial logistic regression on (X, y); raises if fewer than two classes occur."""
    from sklearn.linear_model import LogisticRegression
    if len(np.unique(y)) < 2:
        raise ValueError(f"linear probe: the training segments cover {len(np.unique(y))} class(es); "
                         f"need at least two (does the model predict any segment?)")
    return LogisticRegression(C=C, max_iter=5000, random_state=seed).fit(X, y)

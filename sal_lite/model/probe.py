"""Linear probing of the SAL model (paper §4.2 "Semantic distillation", Table 2).

Does the token loss L_token distill a notion of semantics into the model? The paper replaces
the token head of a trained model by a linear classifier, keeps backbone and decoder
frozen, trains the classifier with GT labels and compares a model trained with L_token to
one trained without it (PQ 33.1 vs 20.0, mIoU 40.0 vs 23.4).

Here, for one checkpoint:

* **features**: the normalised final-layer query embedding that the heads read (``embed``
  of :class:`~sal_lite.model.decoder.Heads`, d values) of every segment the model predicts
  (:func:`~sal_lite.model.infer.predict_segments`, objectness cut and flattening as at
  inference);
* **training examples**: the predicted segments of the training scans, each labelled with
  the majority GT learning class of its points (segments on unlabelled points only are
  skipped);
* **classifier**: scikit-learn's multinomial ``LogisticRegression`` (lbfgs, deterministic),
  C = 1 (our choice; the paper gives no probe settings);
* **evaluation**: every predicted segment of the validation scans takes the probe's class;
  thing segments stay instances, each stuff class becomes one segment; SemanticKITTI PQ / RQ /
  SQ / mIoU (no oracle), means over the classes present in the GT as for zero-shot (on the full
  cloud of the val scans all 19 occur), full cloud and frustum — the loop of zero-shot prompting
  (:func:`sal_lite.prompt.lps.evaluate_segmenter`).

    python -m sal_lite.model.probe --ckpt runs/table1/mix.pt runs/table1/mix_notoken.pt
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from ..evaluate.oracle import gt_learning
from ..prompt.lps import evaluate_segmenter
from ..prompt.zeroshot import label_space, panoptic_from_classes
from .infer import load_model, predict_segments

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


def evaluate_probe(ckpt: str | Path, train_frames, val_frames, C: float = 1.0) -> dict:
    """Fit a probe on ``train_frames`` and score it on ``val_frames``: {"full": {...},
    "frustum": {...}, "train_segments": M}, metrics in percent (present-class means)."""
    model, _ = load_model(ckpt)
    X, y = probe_examples(model, train_frames)
    clf = fit_probe(X, y, C)
    space = label_space("semantic_kitti")
    cache = {}

    def segment(frame):
        if frame.scan_id not in cache:
            inst, feats = segment_features(model, frame)
            cls = clf.predict(feats) if len(feats) else np.zeros(0, np.int64)
            cache[frame.scan_id] = panoptic_from_classes(inst, cls, space)
        return cache[frame.scan_id]

    out = {"train_segments": int(len(y)), "train_classes": int(len(np.unique(y)))}
    for name, fr in (("full", False), ("frustum", True)):
        s = evaluate_segmenter(val_frames, segment, "semantic_kitti", fr).summary(present_only=True)
        out[name] = {k: round(100 * s[k], 2) for k in ("pq", "rq", "sq", "miou")}
    return out


#: Table 2 rows -> the Table-1 variant probed (sal_lite.model.table1.VARIANTS)
PROBED = {"with": "mix", "without": "mix_notoken"}
METRICS = ("pq", "rq", "sq", "miou")


def probe_pair(models: str | Path, train_frames, val_frames, strict: bool = True) -> dict:
    """Table 2: {"with": ..., "without": ...} probes of ``models/mix.pt`` and
    ``models/mix_notoken.pt``. ``strict=False``: a model without segments to fit on (e.g. a
    24-step check run) gets NaN rows and a printed message instead of the ValueError."""
    out = {}
    for key, name in PROBED.items():
        try:
            out[key] = evaluate_probe(Path(models) / f"{name}.pt", train_frames, val_frames)
        except ValueError as e:
            if strict:
                raise
            print(f"linear probe of {name}: {e}; its Table 2 row is NaN")
            out[key] = {"full": dict.fromkeys(METRICS, float("nan"))}
    return out


def probe_table(probe: dict, paper: dict | None = None) -> str:
    """Text table of :func:`probe_pair` rows (full cloud), with the paper's numbers if given."""
    lines = [f"{'probe':22s}" + "".join(f"{m.upper() if m != 'miou' else 'mIoU':>6s}" for m in METRICS)
             + ("   paper PQ / RQ / SQ / mIoU" if paper else "")]
    for key in PROBED:
        r = probe[key]["full"]
        lines.append(f"{key + ' L_token':22s}" + "".join(f"{r[m]:6.1f}" for m in METRICS)
                     + ("   " + " / ".join(f"{paper[key][m]:.1f}" for m in METRICS) if paper else ""))
    return "\n".join(lines)


def main(argv=None) -> int:
    from .table1 import train_frames, val_frames
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--ckpt", nargs="+", required=True, help="checkpoints to probe")
    p.add_argument("--C", type=float, default=1.0, help="inverse L2 strength of the probe")
    p.add_argument("--json", action="store_true", help="print JSON")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    tr, va = train_frames(), val_frames()
    res = {c: evaluate_probe(c, tr, va, args.C) for c in args.ckpt}
    if args.json:
        print(json.dumps(res, indent=1))
    else:
        for c, r in res.items():
            print(f"{c}: {r['train_segments']} train segments; full PQ {r['full']['pq']:.1f} RQ {r['full']['rq']:.1f} "
                  f"SQ {r['full']['sq']:.1f} mIoU {r['full']['miou']:.1f}; frustum PQ {r['frustum']['pq']:.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Paper Table 3 (``tab:ablation_lin_probe_clip_semantics``): linear probe of the SAL model.

Does the token loss L_token distill a notion of semantics into the model? A linear classifier
(:func:`sal_lite.model.probe.fit_probe`) on the frozen query embeddings of a model trained
with L_token (Table 1's ``mix``) and of one trained without it (``mix_notoken``), fitted on
the predicted segments of the 12 training scans, scored on the validation scans:
every predicted segment takes the probe's class; thing segments stay instances, each stuff
class becomes one segment; SemanticKITTI PQ / RQ / SQ / mIoU (no oracle), means over the
classes present in the GT, full cloud and frustum — the loop of zero-shot prompting
(:func:`sal_lite.prompt.lps.evaluate_segmenter`). Paper: PQ 33.1 vs 20.0.

    python -m sal_lite probe --ckpt runs/table1/mix.pt runs/table1/mix_notoken.pt
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..model.infer import load_model
from ..model.probe import fit_probe, probe_examples, segment_features
from ..prompt.lps import evaluate_segmenter
from ..prompt.zeroshot import label_space, panoptic_from_classes
from .results import Row, Table

#: Table 3 rows -> the Table-1 variant probed (sal_lite.experiments.partial_labels.VARIANTS)
PROBED = {"with": "mix", "without": "mix_notoken"}
METRICS = ("pq", "rq", "sq", "miou")
METRIC = "linear probe: SemanticKITTI PQ / RQ / SQ / mIoU x100, no oracle, means over classes present in GT"


def evaluate_probe(ckpt: str | Path, train_frames, val_frames, C: float = 1.0) -> dict:
    """Fit a probe on ``train_frames`` and score it on ``val_frames``: {"full": {...},
    "frustum": {...}, "train_segments": M, "train_classes": n}, metrics in percent."""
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
        out[name] = {k: round(100 * s[k], 2) for k in METRICS}
    return out


def probe_row(key: str, r: dict) -> Row:
    """A Table 3 row from :func:`evaluate_probe` output."""
    values = {f"{s}/{m}": float(r[s][m]) for s in ("full", "frustum") if s in r for m in METRICS}
    return Row(key, values, {k: v for k, v in r.items() if k not in ("full", "frustum")})


def probe_pair(models: str | Path, train_frames, val_frames, strict: bool = True) -> Table:
    """Table 3: rows ``with`` / ``without``, probes of ``models/mix.pt`` and
    ``models/mix_notoken.pt``. ``strict=False``: a model without segments to fit on (e.g. a
    24-step check run) gets a NaN row and a printed message instead of the ValueError."""
    rows = []
    for key, name in PROBED.items():
        try:
            rows.append(probe_row(key, evaluate_probe(Path(models) / f"{name}.pt", train_frames, val_frames)))
        except ValueError as e:
            if strict:
                raise
            print(f"linear probe of {name}: {e}; its Table 3 row is NaN")
            rows.append(Row(key, {f"full/{m}": math.nan for m in METRICS}))
    return probe_table_of(rows)


def probe_table_of(rows) -> Table:
    """The ``linear_probe`` table of ``rows``."""
    return Table("linear_probe", "Table 3", METRIC, tuple(rows))


def probe_table(probe: Table, paper: dict | None = None) -> str:
    """Text table of the ``linear_probe`` rows (full cloud), with the paper's numbers if given."""
    lines = [f"{'probe':22s}" + "".join(f"{m.upper() if m != 'miou' else 'mIoU':>6s}" for m in METRICS)
             + ("   paper PQ / RQ / SQ / mIoU" if paper else "")]
    for key in PROBED:
        r = probe.row(key).nested("full")
        lines.append(f"{key + ' L_token':22s}" + "".join(f"{r[m]:6.1f}" for m in METRICS)
                     + ("   " + " / ".join(f"{paper[key][m]:.1f}" for m in METRICS) if paper else ""))
    return "\n".join(lines)


def probe_checkpoints(ckpts, C: float = 1.0) -> dict[str, dict]:
    """{checkpoint: :func:`evaluate_probe`} on the shipped sample's train / val split."""
    import torch

    from ..data.samples import train_frames, val_frames
    torch.set_num_threads(1)
    tr, va = train_frames(), val_frames()
    return {str(c): evaluate_probe(c, tr, va, C) for c in ckpts}


def probe_summary(res: dict[str, dict]) -> str:
    """One line per checkpoint of :func:`probe_checkpoints` output."""
    return "\n".join(f"{c}: {r['train_segments']} train segments; full PQ {r['full']['pq']:.1f} RQ {r['full']['rq']:.1f} "
                     f"SQ {r['full']['sq']:.1f} mIoU {r['full']['miou']:.1f}; frustum PQ {r['frustum']['pq']:.1f}"
                     for c, r in res.items())

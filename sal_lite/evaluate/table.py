"""The result of a panoptic evaluation: per-class metrics, their means, a table and a dict.

Pipeline stage: evaluation (paper §4.1, docs/design.md §4). Two kinds of mean are always
reported side by side:

* **all classes** — the mean over every evaluated class, as the SemanticKITTI
  evaluator computes it: a class absent from both GT and predictions scores 0 and
  still counts (on a small sample this dominates the numbers);
* **present in GT** — the mean over the classes with at least one (non-ignored,
  evaluated) GT point in the accumulated scans.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

SUMMARY_KEYS = ("pq", "pq_dagger", "pq_things", "pq_stuff", "sq", "rq", "miou",
                "sq_things", "rq_things", "sq_stuff", "rq_stuff")
_LABELS = {"pq": "PQ", "pq_dagger": "PQ†", "pq_things": "PQ-things", "pq_stuff": "PQ-stuff",
           "sq": "SQ", "rq": "RQ", "miou": "mIoU", "sq_things": "SQ-things",
           "rq_things": "RQ-things", "sq_stuff": "SQ-stuff", "rq_stuff": "RQ-stuff"}


def _mean(values: np.ndarray) -> float:
    return float(np.mean(values)) if len(values) else math.nan


@dataclass
class PanopticResult:
    """Metrics of a :class:`~sal_lite.evaluate.PanopticEvaluator`, all in [0, 1].

    Per-class arrays, shape (C,) over the evaluated (non-ignored) classes in id order
    ``class_ids`` (SemanticKITTI: learning ids 1..19, so index = id - 1):
    ``class_pq, class_sq, class_rq, class_iou`` float64 and ``tp, fp, fn, gt_points`` int64.
    Means (properties): ``pq, sq, rq, miou, pq_dagger, pq_things, pq_stuff`` (+ SQ/RQ of
    things/stuff) over all classes, and the same with suffix ``_present`` (e.g.
    ``pq_present``) over the classes present in the GT; NaN when no class qualifies.
    PQ† = mean of PQ over things and IoU over stuff.
    """

    class_ids: tuple[int, ...]
    class_names: tuple[str, ...]
    things: tuple[int, ...]
    stuff: tuple[int, ...]
    class_pq: np.ndarray
    class_sq: np.ndarray
    class_rq: np.ndarray
    class_iou: np.ndarray
    tp: np.ndarray
    fp: np.ndarray
    fn: np.ndarray
    gt_points: np.ndarray
    n_scans: int
    min_points: int
    settings: dict = field(default_factory=dict)  # how predictions were prepared (oracle, ...)

    @property
    def present(self) -> np.ndarray:
        """(C,) bool: classes with at least one evaluated GT point."""
        return self.gt_points > 0

    def summary(self, present_only: bool = False) -> dict[str, float]:
        """Means over all evaluated classes, or over those present in the GT."""
        sel = self.present if present_only else np.ones(len(self.class_ids), bool)
        ids = np.asarray(self.class_ids)
        th = sel & np.isin(ids, self.things)
        st = sel & np.isin(ids, self.stuff)
        out = {"pq": _mean(self.class_pq[sel]), "sq": _mean(self.class_sq[sel]),
               "rq": _mean(self.class_rq[sel]), "miou": _mean(self.class_iou[sel]),
               "pq_dagger": _mean(np.concatenate([self.class_pq[th], self.class_iou[st]]))}
        for part, m in (("things", th), ("stuff", st)):
            for metric in ("pq", "sq", "rq"):
                out[f"{metric}_{part}"] = _mean(getattr(self, f"class_{metric}")[m])
        return out

    def class_metrics(self, name_or_id: str | int) -> dict[str, float]:
        """PQ, SQ, RQ, IoU, TP, FP, FN of one class given by name or id."""
        i = (self.class_names.index(name_or_id) if isinstance(name_or_id, str)
             else self.class_ids.index(int(name_or_id)))
        return {"pq": float(self.class_pq[i]), "sq": float(self.class_sq[i]),
                "rq": float(self.class_rq[i]), "iou": float(self.class_iou[i]),
                "tp": int(self.tp[i]), "fp": int(self.fp[i]), "fn": int(self.fn[i])}

    def to_dict(self) -> dict:
        """JSON-ready dict (values in [0, 1]; NaN -> None)."""
        clean = lambda d: {k: (None if isinstance(v, float) and math.isnan(v) else v)  # noqa: E731
                           for k, v in d.items()}
        classes = []
        for i, (cid, name) in enumerate(zip(self.class_ids, self.class_names)):
            row = {"id": cid, "name": name, "kind": "thing" if cid in self.things else "stuff",
                   "gt_points": int(self.gt_points[i]), "present": bool(self.present[i])}
            classes.append(row | self.class_metrics(cid))
        return {"n_scans": self.n_scans, "min_points": self.min_points, "settings": dict(self.settings),
                "classes": classes,
                "mean_all_classes": clean(self.summary(False)) | {"n_classes": len(self.class_ids)},
                "mean_present_classes": clean(self.summary(True)) | {"n_classes": int(self.present.sum())}}

    def to_table(self) -> str:
        """Readable per-class table (percent) followed by both kinds of mean."""
        opts = ", ".join(f"{k} {v}" for k, v in self.settings.items())
        lines = [f"panoptic evaluation: {self.n_scans} scan(s), min_points {self.min_points}"
                 + (f", {opts}" if opts else ""),
                 f"{'class':<15}{'kind':<7}{'GT pts':>9}{'PQ':>7}{'SQ':>7}{'RQ':>7}{'IoU':>7}"
                 f"{'TP':>6}{'FP':>6}{'FN':>6}"]
        for i, (cid, name) in enumerate(zip(self.class_ids, self.class_names)):
            kind = "thing" if cid in self.things else "stuff"
            mark = "" if self.present[i] else " (absent from GT)"
            lines.append(f"{name:<15}{kind:<7}{self.gt_points[i]:>9d}{100 * self.class_pq[i]:>7.1f}"
                         f"{100 * self.class_sq[i]:>7.1f}{100 * self.class_rq[i]:>7.1f}"
                         f"{100 * self.class_iou[i]:>7.1f}{self.tp[i]:>6d}{self.fp[i]:>6d}"
                         f"{self.fn[i]:>6d}{mark}")
        all_, pres = self.summary(False), self.summary(True)
        head_all = f"all {len(self.class_ids)} classes"
        head_pres = f"present in GT ({int(self.present.sum())})"
        lines += ["", f"{'mean':<15}{head_all:>22}{head_pres:>22}"]
        fmt = lambda v: "n/a" if math.isnan(v) else f"{100 * v:.1f}"  # noqa: E731
        for k in SUMMARY_KEYS:
            lines.append(f"{_LABELS[k]:<15}{fmt(all_[k]):>22}{fmt(pres[k]):>22}")
        lines.append("'all classes' is the SemanticKITTI convention: a class absent from GT and "
                     "predictions scores 0 and still counts in the mean;")
        lines.append("'present in GT' averages the classes with GT points only (FPs of classes "
                     "absent from the GT are then not in the mean).")
        return "\n".join(lines)


def _summary_property(key: str, present_only: bool) -> property:
    scope = "classes present in the GT" if present_only else "all evaluated classes"
    return property(lambda self: self.summary(present_only)[key],
                    doc=f"{_LABELS[key]}, mean over {scope} (float in [0, 1], NaN if none).")


for _key in SUMMARY_KEYS:   # pq, pq_present, miou, miou_present, pq_dagger, ...
    setattr(PanopticResult, _key, _summary_property(_key, False))
    setattr(PanopticResult, f"{_key}_present", _summary_property(_key, True))

"""Paper Table 4 (``tab:zero_shot_baselines``): the class-agnostic pseudo-label rows and zero-shot LPS.

Top of the table (class-agnostic, semantic oracle, frustum points): the pseudo-label engine
with one setting changed per row — SAM (``NMS area``; ``NMS score`` is our extra row, paper
App. A.1), SAM+Erosion (``+erosion``), SAM+DBS filter / replace — and the SAL model trained on
them (``SAL model``). Bottom (zero-shot LPS, classes present in the GT): the SAL model against
the lifted SAM+DBS+CLIP baseline (``lifted``: the pseudo-labels with their image tokens),
frustum and full cloud, default and super-classes. Table A.2 (prompt engineering) is
:mod:`sal_lite.experiments.prompt_engineering`.

Result tables (:mod:`sal_lite.experiments.results`): ``pseudo_labels`` (rows = the variants
below + ``SAL model``; metrics pq, pq_things, pq_stuff, sq = means over the classes present in
the GT, the repository's headline convention, and pq_19 = the 19-class mean) and ``zero_shot`` (rows
``<method>/<frustum|full>``; metrics ``<semantic_kitti|super>/<pq|sq|pq_things|pq_stuff|miou>``).
"""
from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np

from .paper import TABLE4_PSEUDO
from .results import Row, Table, percent

#: pseudo-label variants of Table 4 (name -> EngineConfig overrides). The paper erodes
#: "slightly" without a size: 5 px is ours.
PSEUDO_LABEL_VARIANTS: dict[str, dict[str, Any]] = {
    "NMS area": dict(refine="none"),
    "NMS score": dict(refine="none", flatten_sort="score"),
    "+erosion": dict(refine="none", erode_px=5),
    "+DBS filter": dict(refine="filter"),
    "+DBS replace": dict(refine="replace"),
}
AGNOSTIC_METRICS = ("pq", "pq_things", "pq_stuff", "sq")   # means over the classes present in GT
ZS_METRICS = ("pq", "sq", "pq_things", "pq_stuff", "miou")
#: the zero-shot rows of the paper's token head (shared by every decoder layer) beside the shipped, refitted
#: one (ours, ``SAL``): ``checkpoint_source(ckpt, encoder, token_head="shared")``
PAPER_LOSS = "SAL paper loss"


def pseudo_label_scores(frames: Sequence, stages, preset: str = "classroom") -> dict[str, object]:
    """Per :data:`PSEUDO_LABEL_VARIANTS` entry, the class-agnostic evaluation (semantic oracle,
    frustum points; a PanopticResult: both means) of the pseudo-labels of ``frames`` (with images)."""
    from ..data import frustum_mask
    from ..evaluate import evaluate_class_agnostic
    from ..lidar.engine import get_config, pseudo_label_scan
    masks = [frustum_mask(f) for f in frames]
    out = {}
    for name, overrides in PSEUDO_LABEL_VARIANTS.items():
        inst = [pseudo_label_scan(f, stages, get_config(preset, **overrides)).instance for f in frames]
        out[name] = evaluate_class_agnostic(inst, [f.labels for f in frames], masks=masks)
    return out


def model_scores(frames: Sequence, predict, frustum: bool = True) -> object:
    """Class-agnostic PQ (semantic oracle; frustum points, or the full cloud) of a label source
    ``predict(frame) -> (instance (N,), tokens (K, D))`` (a model, or pseudo-labels)."""
    from ..data import frustum_mask
    from ..evaluate import evaluate_class_agnostic
    inst = [np.asarray(predict(f)[0]) for f in frames]
    masks = [frustum_mask(f) for f in frames] if frustum else None
    return evaluate_class_agnostic(inst, [f.labels for f in frames], masks=masks)


def agnostic_values(r) -> dict[str, float]:
    """A class-agnostic PanopticResult -> percent: :data:`AGNOSTIC_METRICS` over the classes present
    in the GT, and ``pq_19`` = PQ over all 19 classes (absent ones count 0, the SemanticKITTI
    evaluator's mean; equal to ``pq`` when every class is present)."""
    present = percent(r, [f"{m}_present" for m in AGNOSTIC_METRICS])
    return {m: present[f"{m}_present"] for m in AGNOSTIC_METRICS} | {"pq_19": percent(r, ["pq"])["pq"]}


def pseudo_label_table(scores: Mapping[str, object]) -> Table:
    """{variant: PanopticResult} -> the ``pseudo_labels`` table (percent, :func:`agnostic_values`)."""
    return Table("pseudo_labels", "Table 4", "class-agnostic PQ %, semantic oracle, frustum points; means over the "
                 "classes present in GT (pq_19: over all 19)",
                 tuple(Row(name, agnostic_values(r)) for name, r in scores.items()))


def pseudo_label_text(scores: Mapping[str, object]) -> str:
    """Ours beside the paper's Table 4 class-agnostic rows (percent), as in notebooks 04 and 08:
    means over the classes present in the GT, the 19-class PQ beside."""
    head = f"{'variant':<14}{'PQ':>6}{'PQth':>6}{'PQst':>6}{'SQ':>6}{'PQ19':>6}   paper: {'PQ':>5}{'PQth':>6}{'PQst':>6}{'SQ':>6}"
    lines = [head]
    for name, r in scores.items():
        v = agnostic_values(r)
        ours = "".join(f"{v[m]:6.1f}" for m in (*AGNOSTIC_METRICS, "pq_19"))
        lines.append(f"{name:<14}{ours}          " + "".join(f"{x:6.1f}" for x in TABLE4_PSEUDO.get(name, ())))
    return "\n".join(lines)


def zero_shot_rows(seq, sources: Mapping, encoder, scans: Sequence[str] | None,
                   prompt_engineering: bool = True) -> tuple[list[dict], str]:
    """:func:`sal_lite.prompt.lps.zero_shot_table`: (rows in [0, 1], readable text in percent)."""
    from ..prompt.lps import zero_shot_table
    return zero_shot_table(seq, dict(sources), encoder, scans, prompt_engineering=prompt_engineering)


def zero_shot_result(rows: Sequence[dict], name: str = "zero_shot", paper: str = "Table 4") -> Table:
    """Rows of :func:`zero_shot_rows` -> a table (percent), rows ``<method>/<frustum|full>``."""
    out = []
    for r in rows:
        values = {f"{v}/{m}": 100 * float(r[f"{v}/{m}"]) for v in ("semantic_kitti", "super") for m in ZS_METRICS}
        out.append(Row(f"{r['method']}/{'frustum' if r['frustum'] else 'full'}", values))
    return Table(name, paper, "zero-shot LPS %, classes present in GT", tuple(out))


def zero_shot(seq, sources: Mapping, encoder, scans: Sequence[str] | None) -> tuple[Table, str]:
    """The zero-shot block of Table 4 for ``sources`` (name -> label source): (table, text)."""
    rows, text = zero_shot_rows(seq, sources, encoder, scans)
    return zero_shot_result(rows), text


"""The reproduction report: the paper's numbers beside ours, ordering by ordering (paper §4).

On synthetic samples the absolute numbers differ from the paper's (other sensor, other
images, offline masks and LiteCLIP instead of SAM and CLIP), so what a reproduction can
show is whether each **ordering** the paper reports holds (DESIGN.md §3). An
:class:`Ordering` names two measured quantities and the relation the paper found between
them (``a > b``, or ``a < b``); :func:`verdict` says "yes" / "no" / "not measured" for our
numbers. Quantities are looked up by key in a flat dict of percentages, e.g.
``"pseudo/NMS area/pq"`` or ``"zs/SAL/full/super/pq"``; :func:`flatten_table3`,
:func:`flatten_table1` and :func:`flatten_zero_shot` build that dict from the library's
results. A quantity may be a difference of two keys (``"a - b"``: "the gap grows").

Sources of "ours": the pseudo-label table of notebook 04 (:func:`table3_scores`, the same
library calls), ``sal_lite/assets/table1_classroom.json`` (partial-label training), the
zero-shot table (:func:`sal_lite.prompt.lps.zero_shot_table`, computed live).
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from .lidar.engine import PAPER_TABLE3, TABLE3_VARIANTS

#: paper Table 1 (SemanticKITTI val, full cloud, class-agnostic PQ %, App. A.2.1) and Table 2
#: (linear probe PQ %, with / without the token loss); Table 4 (zero-shot PQ %)
PAPER_TABLE1 = {"naive": 22.2, "frustum": 59.3, "+FF": 62.5, "+mix": 62.8, "GT": 69.0}
PAPER_TABLE4 = {"SAL/frustum/semantic_kitti": 33.1, "lifted/frustum/semantic_kitti": 27.5,
                "SAL/full/semantic_kitti": 24.8, "lifted/full/semantic_kitti": 8.2,
                "SAL/full/super": 48.5}


@dataclass(frozen=True)
class Ordering:
    """One ordering of the paper: quantity ``a`` ``relation`` quantity ``b``.

    a, b: keys into the dict of our numbers (percent), or ``"k1 - k2"`` differences;
    paper_a, paper_b: the paper's values of the same quantities (percent).
    """

    name: str
    group: str
    a: str
    b: str
    paper_a: float
    paper_b: float
    relation: str = ">"
    positive: bool = False     # also require a > 0 (a gap that "grows" must be a gap in SAL's favour)

    def holds(self, x: float, y: float) -> bool:
        ok = x > y if self.relation == ">" else x < y
        return ok and (x > 0 or not self.positive)


def _p(name: str, metric: str = "pq") -> str:
    return f"pseudo/{name}/{metric}"


ORDERINGS: tuple[Ordering, ...] = (
    Ordering("NMS by area > NMS by score", "pseudo-labels (Tab. 3)", _p("NMS area"), _p("NMS score"), 46.0, 28.5),
    Ordering("NMS area > +erosion", "pseudo-labels (Tab. 3)", _p("NMS area"), _p("+erosion"), 46.0, 42.2),
    Ordering("DBS filter: things up", "pseudo-labels (Tab. 3)", _p("+DBS filter", "pq_things"),
             _p("NMS area", "pq_things"), 76.8, 49.7),
    Ordering("DBS filter: stuff down", "pseudo-labels (Tab. 3)", _p("+DBS filter", "pq_stuff"),
             _p("NMS area", "pq_stuff"), 24.8, 43.4, "<"),
    Ordering("DBS replace > NMS area", "pseudo-labels (Tab. 3)", _p("+DBS replace"), _p("NMS area"), 48.7, 46.0),
    Ordering("SAL model > its pseudo-labels", "pseudo-labels (Tab. 3)", "pseudo/SAL model/pq", _p("+DBS replace"),
             70.7, 48.7),
    Ordering("frustum filter > naive", "partial labels (Tab. 1)", "t1/frustum", "t1/naive", 59.3, 22.2),
    Ordering("+FrankenFrustum > frustum", "partial labels (Tab. 1)", "t1/+FF", "t1/frustum", 62.5, 59.3),
    Ordering("+mix > +FrankenFrustum", "partial labels (Tab. 1)", "t1/+mix", "t1/+FF", 62.8, 62.5),
    Ordering("GT-trained > pseudo-trained", "partial labels (Tab. 1)", "t1/GT", "t1/+mix", 69.0, 62.8),
    Ordering("SAL > lifted, frustum", "zero-shot (Tab. 4)", "zs/SAL/frustum/semantic_kitti/pq",
             "zs/lifted/frustum/semantic_kitti/pq", 33.1, 27.5),
    Ordering("SAL > lifted, full cloud", "zero-shot (Tab. 4)", "zs/SAL/full/semantic_kitti/pq",
             "zs/lifted/full/semantic_kitti/pq", 24.8, 8.2),
    Ordering("gap grows on the full cloud", "zero-shot (Tab. 4)",
             "zs/SAL/full/semantic_kitti/pq - zs/lifted/full/semantic_kitti/pq",
             "zs/SAL/frustum/semantic_kitti/pq - zs/lifted/frustum/semantic_kitti/pq", 24.8 - 8.2, 33.1 - 27.5,
             positive=True),
    Ordering("super-classes > default", "zero-shot (Tab. 4)", "zs/SAL/full/super/pq",
             "zs/SAL/full/semantic_kitti/pq", 48.5, 24.8),
    Ordering("prompt engineering helps (super)", "zero-shot (Tab. A.2)", "zs/SAL/full/super/pq",
             "zs_noeng/SAL/full/super/pq", 48.5, 27.4),
    Ordering("token loss helps the linear probe", "linear probe (Tab. 2)", "probe/with", "probe/without", 33.1, 20.0),
    Ordering("zero-shot beats the probe without token loss", "linear probe (Tab. 2)",
             "zs/SAL/full/semantic_kitti/pq", "probe/without", 24.8, 20.0),
)


def value(ours: Mapping[str, float], key: str) -> float:
    """Our number for ``key`` (or ``"k1 - k2"``); NaN when missing."""
    if " - " in key:
        k1, k2 = key.split(" - ")
        return value(ours, k1) - value(ours, k2)
    v = ours.get(key)
    return math.nan if v is None else float(v)


def verdict(o: Ordering, ours: Mapping[str, float]) -> str:
    """"yes" if our numbers show the paper's relation, "no" if not, "not measured" if either is NaN."""
    if not o.holds(o.paper_a, o.paper_b):
        raise ValueError(f"ordering {o.name!r}: the paper's own values {o.paper_a} {o.relation} "
                         f"{o.paper_b} do not satisfy it; fix the table")
    x, y = value(ours, o.a), value(ours, o.b)
    if math.isnan(x) or math.isnan(y):
        return "not measured"
    return "yes" if o.holds(x, y) else "no"


#: one sentence on why an ordering is not reproduced on the classroom samples (shown only where it is
#: not); written from the notebooks' evidence, not measured by the code
WHY_NOT: dict[str, str] = {
    "NMS by area > NMS by score": "for the many small, distant objects the offline hierarchy's largest mask is often the "
                                  "object merged with its surroundings, so area-first swallows them (notebook 01, section 5)",
    "NMS area > +erosion": "erosion by 5 px removes a larger share of our small, low-resolution masks",
    "DBS filter: things up": "few of our unprojected masks find a DBSCAN cluster with IoU > 0.5 (notebook 04)",
    "DBS replace > NMS area": "few of our masks are replaced (notebook 04), so replace changes little",
    "SAL model > its pseudo-labels": "a fragmented teacher: the offline masks split a car into 2.5 pseudo-segments "
                                     "on average and only 38 % of training cars get one at IoU > 0.5; the model does "
                                     "not learn clean objects from that in 960 steps on 12 scans (notebook 06, "
                                     "section 7; paper: ~19k scans, 30 epochs)",
    "frustum filter > naive": "one seed each on 12 scans; the naive model is the one the paper expects to fail",
    "+FrankenFrustum > frustum": "same-scan copies repeat each fragmented pseudo-object four times per cloud, and the "
                                 "100-target cap then drops the rest; +mix (other scans) does beat the frustum filter "
                                 "(one seed each, 4 val scans, seed spread not measured)",
    "+mix > +FrankenFrustum": "the paper's own gap is 0.3 PQ; ours rests on 4 val scans and one seed",
    "GT-trained > pseudo-trained": "unexpected: GT labels are complete and exact; check the Table 1 file",
    "SAL > lifted, frustum": "inside the frustum the baseline uses the image tokens directly, while the model's "
                             "segments there are weaker than its teacher's (10.6 vs 24.3 class-agnostic PQ)",
    "SAL > lifted, full cloud": "the model's segments outside the camera rarely reach the 0.5-IoU match, so "
                                "covering the full cloud does not pay off yet",
    "gap grows on the full cloud": "SAL stays below the baseline in both settings: there is no gap in its favour to grow",
    "super-classes > default": "unexpected: coarser classes are easier for any token; check the super-class GT mapping",
    "prompt engineering helps (super)": "LiteCLIP learnt from captions that use the class and super-class names "
                                        "themselves, so Table A.3's extra prompts add little (notebook 02)",
    "token loss helps the linear probe": "one seed each; the probe reads the same 12 training scans for both models",
    "zero-shot beats the probe without token loss": "the probe is fitted on only ~500-800 segments of 12 scans, and "
                                                    "LiteCLIP's tokens are weaker than CLIP's",
}


def ordering_rows(ours: Mapping[str, float], orderings: Sequence[Ordering] = ORDERINGS,
                  notes: Mapping[str, str] | None = None) -> list[dict]:
    """One dict per ordering: name, group, paper a/b, ours a/b (percent or NaN), reproduced, note
    (``notes[name]``, default :data:`WHY_NOT`, kept only where the ordering is not reproduced)."""
    notes, rows = (WHY_NOT if notes is None else notes), []
    for o in orderings:
        v = verdict(o, ours)
        rows.append({"name": o.name, "group": o.group, "relation": o.relation, "paper_a": o.paper_a,
                     "paper_b": o.paper_b, "ours_a": value(ours, o.a), "ours_b": value(ours, o.b),
                     "reproduced": v, "note": "" if v == "yes" else notes.get(o.name, "")})
    return rows


def _f(v: float) -> str:
    return "n/a" if v != v else f"{v:.1f}"


def markdown_table(rows: Sequence[dict]) -> str:
    """The ordering rows as a Markdown table."""
    lines = ["| group | ordering | paper | ours | reproduced | note |", "|---|---|---|---|---|---|"]
    for r in rows:
        rel = r["relation"]
        lines.append(f"| {r['group']} | {r['name']} | {r['paper_a']:.1f} {rel} {r['paper_b']:.1f} | "
                     f"{_f(r['ours_a'])} vs {_f(r['ours_b'])} | {r['reproduced']} | {r['note']} |")
    return "\n".join(lines)


def text_table(rows: Sequence[dict]) -> str:
    """The ordering rows as fixed-width text (for notebooks)."""
    lines = [f"{'ordering':<36}{'paper':>14}{'ours':>16}  reproduced"]
    for r in rows:
        paper = f"{r['paper_a']:.1f} {r['relation']} {r['paper_b']:.1f}"
        lines.append(f"{r['name']:<36}{paper:>14}{_f(r['ours_a']) + ' vs ' + _f(r['ours_b']):>16}  {r['reproduced']}")
    why = [f"- {r['name']}: {r['note']}" for r in rows if r.get("note")]
    return "\n".join(lines + (["", "why not:"] + why if why else []))


def flatten_table3(scores: Mapping[str, object]) -> dict[str, float]:
    """{variant: PanopticResult} (class-agnostic, oracle) -> ``pseudo/<variant>/<metric>`` in %.
    Means over all 19 classes (the convention of notebook 04 and the SemanticKITTI evaluator)."""
    return {f"pseudo/{name}/{m}": 100 * getattr(r, m) for name, r in scores.items()
            for m in ("pq", "pq_things", "pq_stuff", "sq")}


#: accepted spellings of the Table 1 variants in a table1 JSON
_T1_ALIASES = {"naive": ("naive",), "frustum": ("frustum", "filter", "frustum filter", "frustum_filter"),
               "+FF": ("+FF", "franken", "+frankenfrustum", "frankenfrustum", "ff"),
               "+mix": ("+mix", "mix", "+ff+mix", "frankenfrustum+mix"), "GT": ("GT", "gt", "gt-trained")}


def _pq_of(v) -> float | None:
    if isinstance(v, Mapping):
        if isinstance(v.get("full"), Mapping):      # sal_lite.model.table1: {"full": {"pq_all": ...}}
            return _pq_of(v["full"])
        for k in ("pq", "PQ", "pq_all", "pq_percent"):
            if k in v:
                return v[k]
        return None
    return v


def flatten_table1(table: Mapping) -> dict[str, float]:
    """A Table 1 JSON -> ``t1/<variant>`` in percent. Accepts variant -> PQ, variant -> {"pq": ...}
    or the file of ``python -m sal_lite.model.table1`` (variant -> {"full": {"pq_all": ...}}, keys
    naive / filter / franken / mix / gt); values in [0, 1] or percent, optionally under a
    "rows"/"variants" key. Unknown keys are ignored."""
    rows = table.get("rows", table.get("variants", table)) if isinstance(table, Mapping) else table
    if isinstance(rows, list):
        rows = {r.get("name", r.get("variant")): r for r in rows}
    percent = any(isinstance(v, Mapping) and "full" in v for v in rows.values())   # model.table1: x100 already
    low = {str(k).lower(): _pq_of(v) for k, v in rows.items() if isinstance(v, (Mapping, int, float))}
    out = {}
    for key, names in _T1_ALIASES.items():
        for n in names:
            if low.get(n.lower()) is not None:
                out[f"t1/{key}"] = float(low[n.lower()])
                break
    if out and not percent and max(out.values()) <= 1.0:
        out = {k: 100 * v for k, v in out.items()}
    probe = table.get("probe") if isinstance(table, Mapping) else None
    if isinstance(probe, Mapping):                  # model.table1: the Table 2 linear probe (percent)
        for k in ("with", "without"):
            if isinstance(probe.get(k), Mapping) and "full" in probe[k]:
                out[f"probe/{k}"] = float(probe[k]["full"]["pq"])
    return out


def load_table1(path: str | Path) -> dict[str, float]:
    """:func:`flatten_table1` of a JSON file; {} (with no error) when the file is absent."""
    path = Path(path)
    if not path.is_file():
        return {}
    return flatten_table1(json.loads(path.read_text()))


def flatten_zero_shot(rows: Sequence[dict], prefix: str = "zs") -> dict[str, float]:
    """Rows of :func:`~sal_lite.prompt.lps.zero_shot_table` -> ``zs/<method>/<frustum|full>/<vocab>/<metric>`` in %."""
    out = {}
    for r in rows:
        where = "frustum" if r["frustum"] else "full"
        for k, v in r.items():
            if "/" in k:
                out[f"{prefix}/{r['method']}/{where}/{k}"] = 100 * float(v)
    return out


def table3_scores(frames: Sequence, stages, preset: str = "classroom") -> dict[str, object]:
    """Notebook 04's pseudo-label table: per :data:`TABLE3_VARIANTS` entry, class-agnostic PQ
    (semantic oracle, frustum points) of the pseudo-labels of ``frames`` (with images)."""
    from .data import frustum_mask
    from .evaluate import evaluate_class_agnostic
    from .lidar.engine import get_config, pseudo_label_scan
    masks = [frustum_mask(f) for f in frames]
    out = {}
    for name, overrides in TABLE3_VARIANTS.items():
        inst = [pseudo_label_scan(f, stages, get_config(preset, **overrides)).instance for f in frames]
        out[name] = evaluate_class_agnostic(inst, [f.labels for f in frames], masks=masks)
    return out


def model_scores(frames: Sequence, predict, frustum: bool = True) -> object:
    """Class-agnostic PQ (semantic oracle; frustum points, or the full cloud) of a label source
    ``predict(frame) -> (instance (N,), tokens (K, D))`` (a model, or pseudo-labels)."""
    from .data import frustum_mask
    from .evaluate import evaluate_class_agnostic
    inst = [np.asarray(predict(f)[0]) for f in frames]
    masks = [frustum_mask(f) for f in frames] if frustum else None
    return evaluate_class_agnostic(inst, [f.labels for f in frames], masks=masks)


def table3_text(scores: Mapping[str, object]) -> str:
    """Ours beside paper Table 3 (percent), as in notebook 04."""
    lines = [f"{'variant':<14}{'PQ':>6}{'PQth':>6}{'PQst':>6}{'SQ':>6}   paper: {'PQ':>5}{'PQth':>6}{'PQst':>6}{'SQ':>6}"]
    for name, r in scores.items():
        ours = "".join(f"{100 * getattr(r, m):6.1f}" for m in ("pq", "pq_things", "pq_stuff", "sq"))
        paper = PAPER_TABLE3.get(name, (70.7, math.nan, math.nan, math.nan) if name == "SAL model" else ())
        lines.append(f"{name:<14}{ours}          " + "".join(f"{v:6.1f}" for v in paper))
    return "\n".join(lines)

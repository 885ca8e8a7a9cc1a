"""The paper's numbers and the wording of each ordering a reproduction checks (paper §4).

The only place where SAL's published numbers live. Tables are numbered as in the paper's
LaTeX: Table 1 (training with partial labels / FrankenFrustum, ``tab:ablation_franken_frustum``),
Table 2 (number of queries and amount of data, ``tab:ablation_num_queries``), Table 3 (linear probe, ``tab:ablation_lin_probe_clip_semantics``), Table 4 (zero-shot baselines:
the class-agnostic pseudo-label rows SAM / SAM+Erosion / SAM+DBS and the zero-shot LPS rows,
``tab:zero_shot_baselines``), Table A.2 (prompt engineering, ``tab:ablation_semantics``).
All values are percent, SemanticKITTI val.

Variant names are the ones used in code and in the result files
(:mod:`sal_lite.experiments.results`): Table 1 ``naive`` / ``filter`` / ``franken`` / ``mix`` /
``gt``; Table 2 ``gt_q100`` / ``gt`` / ``mix_q100`` / ``mix`` / ``bigtrain``; Table 3 ``with`` / ``without``; Table 4 pseudo-label rows ``NMS area`` ... ``+DBS replace``,
``SAL model``; Table 4 zero-shot rows ``<method>/<frustum|full>`` with metrics ``<vocab>/<metric>``.
"""
from __future__ import annotations

from dataclasses import dataclass

#: Table 1: class-agnostic PQ, full cloud (rows 1-5 of the paper's table)
TABLE1_PQ: dict[str, float] = {"naive": 22.2, "filter": 59.3, "franken": 62.5, "mix": 62.8, "gt": 69.0}
#: Table 1 row labels (display only)
TABLE1_LABELS: dict[str, str] = {"naive": "naive", "filter": "frustum filter", "franken": "+FrankenFrustum",
                                 "mix": "+mix", "gt": "GT-trained", "pseudo_labels": "pseudo-labels (frustum)"}
#: Table 1 row labels as the report prints them (short)
TABLE1_SHORT: dict[str, str] = {"naive": "naive", "filter": "frustum", "franken": "+FF", "mix": "+mix", "gt": "GT"}
#: Table 2: class-agnostic PQ, full cloud, 100 / 300 queries with GT and pseudo-labels (+mix), and
#: "bigtrain" (pseudo-labelled train + test sets, 300 queries); the 200-query rows (67.9, 60.8) are not run here
TABLE2_PQ: dict[str, float] = {"gt_q100": 67.8, "gt": 69.0, "mix_q100": 53.9, "mix": 62.8, "bigtrain": 65.3}
TABLE2_PQ |= {f"{k}_sparse": TABLE2_PQ[k] for k in ("gt", "mix")}   # our *_sparse rows: 300 queries, as gt / mix
#: Table 3: linear probe with / without the token loss L_token, full cloud
TABLE3: dict[str, dict[str, float]] = {"with": {"pq": 33.1, "rq": 41.9, "sq": 68.3, "miou": 40.0},
                                       "without": {"pq": 20.0, "rq": 26.3, "sq": 55.2, "miou": 23.4}}
#: Table 4, class-agnostic rows (semantic oracle, frustum): name -> (PQ, PQ-things, PQ-stuff, SQ).
TABLE4_PSEUDO: dict[str, tuple[float, ...]] = {
    "NMS area": (46.0, 49.7, 43.4, 72.1), "NMS score": (28.5, 19.4, 35.0, 71.9),
    "+erosion": (42.2, 45.6, 39.6, 69.4), "+DBS filter": (46.7, 76.8, 24.8, 70.3),
    "+DBS replace": (48.7, 53.1, 45.4, 73.7), "SAL model": (70.7, 75.4, 67.3, 81.9),
}
#: Table 4, zero-shot rows: "<method>/<frustum|full>/<vocab>" -> PQ (lifted = SAM+DBS+CLIP)
TABLE4_ZERO_SHOT: dict[str, float] = {"SAL/frustum/semantic_kitti": 33.1, "lifted/frustum/semantic_kitti": 27.5,
                                      "SAL/full/semantic_kitti": 24.8, "lifted/full/semantic_kitti": 8.2,
                                      "SAL/frustum/super": 63.9, "lifted/frustum/super": 51.1,
                                      "SAL/full/super": 48.5, "lifted/full/super": 11.5}
#: Table A.2: super-class PQ of SAL with / without prompt engineering
TABLE_A2_SUPER_PQ: dict[str, float] = {"with": 48.5, "without": 27.4}


@dataclass(frozen=True)
class Ref:
    """One measured quantity: ``table`` (a :class:`~sal_lite.experiments.results.Table` name),
    ``row`` (variant), ``metric``; ``minus`` makes it the difference ``self - minus``; ``scale``
    multiplies it (e.g. 0.8 × the GT-trained model's PQ)."""

    table: str
    row: str
    metric: str
    minus: "Ref | None" = None
    scale: float = 1.0


@dataclass(frozen=True)
class Ordering:
    """One ordering of the paper: quantity ``a`` ``relation`` quantity ``b``.

    paper_a, paper_b: the paper's values of the same quantities (percent)."""

    name: str
    group: str
    a: Ref
    b: Ref
    paper_a: float
    paper_b: float
    relation: str = ">"
    positive: bool = False     # also require a > 0 (a gap that "grows" must be a gap in SAL's favour)
    central: bool = False      # one of the paper's central claims (abstract / §1), not a side ordering

    def holds(self, x: float, y: float) -> bool:
        ok = x > y if self.relation == ">" else x < y
        return ok and (x > 0 or not self.positive)


def _ps(name: str, metric: str = "pq") -> Ref:
    return Ref("pseudo_labels", name, metric)


def _zs(method: str, where: str, vocab: str = "semantic_kitti", table: str = "zero_shot") -> Ref:
    return Ref(table, f"{method}/{where}", f"{vocab}/pq")


def _t2(name: str) -> Ref:
    return Ref("scaling", name, "full/pq_present")


def _t1(name: str) -> Ref:
    return Ref("partial_labels", name, "full/pq_present")   # headline: classes present in GT (all 19 on the full cloud of 12 scans)


_PS, _T1, _ZS, _LP = "pseudo-labels (Tab. 4)", "partial labels (Tab. 1)", "zero-shot (Tab. 4)", "linear probe (Tab. 3)"
_T2 = "scaling (Tab. 2)"
P1, P2, P3, P4 = TABLE1_PQ, TABLE2_PQ, TABLE3, TABLE4_PSEUDO
Z = TABLE4_ZERO_SHOT

ORDERINGS: tuple[Ordering, ...] = (
    Ordering("NMS by area > NMS by score", _PS, _ps("NMS area"), _ps("NMS score"), P4["NMS area"][0], P4["NMS score"][0]),
    Ordering("NMS area > +erosion", _PS, _ps("NMS area"), _ps("+erosion"), P4["NMS area"][0], P4["+erosion"][0]),
    Ordering("DBS filter: things up", _PS, _ps("+DBS filter", "pq_things"), _ps("NMS area", "pq_things"),
             P4["+DBS filter"][1], P4["NMS area"][1]),
    Ordering("DBS filter: stuff down", _PS, _ps("+DBS filter", "pq_stuff"), _ps("NMS area", "pq_stuff"),
             P4["+DBS filter"][2], P4["NMS area"][2], "<"),
    Ordering("DBS replace > NMS area", _PS, _ps("+DBS replace"), _ps("NMS area"), P4["+DBS replace"][0],
             P4["NMS area"][0]),
    Ordering("SAL model > its pseudo-labels", _PS, _ps("SAL model"), _ps("+DBS replace"), P4["SAL model"][0],
             P4["+DBS replace"][0], central=True),
    Ordering("frustum filter > naive", _T1, _t1("filter"), _t1("naive"), P1["filter"], P1["naive"]),
    Ordering("+FrankenFrustum > frustum", _T1, _t1("franken"), _t1("filter"), P1["franken"], P1["filter"]),
    Ordering("+mix > +FrankenFrustum", _T1, _t1("mix"), _t1("franken"), P1["mix"], P1["franken"]),
    Ordering("GT-trained > pseudo-trained", _T1, _t1("gt"), _t1("mix"), P1["gt"], P1["mix"]),
    Ordering("pseudo-trained >= 80 % of GT-trained", _T1, _t1("mix"), Ref("partial_labels", "gt", "full/pq_present", scale=0.8),
             P1["mix"], 0.8 * P1["gt"], central=True),
    Ordering("SAL > lifted, frustum", _ZS, _zs("SAL", "frustum"), _zs("lifted", "frustum"),
             Z["SAL/frustum/semantic_kitti"], Z["lifted/frustum/semantic_kitti"], central=True),
    Ordering("SAL > lifted, full cloud", _ZS, _zs("SAL", "full"), _zs("lifted", "full"),
             Z["SAL/full/semantic_kitti"], Z["lifted/full/semantic_kitti"], central=True),
    Ordering("gap grows on the full cloud", _ZS,
             Ref("zero_shot", "SAL/full", "semantic_kitti/pq", minus=_zs("lifted", "full")),
             Ref("zero_shot", "SAL/frustum", "semantic_kitti/pq", minus=_zs("lifted", "frustum")),
             Z["SAL/full/semantic_kitti"] - Z["lifted/full/semantic_kitti"],
             Z["SAL/frustum/semantic_kitti"] - Z["lifted/frustum/semantic_kitti"], positive=True),
    Ordering("super-classes > default", _ZS, _zs("SAL", "full", "super"), _zs("SAL", "full"),
             Z["SAL/full/super"], Z["SAL/full/semantic_kitti"]),
    Ordering("prompt engineering helps (super)", "zero-shot (Tab. A.2)", _zs("SAL", "full", "super"),
             _zs("SAL", "full", "super", table="zero_shot_noeng"), TABLE_A2_SUPER_PQ["with"],
             TABLE_A2_SUPER_PQ["without"]),
    # Table 2's query and data rows train the sparse recipe: they compare with its 300-query rows,
    # mix_sparse / gt_sparse (scaling.ROWS)
    Ordering("pseudo-labels: 300 queries > 100", _T2, _t2("mix_sparse"), _t2("mix_q100"), P2["mix"], P2["mix_q100"]),
    Ordering("queries help pseudo more than GT", _T2, Ref("scaling", "mix_sparse", "full/pq_present", minus=_t2("mix_q100")),
             Ref("scaling", "gt_sparse", "full/pq_present", minus=_t2("gt_q100")), P2["mix"] - P2["mix_q100"],
             P2["gt"] - P2["gt_q100"]),
    Ordering("more pseudo-labelled data helps", _T2, _t2("bigtrain"), _t2("mix_sparse"), P2["bigtrain"], P2["mix"]),
    Ordering("token loss helps the linear probe", _LP, Ref("linear_probe", "with", "full/pq"),
             Ref("linear_probe", "without", "full/pq"), P3["with"]["pq"], P3["without"]["pq"]),
    Ordering("zero-shot beats the probe without token loss", _LP, _zs("SAL", "full"),
             Ref("linear_probe", "without", "full/pq"), Z["SAL/full/semantic_kitti"], P3["without"]["pq"]),
)

"""The reproduction report: the paper's orderings checked on our numbers (paper §4).

On synthetic samples the absolute numbers differ from the paper's (other sensor, other
images, LiteSAM and LiteCLIP instead of SAM and CLIP), so what a reproduction can
show is whether each **ordering** the paper reports holds (docs/design.md §3). The orderings and
the paper's values are :data:`sal_lite.experiments.paper.ORDERINGS`; our numbers are a
:class:`~sal_lite.experiments.results.Results` (tables ``pseudo_labels``, ``partial_labels``,
``linear_probe``, ``zero_shot``, ``zero_shot_noeng``). :func:`verdict` says "yes" / "no" for
our numbers — "yes" only beyond the seed spread where a side depends on a training seed
(table ``seeds``; "within spread" / "one seed" otherwise) — and "not measured" only where a
whole table is absent (or holds NaN: a run with nothing to measure); a table that is present but lacks the row or metric raises
:class:`~sal_lite.experiments.results.ResultError`.
"""
from __future__ import annotations

import math
from typing import Collection, Mapping, Sequence

from .paper import ORDERINGS, Ordering, Ref
from .results import Results


def value(ours: Results, ref: Ref, not_run: Collection[str] = ()) -> float:
    """Our number (percent) for ``ref``; NaN when its table is absent or its row is one of
    ``not_run`` (variants the caller knows were not computed, e.g. no SAL checkpoint); raises
    if the table is there but the row / metric is not."""
    if not isinstance(ours, Results):
        raise TypeError(f"our numbers must be sal_lite.experiments.results.Results, got {type(ours).__name__} "
                        f"(a plain dict of numbers is no longer read: build Tables)")
    if ref.table not in ours or ref.row in not_run:
        return math.nan
    v = ours[ref.table].value(ref.row, ref.metric) * ref.scale
    return v - value(ours, ref.minus, not_run) if ref.minus is not None else v


#: verdicts; only :data:`YES` counts as reproduced
YES, NO, WITHIN, ONE_SEED, NOT_MEASURED = "yes", "no", "within spread", "one seed", "not measured"


def seeded(ref: Ref) -> bool:
    """Whether ``ref``'s quantity depends on a model's training seed: Tables 1 and 2, the probe, the SAL
    model's row of the pseudo-label table and the SAL rows of the zero-shot tables do; the
    pseudo-label engine and the lifted baseline
    (fixed LiteSAM / LiteCLIP weights, no training here) do not."""
    if ref.minus is not None and seeded(ref.minus):
        return True
    return (ref.table in ("partial_labels", "scaling", "linear_probe") or (ref.table == "pseudo_labels" and ref.row == "SAL model")
            or (ref.table.startswith("zero_shot") and ref.row.startswith("SAL/")))


def estimate(ours: Results, ref: Ref, not_run: Collection[str] = ()) -> tuple[float, float | None]:
    """(value, spread) of ``ref``: the mean and standard deviation over training seeds where table
    ``seeds`` holds them (row ``<table>:<row>``, metric and ``"<metric> std"``), else the single
    run's value with spread 0.0 if the quantity has no training seed (:func:`seeded`) and None if it
    has one that was run once. Differences (``minus``) add the spreads in quadrature; ``scale``
    scales both."""
    v, sd = value(ours, Ref(ref.table, ref.row, ref.metric), not_run), (None if seeded(Ref(ref.table, ref.row, ref.metric)) else 0.0)
    key = f"{ref.table}:{ref.row}"
    if "seeds" in ours and key in ours["seeds"] and ref.row not in not_run:
        row = ours["seeds"].row(key)
        if ref.metric in row.values and f"{ref.metric} std" in row.values:
            v, sd = row[ref.metric], row[f"{ref.metric} std"]
    v, sd = v * ref.scale, (None if sd is None else sd * ref.scale)
    if ref.minus is not None:
        w, sw = estimate(ours, ref.minus, not_run)
        v, sd = v - w, (None if sd is None or sw is None else math.hypot(sd, sw))
    return v, sd


def pair(o: Ordering, ours: Results, not_run: Collection[str] = ()) -> tuple[tuple, tuple]:
    """The two sides of ``o`` as (value, spread) (:func:`estimate`), compared like with like: when
    one side depends on a seed that was run once (spread None), both sides are the single runs
    (the shipped seed), not a mean over seeds against one run."""
    ea, eb = estimate(ours, o.a, not_run), estimate(ours, o.b, not_run)
    if ea[1] is None or eb[1] is None:
        return (value(ours, o.a, not_run), None), (value(ours, o.b, not_run), None)
    return ea, eb


def margin(o: Ordering, a: tuple, b: tuple) -> tuple[float, float | None]:
    """(margin, spread) by which ``o`` holds for sides ``a``, ``b`` given as (value, spread): a − b
    for ">", b − a for "<", the two spreads in quadrature (None if either is None). A ``positive``
    ordering (a gap that must also be in a's favour) holds only as far as a > 0 too, so its margin is
    at most a, with a's own spread. The report's verdict (:func:`judge`) and its figure
    (:func:`sal_lite.viz.report.paper_vs_ours`, from the rows' ``margin`` / ``margin_std``) both use it."""
    (x, sx), (y, sy) = a, b
    m, s = (x - y) if o.relation == ">" else (y - x), (None if sx is None or sy is None else math.hypot(sx, sy))
    if o.positive and x < m:
        m, s = x, sx
    return m, s


def judge(o: Ordering, ours: Results, not_run: Collection[str] = ()) -> tuple[str, tuple, tuple]:
    """(:func:`verdict`, side a, side b), the sides as (value, spread) from :func:`pair`."""
    if not o.holds(o.paper_a, o.paper_b):
        raise ValueError(f"ordering {o.name!r}: the paper's own values {o.paper_a} {o.relation} "
                         f"{o.paper_b} do not satisfy it; fix sal_lite/experiments/paper.py")
    (x, sx), (y, sy) = sides = pair(o, ours, not_run)
    if math.isnan(x) or math.isnan(y):
        return (NOT_MEASURED, *sides)
    if not o.holds(x, y):
        return (NO, *sides)
    m, s = margin(o, *sides)
    if s is None:
        return (ONE_SEED, *sides)
    return (YES if m > s else WITHIN, *sides)


def verdict(o: Ordering, ours: Results, not_run: Collection[str] = ()) -> str:
    """"yes" if our numbers show the paper's relation by a :func:`margin` larger than its seed spread
    (the two standard deviations in quadrature; no spread where neither side has a training seed;
    a ``positive`` ordering's margin is at most side a), "within spread" if they show it by less, "one seed" if they show it but a seeded side was run once
    (no spread known: not counted as reproduced), "no" if they do not, "not measured" if either is NaN."""
    return judge(o, ours, not_run)[0]


#: one sentence on why an ordering is not reproduced on the classroom samples (shown only where it is
#: not); written from the notebooks' evidence, not measured by the code
WHY_NOT: dict[str, str] = {
    "NMS by area > NMS by score": "on the four val scans area wins on things but loses on stuff: LiteSAM's whole level "
                                  "often joins two adjacent ground surfaces, which the oracle then gives one class "
                                  "(notebook 04); on eight fresh streets area beats score (README, bench pseudo)",
    "NMS area > +erosion": "erosion by 5 px removes a larger share of our small, low-resolution masks",
    "DBS filter: things up": "the filter keeps only masks some DBSCAN cluster matches at IoU > 0.5, and many correct "
                             "LiteSAM thing masks have no such cluster, so they go with the wrong ones (notebook 04)",
    "DBS replace > NMS area": "few of our masks are replaced (notebook 04), so replace changes little",
    "SAL model > its pseudo-labels": "seed 0 beats them (53.5 vs 45.4 on the sample's val scans, 51.0 vs 48.3 on the "
                                     "12 val scans' frustum), the three seeds do not (44.8 +- 5.5 there): seeds 1 and 2 "
                                     "fit their labels less well (notebook 08, section 2); the paper trains on ~19k "
                                     "scans for 30 epochs, we on 204 for 1020 steps",
    "frustum filter > naive": "one seed each on 12 scans; the naive model is the one the paper expects to fail",
    "+FrankenFrustum > frustum": "it fails when segments that are no target stay in the cloud as negatives of every "
                                 "mask (train --keep-non-targets): a stitched cloud holds four frusta of them "
                                 "(notebook 05, section 5)",
    "+mix > +FrankenFrustum": "the paper's own gap is 0.3 PQ, less than our seed spread of either row",
    "GT-trained > pseudo-trained": "unexpected: GT labels are complete and exact; check the Table 1 file",
    "pseudo-trained >= 80 % of GT-trained": "59 % on the means over three seeds (32.4 vs 55.1; the shipped seed-0 "
                                            "pair 60 %, 53-60 % on four never-tuned streets). The student equals the "
                                            "GT-trained model on things but not on stuff (27.5 vs 65.0 on the "
                                            "sample's val scans): it merges poles, trunks, fence and sidewalk into "
                                            "their neighbours and scores 0 on six stuff classes (notebook 06, "
                                            "appendix), whose labels exist only in the frustum and come in pieces",
    "SAL > lifted, frustum": "inside the frustum the baseline is the teacher itself (its segments and image tokens); "
                             "the student's tokens, from the calibrated segment namer (ours), name its segments less "
                             "well than the teacher's name theirs (naming efficiency 0.47 against 0.66 on 48 scans of "
                             "four never-tuned streets), and its segments there are below the teacher's "
                             "(class-agnostic 52.6 vs 58.1; docs/research_log.md)",
    "SAL > lifted, full cloud": "with the calibrated segment namer (ours) seeds 0 / 1 / 2 give 20.8 / 13.4 / 17.0 vs "
                                "5.9 (the paper's head: 10.4 / 4.6 / 9.1); on 48 scans of four never-tuned streets "
                                "16.7 vs 9.4 (docs/research_log.md)",
    "gap grows on the full cloud": "it grows only as far as SAL beats the baseline on the full cloud (the row above)",
    "super-classes > default": "unexpected: coarser classes are easier for any token; check the super-class GT mapping",
    "prompt engineering helps (super)": "LiteCLIP learnt from captions that use the class and super-class names "
                                        "themselves, so Table E.1's extra prompts add little (notebook 02)",
    "pseudo-labels: 300 queries > 100": "one seed per row, and the +mix rows differ by about their seed spread "
                                        "(2.6 PQ over three seeds of the 300-query row)",
    "queries help pseudo more than GT": "one seed per row; the GT-trained model's seed spread (5.2 PQ) is larger "
                                        "than either gain",
    "more pseudo-labelled data helps": "bigtrain doubles the scans at the same number of steps (the classroom "
                                       "budget), so each scan is seen half as often; the paper trains longer on more data "
                                       "(twice the steps on the same data: +3.1, Table 2's mix_long)",
    "token loss helps the linear probe": "one seed each, and it has flipped with the recipe before (7.3 vs 10.9 PQ "
                                         "with FrankenFrustum on half the steps); the probe is fitted on the segments "
                                         "of only the sample's 12 training scans for both models",
    "zero-shot beats the probe without token loss": "the probe is fitted on only ~500-800 segments of 12 scans, and "
                                                    "LiteCLIP's tokens are weaker than CLIP's",
}


def ordering_rows(ours: Results, orderings: Sequence[Ordering] = ORDERINGS,
                  notes: Mapping[str, str] | None = None, not_run: Collection[str] = ()) -> list[dict]:
    """One dict per ordering: name, group, paper a/b, ours a/b (percent or NaN) and their spreads,
    the :func:`margin` of the paper's and of ours (``paper_margin``, ``margin``, ``margin_std``),
    reproduced (:func:`verdict`), note (``notes[name]``, default :data:`WHY_NOT`, kept only where the
    ordering is not reproduced)."""
    notes, rows = (WHY_NOT if notes is None else notes), []
    for o in orderings:
        v, (a, sa), (b, sb) = judge(o, ours, not_run)
        note = notes.get(o.name, "") if v == NO else SPREAD_NOTE.get(v, "")
        m, sm = margin(o, (a, sa), (b, sb))
        rows.append({"name": o.name, "group": o.group, "central": o.central, "positive": o.positive, "relation": o.relation, "paper_a": o.paper_a,
                     "paper_b": o.paper_b, "ours_a": a, "ours_b": b, "std_a": sa, "std_b": sb,
                     "paper_margin": margin(o, (o.paper_a, 0.0), (o.paper_b, 0.0))[0], "margin": m, "margin_std": sm,
                     "reproduced": v, "note": note})
    return rows


#: the note of an ordering that holds but is not counted as reproduced
SPREAD_NOTE = {WITHIN: "holds, but by less than the seed spread (table 'seeds')",
               ONE_SEED: "holds on one training seed; no spread measured for this row"}


def _f(v: float, sd: float | None = None) -> str:
    return "n/a" if v != v else (f"{v:.1f}±{sd:.1f}" if sd else f"{v:.1f}")


def markdown_table(rows: Sequence[dict]) -> str:
    """The ordering rows as a Markdown table."""
    lines = ["| group | ordering | paper | ours | reproduced | note |", "|---|---|---|---|---|---|"]
    for r in rows:
        rel = r["relation"]
        name = f"**{r['name']}** (central claim)" if r.get("central") else r["name"]
        lines.append(f"| {r['group']} | {name} | {r['paper_a']:.1f} {rel} {r['paper_b']:.1f} | "
                     f"{_f(r['ours_a'], r.get('std_a'))} vs {_f(r['ours_b'], r.get('std_b'))} | {r['reproduced']} | {r['note']} |")
    return "\n".join(lines)


def text_table(rows: Sequence[dict], split: bool = False) -> str:
    """The ordering rows as fixed-width text (for notebooks); ``split``: the paper's central claims
    first, then the secondary orderings, each block with its count of reproduced rows."""
    def block(rs):
        lines = [f"{'ordering':<38}{'paper':>14}{'ours':>22}  reproduced"]
        for r in rs:
            paper = f"{r['paper_a']:.1f} {r['relation']} {r['paper_b']:.1f}"
            ours = _f(r['ours_a'], r.get('std_a')) + ' vs ' + _f(r['ours_b'], r.get('std_b'))
            lines.append(f"{r['name']:<38}{paper:>14}{ours:>22}  {r['reproduced']}")
        return lines
    if split:
        out = []
        for title, rs in (("central claims", [r for r in rows if r.get("central")]),
                          ("secondary orderings", [r for r in rows if not r.get("central")])):
            n = sum(r["reproduced"] == "yes" for r in rs)
            out += [f"{title}: {n} of {len(rs)} reproduced"] + block(rs) + [""]
        lines = out[:-1]
    else:
        lines = block(rows)
    why = [f"- {r['name']}: {r['note']}" for r in rows if r.get("note") and r["reproduced"] == NO]
    return "\n".join(lines + (["", "why not:"] + why if why else []))


#: the shipped file of the tables notebook 08 computes from the samples (Table 4's pseudo-label and
#: zero-shot rows, Table A.2), written by ``python -m sal_lite report --measure --ship``
CLAIMS_FILE = "claims_classroom.json"
#: the verdicts as the claims table words them
VERDICT_WORDS = {YES: "**yes**", NO: "no", WITHIN: "holds, within the seed spread", ONE_SEED: "holds on one seed",
                 NOT_MEASURED: "not measured"}


def measure_claims(scans: Sequence[str] | None = None) -> Results:
    """The tables notebook 08 computes live from the shipped samples and models, for ``scans``
    (default: the sample's 4 validation scans): ``pseudo_labels`` (the classroom engine's Table 4
    variants + the shipped SAL model, frustum), ``zero_shot`` and ``zero_shot_noeng`` (SAL vs the
    lifted baseline, Table 4 / A.2). ≈ 1 min on two cores."""
    import numpy as np
    import torch
    from ..data import load_sequence, samples
    from ..lidar.engine import build_stages, get_config, with_mask_cache
    from ..model.sources import checkpoint_source
    from ..tokens import get_encoder
    from . import prompt_engineering
    from . import zero_shot as zs
    from .results import results
    np.random.seed(0)
    torch.set_num_threads(1)                                          # as notebook 08
    scans = list(samples.VAL_SCANS if scans is None else scans)
    seq = load_sequence(samples.kitti_sequence())
    frames = [seq.frame(s, images=True, labels=True) for s in scans]
    encoder = get_encoder()
    ckpt = samples.checkpoint("pseudo")
    sal = checkpoint_source(ckpt, encoder)
    t4 = zs.pseudo_label_scores(frames, with_mask_cache(build_stages(get_config("classroom"))))
    t4["SAL model"] = zs.model_scores(frames, sal)
    sources = {"SAL": sal, zs.PAPER_LOSS: checkpoint_source(ckpt, encoder, token_head="shared"),
               "lifted": str(samples.pseudo_dir())}
    z, _ = zs.zero_shot(seq, sources, encoder, scans)
    z_ne, _ = prompt_engineering.without_prompt_engineering(seq, sources, encoder, scans)
    return results(zs.pseudo_label_table(t4), z, z_ne, meta={
        "scans": scans, "checkpoint": ckpt.name, "encoder": encoder.name, "engine_preset": "classroom",
        "command": "python -m sal_lite report --measure --ship"})


def shipped_results() -> Results:
    """Every table the claims rest on, from the shipped files of ``sal_lite/assets``: Table 1 + seeds +
    the probe (``table1_classroom.json``), Table 2 (``table2_classroom.json``) and the live tables of
    notebook 08 (:data:`CLAIMS_FILE`); an absent file leaves its orderings "not measured"."""
    from ..data import samples
    from .results import read_results, results
    out = results()
    for name in (CLAIMS_FILE, samples.TABLE1_FILE, samples.TABLE2_FILE):
        path = samples.asset(name, must_exist=False)
        if path.is_file():
            out = out | read_results(path)
    return out


def claims_table(rows: Sequence[dict]) -> str:
    """"The paper's claims at a glance": one Markdown row per ordering (central claims first, in
    bold): claim | paper | ours (mean ± std over training seeds where they were run) | reproduced?"""
    def side(v, sd):
        return "n/a" if v != v else (f"{v:.1f} ± {sd:.1f}" if sd else f"{v:.1f}")
    lines = ["| claim | paper | ours | reproduced? |", "|---|---|---|---|"]
    for r in sorted(rows, key=lambda r: not r.get("central")):
        name = f"**{r['name']}**" if r.get("central") else r["name"]
        rel = "≥" if ">=" in r["name"] else r["relation"]
        lines.append(f"| {name} ({r['group']}) | {r['paper_a']:.1f} {rel} {r['paper_b']:.1f} | "
                     f"{side(r['ours_a'], r.get('std_a'))} vs {side(r['ours_b'], r.get('std_b'))} | "
                     f"{VERDICT_WORDS[r['reproduced']]} |")
    n = [r["reproduced"] for r in rows]
    lines += ["", f"{n.count(YES)} of {len(n)} reproduced beyond the seed spread; {n.count(WITHIN) + n.count(ONE_SEED)} "
              f"more hold within the spread or on one seed; {n.count(NO)} do not hold"
              + (f"; {n.count(NOT_MEASURED)} not measured" if NOT_MEASURED in n else "") + "."]
    return "\n".join(lines)

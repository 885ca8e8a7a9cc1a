"""The ordering logic of the reproduction report (sal_lite.experiments.report) and the typed
results it reads (sal_lite.experiments.results), on hand-made inputs."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from sal_lite.experiments import paper
from sal_lite.experiments.paper import ORDERINGS, Ordering, Ref
from sal_lite.experiments.report import markdown_table, ordering_rows, value, verdict
from sal_lite.experiments.results import (ResultError, Results, Row, Table, read_results, results,
                                          write_results)

A, B, C, D = (Ref("x", v, "pq") for v in "abcd")
GT = Ordering("a beats b", "g", A, B, 50.0, 20.0)
LESS = Ordering("stuff down", "g", A, B, 10.0, 40.0, "<")
GAP = Ordering("gap grows", "g", Ref("x", "a", "pq", minus=B), Ref("x", "c", "pq", minus=D), 16.6, 5.6,
               positive=True)


def ours(**pq: float) -> Results:
    return results(Table("x", "Table X", "PQ %", tuple(Row(k, {"pq": v}) for k, v in pq.items())))


def test_verdict_yes_no_and_not_measured():
    assert verdict(GT, ours(a=3.0, b=2.9)) == "yes"
    assert verdict(GT, ours(a=2.9, b=3.0)) == "no"
    assert verdict(GT, ours(a=3.0, b=3.0)) == "no"              # a tie does not reproduce ">"
    assert verdict(GT, ours(a=3.0, b=math.nan)) == "not measured"   # run, nothing to measure
    assert verdict(GT, results()) == "not measured"              # the table was not computed


def test_a_missing_row_is_an_error_not_nan():
    with pytest.raises(ResultError, match=r"table 'x'.*no row 'b' \(rows: a\)"):
        verdict(GT, ours(a=3.0))
    t1 = results(Table("partial_labels", "Table 1", "PQ %",
                       tuple(Row(k, {"full/pq_present": 10.0}) for k in ("naive", "filter", "franken", "mix"))))
    with pytest.raises(ResultError, match="no row 'gt'"):               # Table 1 without its GT row
        ordering_rows(t1, [o for o in ORDERINGS if o.group.startswith("partial")])
    with pytest.raises(ResultError, match="no metric 'full/pq_present'"):
        value(results(Table("partial_labels", "Table 1", "PQ %", (Row("gt", {"full/pq": 1.0}),))),
              Ref("partial_labels", "gt", "full/pq_present"))


def test_fractions_and_unknown_layouts_are_refused(tmp_path):
    with pytest.raises(ResultError, match="percent only"):
        Table("partial_labels", "Table 1", "PQ", (Row("naive", {"full/pq_present": 0.4}),), unit="fraction")
    old = {"naive": 0.4, "frustum": 0.9, "GT": 1.0}                     # the layout once read as 40 / 90 / 100
    (tmp_path / "t.json").write_text(json.dumps(old))
    with pytest.raises(ResultError, match="expected a 'sal_lite.table/1' result layout"):
        read_results(tmp_path / "t.json")
    with pytest.raises(TypeError, match="Results"):
        value(old, Ref("partial_labels", "naive", "full/pq_present"))
    with pytest.raises(FileNotFoundError, match="absent.json"):
        read_results(tmp_path / "absent.json")


def test_results_round_trip_keeps_values_and_nan(tmp_path):
    res = results(Table("x", "Table X", "PQ %", (Row("a", {"pq": 12.5, "sq": math.nan}, {"cmd": "c"}),)),
                  meta={"seed": 0})
    back = read_results(write_results(tmp_path / "r.json", res))
    assert back["x"].value("a", "pq") == 12.5 and math.isnan(back["x"].value("a", "sq"))
    assert back["x"].row("a").info == {"cmd": "c"} and back.meta == {"seed": 0}


def test_verdict_less_than():
    assert verdict(LESS, ours(a=1.0, b=2.0)) == "yes"
    assert verdict(LESS, ours(a=2.0, b=1.0)) == "no"


def test_gap_ordering_uses_differences_and_needs_a_positive_gap():
    o = ours(a=30.0, b=10.0, c=25.0, d=20.0)                       # gaps 20 > 5
    assert value(o, GAP.a) == pytest.approx(20.0)
    assert verdict(GAP, o) == "yes"
    assert verdict(GAP, ours(a=0.0, b=0.8, c=0.0, d=2.2)) == "no"  # gaps -0.8 > -2.2, but SAL loses


def test_paper_values_must_satisfy_their_own_ordering():
    bad = Ordering("wrong", "g", A, B, 10.0, 20.0)
    with pytest.raises(ValueError, match="paper's own values"):
        verdict(bad, ours(a=1.0, b=0.0))
    for o in ORDERINGS:                                              # every shipped ordering is consistent
        assert verdict(o, results()) == "not measured"


def test_rows_and_markdown_carry_the_numbers():
    notes = {"a beats b": "why", "stuff down": "because"}
    rows = ordering_rows(ours(a=12.34, b=5.0), [GT, LESS], notes)
    assert [r["reproduced"] for r in rows] == ["yes", "no"]
    assert [r["note"] for r in rows] == ["", "because"]         # the "why not" only where not reproduced
    md = markdown_table(rows)
    assert "| g | a beats b | 50.0 > 20.0 | 12.3 vs 5.0 | yes |  |" in md
    assert "| g | stuff down | 10.0 < 40.0 | 12.3 vs 5.0 | no | because |" in md


def test_zero_shot_rows_become_a_percent_table():
    from sal_lite.experiments.zero_shot import ZS_METRICS, zero_shot_result
    r = {"method": "SAL", "frustum": False} | {f"{v}/{m}": 0.1 for v in ("semantic_kitti", "super") for m in ZS_METRICS}
    r |= {"super/pq": 0.485, "semantic_kitti/pq": 0.248}
    t = zero_shot_result([r])
    assert t.value("SAL/full", "super/pq") == pytest.approx(48.5)
    o = next(o for o in ORDERINGS if o.name == "super-classes > default")
    assert verdict(o, results(t)) == "one seed"          # SAL rows depend on a training seed run once


def _seeds(**rows):
    """A ``seeds`` table: row -> {metric: (mean, std)}."""
    return Table("seeds", "x", "mean / std", tuple(Row(k, {m: v for mm, (a, sd) in ms.items()
                                                         for m, v in ((mm, a), (f"{mm} std", sd))})
                                              for k, ms in rows.items()))


def test_an_ordering_is_reproduced_only_beyond_the_seed_spread():
    from sal_lite.experiments.report import estimate
    gt_beats_mix = next(o for o in ORDERINGS if o.name == "GT-trained > pseudo-trained")
    t1 = Table("partial_labels", "Table 1", "PQ %", (Row("mix", {"full/pq_present": 20.0}), Row("gt", {"full/pq_present": 40.0})))
    assert verdict(gt_beats_mix, results(t1)) == "one seed"
    # the seed means replace the single runs; a gap of 10 equal to hypot(6, 8) = 10 is not beyond it
    sd = _seeds(**{"partial_labels:mix": {"full/pq_present": (20.0, 6.0)}, "partial_labels:gt": {"full/pq_present": (30.0, 8.0)}})
    assert estimate(results(t1, sd), gt_beats_mix.a) == (30.0, 8.0)
    assert verdict(gt_beats_mix, results(t1, sd)) == "within spread"
    sd2 = _seeds(**{"partial_labels:mix": {"full/pq_present": (20.0, 3.0)}, "partial_labels:gt": {"full/pq_present": (30.0, 4.0)}})
    assert verdict(gt_beats_mix, results(t1, sd2)) == "yes"                          # 10 > 5
    eighty = next(o for o in ORDERINGS if o.name.startswith("pseudo-trained >= 80"))
    assert estimate(results(t1, sd2), eighty.b) == (pytest.approx(24.0), pytest.approx(3.2))   # 0.8 x (30 ± 4)
    # the lifted baseline has no training seed: spread 0, so SAL's own spread decides
    o = next(o for o in ORDERINGS if o.name == "SAL > lifted, frustum")
    zs = Table("zero_shot", "Table 4", "PQ %", (Row("SAL/frustum", {"semantic_kitti/pq": 30.0}),
                                                Row("lifted/frustum", {"semantic_kitti/pq": 27.0})))
    assert estimate(results(zs), o.b) == (27.0, 0.0)
    for std, want in ((2.0, "yes"), (4.0, "within spread")):
        s = _seeds(**{"zero_shot:SAL/frustum": {"semantic_kitti/pq": (30.0, std)}})
        assert verdict(o, results(zs, s)) == want
    # the pseudo-label engine is deterministic: a plain yes
    area = next(o for o in ORDERINGS if o.name == "NMS by area > NMS by score")
    ps = Table("pseudo_labels", "Table 4", "PQ %", (Row("NMS area", {"pq": 40.0}), Row("NMS score", {"pq": 39.9})))
    assert verdict(area, results(ps)) == "yes"


def test_shipped_table1_file_reads_and_orders():
    from sal_lite.experiments.partial_labels import CONTROLS, TABLE1_ROWS, load_result
    res = load_result()
    assert res["partial_labels"].variants[1:] == [*TABLE1_ROWS, "mix_notoken", *CONTROLS]
    for v in res["partial_labels"].variants[1:]:          # the per-class values average to the headline number
        per_class = res["partial_labels"].row(v).nested("class_full")
        assert np.mean(list(per_class.values())) == pytest.approx(res["partial_labels"].value(v, "full/pq_present"), abs=0.01)
    assert res["partial_labels"].value("mix", "full/pq_present") == pytest.approx(34.9)   # the shipped pseudo-trained model (notebook 06 recomputes it live)
    rows = ordering_rows(res, [o for o in ORDERINGS if o.group.startswith(("partial", "linear probe (Tab. 3)"))
                               and "zero-shot" not in o.name])
    assert [r["reproduced"] for r in rows] != [] and "not measured" not in [r["reproduced"] for r in rows]
    assert set(paper.TABLE1_PQ) == set(TABLE1_ROWS)


def test_central_claims_come_first_and_the_80_percent_claim_scales_gt():
    from sal_lite.experiments.report import text_table
    eighty = next(o for o in ORDERINGS if o.name.startswith("pseudo-trained >= 80"))
    assert eighty.central and eighty.paper_b == pytest.approx(0.8 * 69.0)
    t1 = results(Table("partial_labels", "Table 1", "PQ %",
                       (Row("mix", {"full/pq_present": 40.0}), Row("gt", {"full/pq_present": 49.0}))))
    assert value(t1, eighty.b) == pytest.approx(39.2) and verdict(eighty, t1) == "one seed"   # 40 >= 0.8 x 49, one seed
    t1b = results(Table("partial_labels", "Table 1", "PQ %",
                        (Row("mix", {"full/pq_present": 39.0}), Row("gt", {"full/pq_present": 49.0}))))
    assert verdict(eighty, t1b) == "no"
    central = Ordering("a beats b", "g", A, B, 50.0, 20.0, central=True)
    txt = text_table(ordering_rows(ours(a=3.0, b=2.0, c=1.0, d=0.0), [LESS, central, GT]), split=True)
    assert txt.index("central claims: 1 of 1 reproduced") < txt.index("secondary orderings: 1 of 2 reproduced")
    assert [o.name for o in ORDERINGS if o.central] == ["SAL model > its pseudo-labels",
                                                         "pseudo-trained >= 80 % of GT-trained",
                                                         "SAL > lifted, frustum", "SAL > lifted, full cloud"]


def test_a_gap_whose_seed_error_bar_crosses_zero_is_not_reproduced():
    """'gap grows on the full cloud' (a positive ordering): the gap must also be in SAL's favour, so
    its margin is at most that gap; 2.1 ± 3.0 crosses zero: within the spread, as the figure shows it."""
    from sal_lite.experiments.report import margin
    res = ours(a=10.4, b=5.9, c=10.6, d=32.1) | results(_seeds(**{"x:a": {"pq": (8.0, 3.0)}, "x:c": {"pq": (9.9, 2.9)}}))
    assert verdict(GAP, res) == "within spread"
    [row] = ordering_rows(res, [GAP])
    assert (row["margin"], row["margin_std"]) == (pytest.approx(2.1), pytest.approx(3.0))   # the figure's bar and error bar
    assert row["paper_margin"] == pytest.approx(16.6 - 5.6)
    assert margin(GAP, (2.1, 3.0), (-22.2, 2.9)) == (pytest.approx(2.1), 3.0)        # capped at a, with a's spread
    assert margin(GAP, (20.0, 1.0), (5.0, 1.0)) == (pytest.approx(15.0), pytest.approx(2 ** 0.5))
    far = ours(a=10.4, b=5.9, c=10.6, d=32.1) | results(_seeds(**{"x:a": {"pq": (12.0, 3.0)}, "x:c": {"pq": (9.9, 2.9)}}))
    assert verdict(GAP, far) == "yes"                                              # gap 6.1 > 3.0


def test_figure_draws_the_verdicts_margins():
    import matplotlib
    matplotlib.use("Agg")
    from sal_lite.viz.report import paper_vs_ours
    res = ours(a=10.4, b=5.9, c=10.6, d=32.1) | results(_seeds(**{"x:a": {"pq": (8.0, 3.0)}, "x:c": {"pq": (9.9, 2.9)}}))
    ax = paper_vs_ours(ordering_rows(res, [GAP, GT])).axes[0]
    from matplotlib.container import BarContainer
    ours_bars = [c for c in ax.containers if isinstance(c, BarContainer)][1]
    assert [round(b.get_width(), 1) for b in ours_bars] == [2.1, 2.1]             # GAP capped at a; GT: 8.0 - 5.9
    assert ours_bars[0].get_facecolor()[:3] == pytest.approx(matplotlib.colors.to_rgb("tab:orange"))


def _readme_claims() -> str:
    from pathlib import Path
    text = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    begin, end = "<!-- claims:begin -->", "<!-- claims:end -->"
    assert begin in text and end in text, "README.md: the claims table's marker comments are missing"
    return text.split(begin, 1)[1].split(end, 1)[0].strip()


def test_readme_claims_table_is_the_report_commands_output(capsys):
    """The README's "claims at a glance" equals `python -m sal_lite report --markdown` on the shipped files."""
    from sal_lite.cli import main
    assert main(["report", "--markdown"]) == 0
    printed = capsys.readouterr().out.strip()
    assert _readme_claims() == printed, "README.md is stale: paste the output of python -m sal_lite report --markdown"
    assert "not measured" not in printed and printed.count("\n| ") == 21      # one row per ordering, every one measured


def test_shipped_claims_file_equals_a_live_measurement():
    """sal_lite/assets/claims_classroom.json holds what `report --measure` computes now (≈ 30 s)."""
    from sal_lite.data import samples
    from sal_lite.experiments.report import CLAIMS_FILE, measure_claims
    shipped, live = read_results(samples.asset(CLAIMS_FILE)), measure_claims()
    assert list(shipped.tables) == list(live.tables) == ["pseudo_labels", "zero_shot", "zero_shot_noeng"]
    for name, t in live.tables.items():
        for r in t.rows:
            for m, v in r.values.items():
                assert shipped[name].value(r.variant, m) == pytest.approx(v, abs=1e-6), (name, r.variant, m)


"""The ordering logic of the reproduction report (sal_lite.report) on hand-made inputs."""
from __future__ import annotations

import math

import pytest

from sal_lite.report import (ORDERINGS, Ordering, flatten_table1, flatten_zero_shot, markdown_table,
                             ordering_rows, value, verdict)

GT = Ordering("a beats b", "g", "x/a", "x/b", 50.0, 20.0)
LESS = Ordering("stuff down", "g", "x/a", "x/b", 10.0, 40.0, "<")
GAP = Ordering("gap grows", "g", "x/a - x/b", "x/c - x/d", 16.6, 5.6, positive=True)


def test_verdict_yes_no_and_missing():
    assert verdict(GT, {"x/a": 3.0, "x/b": 2.9}) == "yes"
    assert verdict(GT, {"x/a": 2.9, "x/b": 3.0}) == "no"
    assert verdict(GT, {"x/a": 3.0, "x/b": 3.0}) == "no"          # a tie does not reproduce ">"
    assert verdict(GT, {"x/a": 3.0}) == "not measured"
    assert verdict(GT, {"x/a": 3.0, "x/b": math.nan}) == "not measured"


def test_verdict_less_than():
    assert verdict(LESS, {"x/a": 1.0, "x/b": 2.0}) == "yes"
    assert verdict(LESS, {"x/a": 2.0, "x/b": 1.0}) == "no"


def test_gap_ordering_uses_differences_and_needs_a_positive_gap():
    ours = {"x/a": 30.0, "x/b": 10.0, "x/c": 25.0, "x/d": 20.0}     # gaps 20 > 5
    assert value(ours, GAP.a) == pytest.approx(20.0)
    assert verdict(GAP, ours) == "yes"
    neg = {"x/a": 0.0, "x/b": 0.8, "x/c": 0.0, "x/d": 2.2}          # gaps -0.8 > -2.2, but SAL loses
    assert verdict(GAP, neg) == "no"


def test_paper_values_must_satisfy_their_own_ordering():
    bad = Ordering("wrong", "g", "x/a", "x/b", 10.0, 20.0)
    with pytest.raises(ValueError, match="paper's own values"):
        verdict(bad, {"x/a": 1.0, "x/b": 0.0})
    for o in ORDERINGS:                                              # every shipped ordering is consistent
        assert verdict(o, {}) == "not measured"


def test_rows_and_markdown_carry_the_numbers():
    notes = {"a beats b": "why", "stuff down": "because"}
    rows = ordering_rows({"x/a": 12.34, "x/b": 5.0}, [GT, LESS], notes)
    assert [r["reproduced"] for r in rows] == ["yes", "no"]
    assert [r["note"] for r in rows] == ["", "because"]         # the "why not" only where not reproduced
    md = markdown_table(rows)
    assert "| g | a beats b | 50.0 > 20.0 | 12.3 vs 5.0 | yes |  |" in md
    assert "| g | stuff down | 10.0 < 40.0 | 12.3 vs 5.0 | no | because |" in md


def test_flatten_table1_aliases_and_fraction_scaling():
    t = {"rows": [{"name": "naive", "pq": 0.1}, {"name": "frustum filter", "pq": 0.3},
                  {"name": "+FrankenFrustum", "pq": 0.35}, {"name": "GT", "pq": 0.5}]}
    out = flatten_table1(t)
    assert out == pytest.approx({"t1/naive": 10.0, "t1/frustum": 30.0, "t1/+FF": 35.0, "t1/GT": 50.0})
    assert flatten_table1({"naive": 22.2, "+mix": {"PQ": 62.8}}) == pytest.approx({"t1/naive": 22.2, "t1/+mix": 62.8})


def test_flatten_zero_shot_keys():
    rows = [{"method": "SAL", "frustum": False, "super/pq": 0.485, "semantic_kitti/pq": 0.248}]
    out = flatten_zero_shot(rows)
    assert out == pytest.approx({"zs/SAL/full/super/pq": 48.5, "zs/SAL/full/semantic_kitti/pq": 24.8})
    o = next(o for o in ORDERINGS if o.name == "super-classes > default")
    assert verdict(o, out) == "yes"


def test_flatten_table1_reads_the_model_table1_format():
    t = {"preset": "classroom", "paper_table1_pq": {"naive": 22.2}, "pseudo_labels": {"frustum": {"pq_all": 9.0}},
         "naive": {"full": {"pq_all": 5.0, "pq_present": 9.0}}, "filter": {"full": {"pq_all": 20.0}},
         "franken": {"full": {"pq_all": 21.0}}, "mix": {"full": {"pq_all": 19.0}}, "gt": {"full": {"pq_all": 30.0}}}
    out = flatten_table1(t)
    assert out == pytest.approx({"t1/naive": 5.0, "t1/frustum": 20.0, "t1/+FF": 21.0, "t1/+mix": 19.0, "t1/GT": 30.0})
    small = {k: {"full": {"pq_all": 0.5}} for k in ("naive", "filter", "gt")}   # already percent: never x100
    assert flatten_table1(small)["t1/GT"] == pytest.approx(0.5)
    mix = next(o for o in ORDERINGS if o.name == "+mix > +FrankenFrustum")
    assert verdict(mix, out) == "no"


def test_reproduce_trains_table1s_variants_under_the_paper_names():
    """reproduce trains with sal_lite.model.table1's own variants (one training call; their
    equality with the train CLI is tests/test_train_variants.py) and reports them under the
    names of the paper's Table 1."""
    from sal_lite.model import table1
    from sal_lite.report import PAPER_TABLE1
    from sal_lite.reproduce import TABLE1_NAMES
    assert set(TABLE1_NAMES) == set(table1.PAPER) and set(TABLE1_NAMES) <= set(table1.VARIANTS)
    assert set(TABLE1_NAMES.values()) == set(PAPER_TABLE1)
    assert all(table1.PAPER[k] == PAPER_TABLE1[v] for k, v in TABLE1_NAMES.items())

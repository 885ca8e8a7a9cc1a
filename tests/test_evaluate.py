"""Panoptic evaluation: the SemanticKITTI test vector, a brute-force reference, hand cases.

The reference below is written from the definitions (docs/design.md §4) as a slow double
loop over Python sets of point indices; it shares no code with sal_lite.evaluate.
"""
from __future__ import annotations

import argparse
import json

import numpy as np
import pytest

from sal_lite.data import Camera, Frame, encode_labels, write_frame, write_rig
from sal_lite.data.labels import LEARNING_MAP_INV
from sal_lite.evaluate import (PanopticEvaluator, evaluate_class_agnostic, evaluate_sequence,
                               merge_stuff, read_predictions, semantic_oracle, write_predictions)
from sal_lite.evaluate import cli

ROAD, SIDEWALK, BUILDING, CAR, PERSON = 9, 11, 13, 1, 6


# --------------------------------------------------------------------------- reference
def reference_counts(scans, n_classes, ignore, min_points):
    """Per-class TP, FP, FN, sum of matched IoU, semantic intersection and union."""
    tp, fp, fn = (np.zeros(n_classes, int) for _ in range(3))
    iou_sum, inter, union = (np.zeros(n_classes) for _ in range(3))
    for ps, pi, gs, gi in scans:
        keep = [i for i in range(len(gs)) if int(gs[i]) not in ignore]
        for c in range(n_classes):
            if c in ignore:
                continue
            pred, gt = {}, {}
            for i in keep:
                if ps[i] == c:
                    pred.setdefault(int(pi[i]), set()).add(i)
                if gs[i] == c:
                    gt.setdefault(int(gi[i]), set()).add(i)
            inter[c] += sum(1 for i in keep if ps[i] == c and gs[i] == c)
            union[c] += sum(1 for i in keep if ps[i] == c or gs[i] == c)
            hit_p, hit_g = set(), set()
            for a, P in pred.items():
                for b, G in gt.items():
                    iou = len(P & G) / len(P | G)
                    if iou > 0.5:
                        tp[c] += 1
                        iou_sum[c] += iou
                        hit_p.add(a)
                        hit_g.add(b)
            fp[c] += sum(1 for a, P in pred.items() if a not in hit_p and len(P) >= min_points)
            fn[c] += sum(1 for b, G in gt.items() if b not in hit_g and len(G) >= min_points)
    return tp, fp, fn, iou_sum, inter, union


def reference_metrics(scans, n_classes=20, ignore=(0,), min_points=50, things=range(1, 9)):
    tp, fp, fn, iou_sum, inter, union = reference_counts(scans, n_classes, ignore, min_points)
    inc = [c for c in range(n_classes) if c not in ignore]
    sq = np.array([iou_sum[c] / tp[c] if tp[c] else 0.0 for c in inc])
    rq = np.array([tp[c] / (tp[c] + fp[c] / 2 + fn[c] / 2) if tp[c] + fp[c] + fn[c] else 0.0 for c in inc])
    iou = np.array([inter[c] / union[c] if union[c] else 0.0 for c in inc])
    pq = sq * rq
    th = [k for k, c in enumerate(inc) if c in things]
    st = [k for k, c in enumerate(inc) if c not in things]
    return {"class_pq": pq, "class_sq": sq, "class_rq": rq, "class_iou": iou,
            "pq": pq.mean(), "sq": sq.mean(), "rq": rq.mean(), "miou": iou.mean(),
            "pq_things": pq[th].mean(), "pq_stuff": pq[st].mean(),
            "pq_dagger": np.concatenate([pq[th], iou[st]]).mean()}


def random_scan(rng, n=None, n_classes=20):
    """A GT scan and a perturbed prediction with non-contiguous ids; (ps, pi, gs, gi)."""
    n = int(rng.integers(0, 1500)) if n is None else n
    n_seg = int(rng.integers(1, 25))
    seg_cls = rng.integers(0, n_classes, n_seg)
    seg_id = rng.choice(2**16, n_seg, replace=False)          # sparse, non-contiguous
    gseg = np.sort(rng.integers(0, n_seg, n))                 # contiguous runs = segments
    gs, gi = seg_cls[gseg], seg_id[gseg]
    gi[np.isin(gs, range(9, 20))] = 0                         # SemanticKITTI stuff: instance 0
    pseg = gseg.copy()
    noisy = rng.random(n) < rng.uniform(0, 0.6)               # relabel some points
    pseg[noisy] = rng.integers(0, n_seg + 5, noisy.sum())     # (some into new segments)
    split = rng.random(n) < 0.1
    pseg[split] += 100                                        # split some segments
    p_cls = rng.integers(0, n_classes, n_seg + 105)
    p_cls[:n_seg] = np.where(rng.random(n_seg) < 0.8, seg_cls, p_cls[:n_seg])
    p_ids = rng.choice(2**20, n_seg + 105, replace=False) * 7 + 3
    return p_cls[pseg], p_ids[pseg], gs, gi


def assert_matches_reference(scans, n_classes=20, min_points=50, things=range(1, 9)):
    ev = PanopticEvaluator(n_classes, min_points=min_points, things=tuple(things))
    for s in scans:
        ev.add(*s)
    res = ev.result()
    ref = reference_metrics(scans, n_classes, min_points=min_points, things=things)
    for key, val in ref.items():
        np.testing.assert_allclose(getattr(res, key), val, rtol=0, atol=1e-12, err_msg=key)
    return res


# --------------------------------------------------------------------------- test vector
def toy_example():
    """Kirillov et al. 2019 toy case as in the SemanticKITTI evaluator's example.

    Classes 0 ignore, 1 grass, 2 sky, 3 person, 4 dog; rows (n, pred sem, pred inst, gt sem, gt inst).
    """
    rows = [(50, 0, 0, 0, 0),                                  # ignored
            (40, 1, 0, 1, 0), (10, 2, 0, 1, 0),                # grass, 10 points called sky
            (40, 2, 0, 2, 0), (10, 1, 0, 2, 0),                # sky, 10 points called grass
            (50, 3, 35, 4, 22),                                # a dog predicted as a person
            (150, 3, 8, 3, 33), (50, 3, 8, 3, 42),             # pred person 8 covers GT 33 + 42
            (100, 3, 95, 3, 11)]                               # pred person 95 = GT 11
    a = np.concatenate([np.tile(r[1:], (r[0], 1)) for r in rows])
    return a[:, 0], a[:, 1], a[:, 2], a[:, 3]


def test_semantickitti_test_vector():
    ev = PanopticEvaluator(n_classes=5, ignore=(0,), min_points=1, things=(3, 4),
                           class_names=("grass", "sky", "person", "dog"))
    ev.add(*toy_example())
    r = ev.result()
    assert abs(r.pq - 0.47916666666666663) < 1e-12
    assert abs(r.sq - 0.5520833333333333) < 1e-12
    assert abs(r.rq - 0.6666666666666666) < 1e-12
    assert abs(r.miou - 0.5476190476190476) < 1e-12
    np.testing.assert_allclose(r.class_pq, [2 / 3, 2 / 3, 0.875 * 2 / 3, 0], atol=1e-12)
    assert r.class_metrics("person") == {"pq": pytest.approx(0.5833333333333333), "sq": 0.875,
                                         "rq": pytest.approx(2 / 3), "iou": pytest.approx(6 / 7),
                                         "tp": 2, "fp": 1, "fn": 1}


def test_toy_example_matches_reference():
    res = assert_matches_reference([toy_example()], n_classes=5, min_points=1, things=(3, 4))
    assert res.pq_dagger == pytest.approx((0.875 * 2 / 3 + 0 + 2 / 3 + 2 / 3) / 4, abs=1e-12)


# --------------------------------------------------------------------------- brute force
@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("min_points", [0, 1, 15, 50])
def test_random_scans_match_brute_force(seed, min_points):
    rng = np.random.default_rng(seed * 10 + min_points)
    assert_matches_reference([random_scan(rng) for _ in range(3)], min_points=min_points)


def test_edge_cases_match_brute_force():
    rng = np.random.default_rng(7)
    ps, pi, gs, gi = random_scan(rng, n=800)
    z = np.zeros(800, np.int64)
    big = np.full(800, ROAD), np.full(800, 4242), np.full(800, ROAD), np.zeros(800, np.int64)
    cases = {
        "empty prediction": (z, z, gs, gi),
        "empty GT (all unlabelled)": (ps, pi, z, z),
        "all ignored, empty prediction": (z, z, z, gi),
        "no points": tuple(np.zeros(0, np.int64) for _ in range(4)),
        "one giant segment": big,
        "giant GT, fragmented prediction": (ps, pi, big[2], big[3]),
        "thing points with instance 0": (ps, pi, np.full(800, CAR), z),
    }
    res = {name: assert_matches_reference([scan], min_points=10) for name, scan in cases.items()}
    n_gt_segments = len({(a, b) for a, b in zip(gs, gi) if a > 0
                         and ((gs == a) & (gi == b)).sum() >= 10})
    r = res["empty prediction"]
    assert r.pq == 0 and r.tp.sum() == 0 and r.fp.sum() == 0 and r.fn.sum() == n_gt_segments
    r = res["empty GT (all unlabelled)"]
    assert r.present.sum() == 0 and np.isnan(r.pq_present) and r.pq == 0 and r.fp.sum() == 0
    assert assert_matches_reference([big]).pq == pytest.approx(1 / 19, abs=1e-12)


def test_accumulates_over_scans_not_mean_of_scans():
    # two road segments, one per scan: IoU 1 and an FP/FN pair -> SQ 1, RQ 1/2 overall
    ev = PanopticEvaluator(min_points=1)
    road = np.full(10, ROAD)
    ev.add(road, np.ones(10, int), road, np.zeros(10, int))
    ev.add(np.full(10, SIDEWALK), np.ones(10, int), road, np.zeros(10, int))
    m = ev.result().class_metrics("road")
    assert (m["tp"], m["fp"], m["fn"], m["sq"], m["rq"]) == (1, 0, 1, 1.0, pytest.approx(2 / 3))


# --------------------------------------------------------------------------- oracle, merge, frustum
def test_road_split_in_two_then_merged():
    gs = np.full(200, ROAD)
    gi = np.zeros(200, int)
    pi = np.repeat([5, 9], 100)                                # two halves: IoU exactly 0.5
    ps = semantic_oracle(pi, gs)
    assert (ps == ROAD).all()
    ev = PanopticEvaluator()
    ev.add(ps, pi, gs, gi)
    assert ev.result().class_metrics("road") == {"pq": 0.0, "sq": 0.0, "rq": 0.0, "iou": 1.0,
                                                       "tp": 0, "fp": 2, "fn": 1}
    merged = merge_stuff(ps, pi)
    assert set(merged.tolist()) == {5}
    r = evaluate_class_agnostic([pi], [(gs, gi)], merge_stuff=True)
    assert r.class_metrics("road")["pq"] == 1.0 and r.pq_present == 1.0
    assert r.pq == pytest.approx(1 / 19) and r.pq_dagger == pytest.approx(1 / 19)


def test_semantic_oracle_majority_and_unlabelled():
    # mask 3: 60 car + 40 road + 30 ignored -> car; mask 8: 100 road; points with id 0 -> class 0
    gs = np.r_[np.full(60, CAR), np.full(40, ROAD), np.zeros(30, int), np.full(100, ROAD),
               np.full(70, PERSON)]
    gi = np.r_[np.full(60, 1), np.zeros(170, int), np.full(70, 2)]
    pi = np.r_[np.full(130, 3), np.full(100, 8), np.zeros(70, int)]
    ps = semantic_oracle(pi, gs)
    assert (ps[:130] == CAR).all() and (ps[130:230] == ROAD).all() and (ps[230:] == 0).all()
    r = evaluate_class_agnostic([pi], [(gs, gi)])
    # car: pred 100 labelled pts vs GT 60 -> IoU 0.6, TP. road: pred 100 vs GT 140, inter 100 -> 5/7.
    assert r.class_metrics("car")["pq"] == pytest.approx(0.6)
    assert r.class_metrics("road")["pq"] == pytest.approx(5 / 7)
    assert r.class_metrics("person") == {"pq": 0.0, "sq": 0.0, "rq": 0.0, "iou": 0.0,
                                              "tp": 0, "fp": 0, "fn": 1}
    assert r.pq_present == pytest.approx((0.6 + 5 / 7 + 0) / 3)
    assert r.pq_things_present == pytest.approx(0.3) and r.pq_stuff_present == pytest.approx(5 / 7)


def test_semantic_oracle_tie_goes_to_lowest_id_and_ignored_mask_is_void():
    gs = np.r_[np.full(5, ROAD), np.full(5, CAR), np.zeros(4, int)]
    pi = np.r_[np.full(10, 4), np.full(4, 6)]
    assert semantic_oracle(pi, gs).tolist() == [CAR] * 10 + [0] * 4


def test_merge_stuff_keeps_things_apart():
    ps = np.array([ROAD, ROAD, CAR, CAR, BUILDING, BUILDING, ROAD])
    pi = np.array([7, 3, 11, 12, 40, 41, 9])
    assert merge_stuff(ps, pi).tolist() == [3, 3, 11, 12, 40, 40, 3]


def test_frustum_mask_restricts_and_changes_present_classes():
    # car outside the frustum is missed; road inside is perfect
    gs = np.r_[np.full(100, ROAD), np.full(60, CAR)]
    gi = np.r_[np.zeros(100, int), np.full(60, 4)]
    pi = np.r_[np.full(100, 1), np.zeros(60, int)]
    inside = np.r_[np.ones(100, bool), np.zeros(60, bool)]
    full = evaluate_class_agnostic([pi], [(gs, gi)])
    fr = evaluate_class_agnostic([pi], [(gs, gi)], masks=[inside])
    assert full.pq_present == pytest.approx(0.5) and full.class_metrics("car")["fn"] == 1
    assert fr.pq_present == 1.0 and fr.present.sum() == 1 and fr.class_metrics("car")["fn"] == 0
    ev = PanopticEvaluator()
    ev.add(semantic_oracle(pi, gs), pi, gs, gi, mask=inside)
    assert ev.result().to_dict() | {"settings": {}} == fr.to_dict() | {"settings": {}}


def test_present_mean_and_all_class_mean_both_reported():
    r = evaluate_class_agnostic([np.r_[np.full(100, 1), np.full(60, 2)]],
                                [encode_labels(np.r_[np.full(100, 40), np.full(60, 10)],
                                               np.r_[np.zeros(100, int), np.full(60, 5)])])
    assert r.pq_present == 1.0 and r.pq == pytest.approx(2 / 19)
    assert r.miou_present == 1.0 and r.miou == pytest.approx(2 / 19)
    d = r.to_dict()
    assert d["mean_all_classes"]["pq"] == pytest.approx(2 / 19) and d["mean_present_classes"]["n_classes"] == 2
    table = r.to_table()
    assert "present in GT (2)" in table and "all 19 classes" in table and "(absent from GT)" in table


# --------------------------------------------------------------------------- files and errors
def test_prediction_files_round_trip(tmp_path):
    sem = np.array([CAR, ROAD, 0, PERSON])
    inst = np.array([7, 0, 0, 300])
    path = write_predictions(tmp_path, "000003", sem, inst)
    assert path == tmp_path / "predictions" / "000003.label"
    raw = np.fromfile(path, np.uint32)
    assert raw.tolist() == [(7 << 16) | 10, 40, 0, (300 << 16) | 30]
    s, i = read_predictions(tmp_path, "000003", 4)
    assert s.tolist() == sem.tolist() and i.tolist() == inst.tolist()


def test_bad_input_names_scan_and_expectation(tmp_path):
    ev = PanopticEvaluator()
    with pytest.raises(ValueError, match=r"scan '000042'.*pred_sem has 9 points, expected 10"):
        ev.add(np.zeros(9, int), np.zeros(9, int), np.zeros(10, int), np.zeros(10, int), scan="000042")
    with pytest.raises(ValueError, match=r"scan 'a'.*gt_sem must lie in \[0, 20\)"):
        ev.add(np.zeros(3, int), np.zeros(3, int), np.full(3, 25), np.zeros(3, int), scan="a")
    (tmp_path / "predictions").mkdir()
    np.array([10, 5, 40], np.uint32).tofile(tmp_path / "predictions" / "000001.label")
    with pytest.raises(ValueError, match=r"scan '000001'.*label ids \[5\]"):
        read_predictions(tmp_path, "000001", 3)
    with pytest.raises(ValueError, match=r"000001.label: 3 labels, expected 4"):
        read_predictions(tmp_path, "000001", 4)
    with pytest.raises(FileNotFoundError, match=r"scan '000002'.*000002.label not found"):
        read_predictions(tmp_path, "000002", 3)
    with pytest.raises(ValueError, match=r"instance ids \[7\] carry more than one class"):
        write_predictions(tmp_path, "000009", np.array([CAR, PERSON]), np.array([7, 7]))
    with pytest.raises(ValueError, match=r"scan 0: label ids \[7\] are not in the SemanticKITTI"):
        evaluate_class_agnostic([np.zeros(2, int)], [np.array([10, 7], np.uint32)])
    with pytest.raises(ValueError, match=r"scan 1: prediction has shape \(3,\), GT has \(4,\)"):
        evaluate_class_agnostic([np.zeros(4, int), np.zeros(3, int)],
                                [np.zeros(4, np.uint32), np.zeros(4, np.uint32)])


# --------------------------------------------------------------------------- command line
def _tiny_sequence(root):
    """Two scans: a road in front of the camera, a car behind it (outside the frustum)."""
    cam = Camera("image_2", P=np.array([[20.0, 0, 16, 0], [0, 20, 8, 0], [0, 0, 1, 0]]),
                 T_cam_lidar=np.array([[0, -1, 0, 0], [0, 0, -1, 0], [1, 0, 0, 0], [0, 0, 0, 1.0]]),
                 size=(32, 16), image=np.zeros((16, 32, 3), np.uint8))
    write_rig(root, [cam])
    rng = np.random.default_rng(0)
    front = np.c_[rng.uniform(5, 10, (120, 1)), rng.uniform(-1, 1, (120, 2))]
    back = np.c_[rng.uniform(-10, -5, (80, 1)), rng.uniform(-1, 1, (80, 2))]
    pts = np.c_[np.r_[front, back], np.zeros(200)].astype(np.float32)
    sem = np.r_[np.full(120, LEARNING_MAP_INV[ROAD]), np.full(80, LEARNING_MAP_INV[CAR])]
    inst = np.r_[np.zeros(120, int), np.full(80, 3)]
    for sid in ("000000", "000001"):
        write_frame(root, Frame(pts, encode_labels(sem, inst), [cam], scan_id=sid))
        write_predictions(root, sid, np.r_[np.full(120, ROAD), np.zeros(80, int)],
                          np.r_[np.full(120, 2), np.zeros(80, int)])


def _run_cli(argv, capsys):
    p = argparse.ArgumentParser()
    cli.add_arguments(p)
    assert cli.run(p.parse_args(argv)) == 0
    return capsys.readouterr().out


def test_cli_json_full_cloud_and_frustum(tmp_path, capsys):
    _tiny_sequence(tmp_path)
    full = json.loads(_run_cli(["--data", str(tmp_path), "--json"], capsys))
    assert full["n_scans"] == 2 and full["mean_present_classes"]["pq"] == pytest.approx(0.5)
    car = next(c for c in full["classes"] if c["name"] == "car")
    assert (car["tp"], car["fn"], car["gt_points"]) == (0, 2, 160)
    fr = json.loads(_run_cli(["--data", str(tmp_path), "--json", "--frustum", "--oracle"], capsys))
    assert fr["mean_present_classes"] == pytest.approx(fr["mean_present_classes"] | {"pq": 1.0})
    assert fr["mean_present_classes"]["n_classes"] == 1 and fr["settings"]["frustum"] is True
    assert "road" in _run_cli(["--data", str(tmp_path), "--min-points", "10"], capsys)
    assert evaluate_sequence(tmp_path, frustum=True).pq == pytest.approx(1 / 19)


def test_cli_missing_prediction_names_scan(tmp_path):
    _tiny_sequence(tmp_path)
    (tmp_path / "predictions" / "000001.label").unlink()
    with pytest.raises(FileNotFoundError, match=r"scan '000001'.*000001.label not found"):
        evaluate_sequence(tmp_path)

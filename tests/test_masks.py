"""Mask stage (paper §3.2, Alg. 1 L6-L7, App. A.1, Table 3): records, flattening, erosion, offline hierarchy.

References: brute-force loops (IoU, NMS, bbox), scipy.ndimage (erosion), hand-derived
cases (part/whole suppression, the disjointness step), and a drawn test image whose
objects and parts are known.
"""
from __future__ import annotations

import cv2
import numpy as np
import pytest
from scipy import ndimage

from sal_lite.masks import (ENV_BACKEND, erode_masks, flatten_masks, get_mask_generator, make_record,
                            mask_bbox, max_overlap, pairwise_iou, validate_masks)
from sal_lite.masks.flatten import nms_indices, nms_indices_loop
from sal_lite.masks.quality import gt_thing_masks, object_scores, summarise
from sal_lite.benchmarks.flatten import random_masks


def rect(shape, x0, y0, x1, y1, score=0.9):
    seg = np.zeros(shape, bool)
    seg[y0:y1, x0:x1] = True
    return make_record(seg, score, 0.95)


def drawn_scene():
    """(200, 400, 3) image: a car (red body+roof, dark window, black wheels), a green box, sky, road.

    Returns the image and the GT masks of the whole car and of its window.
    """
    img = np.full((200, 400, 3), (120, 120, 125), np.uint8)
    img[:70] = (150, 190, 235)
    cv2.rectangle(img, (60, 90), (200, 150), (200, 30, 30), -1)
    cv2.rectangle(img, (90, 70), (170, 95), (200, 30, 30), -1)
    cv2.rectangle(img, (100, 75), (160, 92), (40, 60, 90), -1)
    for cx in (90, 170):
        cv2.circle(img, (cx, 152), 16, (20, 20, 20), -1)
    cv2.rectangle(img, (260, 60), (360, 170), (40, 140, 40), -1)
    window = np.zeros(img.shape[:2], bool)
    window[75:93, 100:161] = True
    return img, window


def iou(a, b):
    return (a & b).sum() / (a | b).sum()


# ---- records ---------------------------------------------------------------------------------

def test_mask_bbox_matches_brute_force():
    rng = np.random.default_rng(0)
    for _ in range(20):
        seg = rng.random((30, 40)) > 0.97
        ys, xs = np.nonzero(seg)
        want = [xs.min(), ys.min(), xs.max() - xs.min() + 1, ys.max() - ys.min() + 1] if xs.size else [0] * 4
        assert mask_bbox(seg) == [int(v) for v in want]


def test_validate_names_record_and_key():
    good = rect((10, 10), 0, 0, 5, 5)
    with pytest.raises(ValueError, match=r"masks\[1\].*missing keys \['area'"):
        validate_masks([good, {k: v for k, v in good.items() if k != "area"}])
    with pytest.raises(ValueError, match=r"masks\[0\]\['segmentation'\]: expected shape \(10, 12\)"):
        validate_masks([good], shape=(10, 12))
    bad = dict(good, segmentation=good["segmentation"].astype(np.uint8))
    with pytest.raises(ValueError, match="bool"):
        validate_masks([bad])


# ---- flattening ------------------------------------------------------------------------------

def test_pairwise_iou_matches_loop():
    masks = random_masks(25, 90, 60, seed=1)
    got = pairwise_iou(masks)
    for i, a in enumerate(masks):
        for j, b in enumerate(masks):
            assert got[i, j] == pytest.approx(iou(a["segmentation"], b["segmentation"]))


@pytest.mark.parametrize("sort_by", ["area", "score"])
@pytest.mark.parametrize("thr", [0.01, 0.3])
def test_vectorised_nms_equals_per_pair_loop(sort_by, thr):
    masks = random_masks(60, 160, 90, seed=2)
    keep = nms_indices(masks, sort_by, thr)
    assert keep == nms_indices_loop(masks, sort_by, thr)
    assert 1 < len(keep) < len(masks)  # the case exercises suppression


def test_area_keeps_whole_score_keeps_parts():
    # whole 40x40 = 1600 px; two 10x10 parts inside: IoU(part, whole) = 100/1600 > 0.01
    shape = (60, 60)
    whole = rect(shape, 10, 10, 50, 50, score=0.80)
    parts = [rect(shape, 12, 12, 22, 22, score=0.95), rect(shape, 30, 30, 40, 40, score=0.93)]
    masks = parts + [whole]
    by_area = flatten_masks(masks, "area", min_area=1)
    by_score = flatten_masks(masks, "score", min_area=1)
    assert [m["source"] for m in by_area] == [2]
    assert [m["source"] for m in by_score] == [0, 1]


def test_small_overlaps_are_made_disjoint():
    shape = (120, 200)
    big = rect(shape, 0, 0, 100, 100)  # 10000 px
    side = rect(shape, 99, 0, 119, 100)  # 2000 px, shares one 100 px column: IoU 100/11900 < 0.01
    tiny = rect(shape, 40, 40, 50, 50)  # 100 px inside big: IoU 0.01, not > 0.01 -> not suppressed
    out = flatten_masks([big, side, tiny], "area", 0.01, min_area=100)
    assert [m["source"] for m in out] == [0, 1]  # tiny survives NMS but loses all its pixels
    assert out[1]["area"] == 1900 and out[1]["area_before"] == 2000
    assert out[1]["bbox"] == [100, 0, 19, 100]
    assert max_overlap(out) == 1


def test_flatten_offline_output_is_disjoint_and_covers_the_same_pixels():
    img, _ = drawn_scene()
    masks = get_mask_generator("offline", preset="classroom").generate(img)
    for sort_by in ("area", "score"):
        flat = flatten_masks(masks, sort_by, min_area=1)
        assert max_overlap(flat) == 1
        assert all(m["area"] == m["segmentation"].sum() for m in flat)
        union_in = np.any([m["segmentation"] for m in masks], axis=0)
        union_out = np.any([m["segmentation"] for m in flat], axis=0)
        assert not (union_out & ~union_in).any()


def test_bad_flatten_arguments_fail_early():
    m = [rect((10, 10), 0, 0, 5, 5)]
    with pytest.raises(ValueError, match="sort_by"):
        flatten_masks(m, "stability")
    with pytest.raises(ValueError, match="iou_threshold"):
        flatten_masks(m, iou_threshold=1.5)


# ---- erosion ---------------------------------------------------------------------------------

def test_erosion_matches_scipy():
    masks = random_masks(10, 80, 50, seed=3)
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5)).astype(bool)
    out = erode_masks(masks, 5, min_area=0)
    for m, e in zip(masks, out):
        ref = ndimage.binary_erosion(m["segmentation"], kernel, border_value=1)
        assert np.array_equal(e["segmentation"], ref)
        assert e["area"] == ref.sum()


def test_erosion_drops_vanished_masks_and_checks_kernel():
    shape = (40, 40)
    out = erode_masks([rect(shape, 0, 0, 20, 20), rect(shape, 30, 30, 33, 33)], 5)
    assert len(out) == 1 and out[0]["area"] == 18 * 18  # border side not eroded, 2 px off the others
    with pytest.raises(ValueError, match="kernel_px"):
        erode_masks(out, 4)


# ---- offline generator -----------------------------------------------------------------------

@pytest.fixture(scope="module")
def offline_masks():
    img, window = drawn_scene()
    return img, window, get_mask_generator("offline", preset="paper").generate(img)


def test_offline_records_are_valid(offline_masks):
    img, _, masks = offline_masks
    assert validate_masks(masks) == img.shape[:2]
    for m in masks:
        assert m["area"] == m["segmentation"].sum() >= 100
        assert m["bbox"] == mask_bbox(m["segmentation"])
        assert 0.0 < m["predicted_iou"] <= 1.0 and 0.0 <= m["stability_score"] <= 1.0


def test_offline_masks_form_an_overlapping_hierarchy(offline_masks):
    img, window, masks = offline_masks
    assert max_overlap(masks) >= 3  # sub-part, part, whole
    assert len({m["level"] for m in masks}) >= 3
    best_window = max(iou(m["segmentation"], window) for m in masks)
    assert best_window > 0.8  # the window exists as a part
    green = (img == (40, 140, 40)).all(-1)
    assert max(iou(m["segmentation"], green) for m in masks) > 0.9  # an object exists as a whole


def test_offline_score_prefers_parts(offline_masks):
    _, _, masks = offline_masks
    seg = np.stack([m["segmentation"] for m in masks]).reshape(len(masks), -1).astype(np.float32)
    inter, area = seg @ seg.T, seg.sum(1)
    part, whole = np.nonzero((inter == area[:, None]) & ~np.eye(len(masks), dtype=bool))  # part ⊂ whole
    score = np.array([m["predicted_iou"] for m in masks])
    assert len(part) >= 10
    assert (score[part] > score[whole]).mean() > 0.6  # a part usually scores above its whole


def test_offline_is_deterministic(offline_masks):
    img, _, masks = offline_masks
    again = get_mask_generator("offline", preset="paper").generate(img)
    assert len(again) == len(masks)
    assert all(np.array_equal(a["segmentation"], b["segmentation"]) for a, b in zip(masks, again))


def test_offline_rejects_bad_input():
    with pytest.raises(ValueError, match=r"\(H, W, 3\) uint8"):
        get_mask_generator("offline").generate(np.zeros((10, 10, 3), np.float32))
    with pytest.raises(TypeError, match="unknown parameters"):
        get_mask_generator("offline", points_per_side=32)


def test_offline_on_real_kitti_image(real_dir):
    img = cv2.cvtColor(cv2.imread(str(real_dir / "kitti_000008" / "image_2.png")), cv2.COLOR_BGR2RGB)
    masks = get_mask_generator("offline", preset="classroom").generate(img)
    flat = flatten_masks(masks)
    assert 50 <= len(masks) <= 400 and len(flat) < len(masks)
    assert max_overlap(flat) == 1


# ---- factory ---------------------------------------------------------------------------------

def test_backend_from_environment(monkeypatch):
    monkeypatch.setenv(ENV_BACKEND, "classical")
    assert type(get_mask_generator()).__name__ == "OfflineMaskGenerator"
    monkeypatch.setenv(ENV_BACKEND, "offline")                  # the deprecated alias
    assert type(get_mask_generator()).__name__ == "OfflineMaskGenerator"
    monkeypatch.delenv(ENV_BACKEND)
    assert type(get_mask_generator()).__name__ == "LiteSamMaskGenerator"   # the default: litesam
    assert type(get_mask_generator("classical")).__name__ == "OfflineMaskGenerator"
    monkeypatch.setenv(ENV_BACKEND, "mobile")
    with pytest.raises(ValueError, match=r"\$SAL_MASK_BACKEND: expected one of \('litesam', 'classical', 'sam'\)"):
        get_mask_generator()


def test_one_default_preset_for_the_generators_and_the_engine(monkeypatch):
    from sal_lite.lidar.engine import get_config
    from sal_lite.masks import DEFAULT_PRESET
    monkeypatch.delenv(ENV_BACKEND, raising=False)
    cfg = get_config()
    assert DEFAULT_PRESET == cfg.mask_preset == "classroom"
    assert get_mask_generator().preset == get_mask_generator("classical").preset == cfg.mask_preset
    assert get_mask_generator().params == get_mask_generator(preset="classroom").params
    assert get_mask_generator().params["pred_iou_thresh"] == 0.0       # LiteSAM's score filters off, not 0.84


def test_sam_backend_without_the_extra_says_how_to_install():
    try:
        import segment_anything  # noqa: F401
        pytest.skip("segment_anything is installed here; see tests/test_sam_backend.py")
    except ImportError:
        pass
    with pytest.raises(ImportError, match="setup_foundation.sh"):
        get_mask_generator("sam", checkpoint="sam_vit_h_4b8939.pth")


# ---- 2D quality ------------------------------------------------------------------------------

def test_quality_hand_case():
    shape = (20, 40)
    sem = np.zeros(shape, np.uint16)
    inst = np.zeros(shape, np.uint16)
    sem[:, :20], inst[:, :20] = 10, 1  # a car: 400 px
    sem[:, 20:] = 40  # road (stuff: not an object)
    gt = gt_thing_masks(sem, inst)
    assert len(gt) == 1 and gt[0].sum() == 400
    halves = [rect(shape, 0, 0, 20, 10), rect(shape, 0, 10, 20, 20)]
    whole = [rect(shape, 0, 0, 20, 20)]
    s_half, s_whole = object_scores(halves, gt), object_scores(whole, gt)
    assert s_half["best_iou"][0] == pytest.approx(0.5) and s_half["fragments"][0] == 2
    assert s_whole["best_iou"][0] == 1.0 and s_whole["fragments"][0] == 1
    summary = summarise([s_half, s_whole])
    assert summary["recall50"] == 0.5 and summary["fragments"] == 1.5


def test_sample_gt_instances_agree_with_meta(samples_dir):
    import json

    seq = samples_dir / "kitti" / "sequences" / "00"
    if not (seq / "gt2d").is_dir():
        pytest.skip(f"samples with 2D ground truth not found at {seq}")
    from sal_lite.data.synth import load_gt2d
    from sal_lite.data.labels import THING_IDS, to_learning

    sem, inst = load_gt2d(seq, 3, "image_2")
    meta = json.loads((seq / "meta" / "000003.json").read_text())["instances"]
    gt = gt_thing_masks(sem, inst, min_px=100)
    assert len(gt) > 5
    for g in gt:  # each GT thing mask is one meta instance of a thing class, with its label
        ids, labels = np.unique(inst[g]), np.unique(sem[g])
        assert len(ids) == 1 and len(labels) == 1
        assert meta[str(ids[0])]["label"] == labels[0]
        assert to_learning(labels)[0] in THING_IDS


def test_flatten_benchmark_command_runs_and_agrees():
    import argparse

    from sal_lite.benchmarks import flatten as bench

    p = argparse.ArgumentParser()
    bench.add_arguments(p)
    assert bench.run(p.parse_args(["--masks", "40", "--width", "200", "--height", "100", "--repeat", "1"])) == 0


def test_nested_pairs_pick_the_smallest_container():
    from sal_lite.masks.flatten import nested_pairs
    def rec(y0, y1, x0, x1):
        m = np.zeros((20, 20), bool)
        m[y0:y1, x0:x1] = True
        return {"segmentation": m, "area": int(m.sum()), "bbox": [x0, y0, x1 - x0, y1 - y0],
                "predicted_iou": 0.9, "stability_score": 0.9}
    whole, part, sub, other = rec(0, 20, 0, 10), rec(0, 10, 0, 10), rec(0, 5, 0, 5), rec(0, 20, 10, 20)
    pairs = nested_pairs([whole, part, sub, other])
    assert pairs.tolist() == [[1, 0], [2, 1]]           # sub's parent is the part, not the whole
    assert nested_pairs([whole]).shape == (0, 2)

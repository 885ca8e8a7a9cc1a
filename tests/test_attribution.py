"""Where points in view lose their label (sal_lite.lidar.attribution) and the engine steps aimed at the
causes it finds: motion compensation (lidar.motion) and calibration refinement (lidar.calibration).
Ours, not in the paper (issue #40)."""
from __future__ import annotations

import numpy as np
import pytest

from sal_lite.data.frame import Frame
from sal_lite.lidar.attribution import CAUSES, attribute, attribution_counts, mask_majority, trace_scan
from sal_lite.lidar.engine import get_config, pseudo_label_scan
from test_engine import fake_stages, make_frame

SAMPLE = "data_samples/kitti/sequences/00"


def _code(name: str) -> int:
    return CAUSES.index(name)


def test_mask_majority_ignores_unlabelled_and_breaks_ties_low():
    sem = np.array([0, 0, 0, 5, 7, 7, 5, 3])
    masks = [np.array([0, 1, 2, 3]), np.array([4, 5, 6]), np.array([3, 6, 7, 4]), np.array([0, 1])]
    np.testing.assert_array_equal(mask_majority(masks, sem), [5, 7, 5, 0])   # [3]: 5 and 7 tie at 2 -> 5
    valid = np.array([True] * 5 + [False] * 3)
    np.testing.assert_array_equal(mask_majority(masks, sem, valid=valid), [5, 7, 5, 0])
    np.testing.assert_array_equal(mask_majority([np.array([5, 6])], sem, valid=valid), [0])


def test_attribute_gives_each_lost_point_the_stage_that_lost_it():
    # 12 points, all in view; classes: pole 18 (0-5), building 13 (6-11)
    sem = np.array([18] * 6 + [13] * 6)
    n = len(sem)
    covered = np.ones(n, bool)
    covered[0] = False                                          # 0: no mask covers its pixel
    unproj = [np.array([2, 3, 4]),                             # a pole mask: 2 and 3 dropped by DBSCAN
              np.array([5, 6, 7, 8, 9, 10, 11])]                # a building mask that took pole point 5
    refined = [np.array([4]), np.array([5, 6, 7, 8, 9, 10, 11])]
    ground = np.zeros(n, bool)
    ground[3] = True
    instance = np.zeros(n, np.int64)
    instance[4] = 1
    instance[5:] = 2
    trace = {"ground": ground, "cameras": [{"covered": covered, "unprojected": unproj, "refined": refined}]}
    codes = attribute(instance, trace, sem, np.ones(n, bool))
    assert [CAUSES[c] for c in codes[:6]] == ["no_mask", "small_mask", "dbscan", "ground", "kept", "mask_class"]
    assert (codes[6:] == _code("kept")).all()
    pixel = np.full(n, -1)
    pixel[5] = 13                                               # point 5 lands on a building pixel
    assert attribute(instance, trace, sem, np.ones(n, bool), pixel)[5] == _code("pixel_class")
    out = np.ones(n, bool)
    out[[0, 1]] = False                                        # out of view: no cause
    assert (attribute(instance, trace, sem, out)[[0, 1]] == -1).all()
    counts = attribution_counts(codes, sem)
    assert counts[18].sum() == 6 and counts[13, _code("kept")] == 6 and counts[18, _code("kept")] == 1


def test_attribute_tells_dbscan_and_fusion_from_the_mask():
    sem = np.array([18, 18, 13, 13, 13])
    trace = {"ground": np.zeros(5, bool),
             "cameras": [{"covered": np.ones(5, bool), "unprojected": [np.array([0, 1]), np.array([2, 3, 4])],
                          "refined": [np.array([0, 1]), np.array([2, 3, 4])]}]}
    inst = np.array([1, 2, 2, 2, 2])             # point 1 (in a pole mask, also after refining) ends in the building
    assert CAUSES[attribute(inst, trace, sem, np.ones(5, bool))[1]] == "fusion_class"
    trace["cameras"][0]["refined"] = [np.array([0]), np.array([1, 2, 3, 4])]   # the refinement moved it
    assert CAUSES[attribute(inst, trace, sem, np.ones(5, bool))[1]] == "refine_class"


def test_trace_changes_nothing_and_sees_the_bleeding():
    frame, gt = make_frame()
    config = get_config("classroom")
    plain = pseudo_label_scan(frame, fake_stages(), config)
    res, trace = trace_scan(frame, fake_stages(), config)
    np.testing.assert_array_equal(res.instance, plain.instance)
    np.testing.assert_array_equal(res.tokens, plain.tokens)
    sem = np.where(gt == 0, 9, np.where(gt == 1, 10, 18))        # road, car, pole
    in_view = np.zeros(len(gt), bool)
    in_view[trace["cameras"][0]["covered"]] = True
    codes = attribute(res.instance, trace, sem, in_view | (gt > 0))
    assert (codes[gt > 0] == _code("kept")).all()                # both boxes are whole
    bled = (gt == 0) & trace["cameras"][0]["covered"]            # ground behind the 2D boxes
    assert bled.sum() > 10 and (codes[bled] == _code("ground")).all()


def test_deskew_moves_points_to_the_camera_instant():
    from sal_lite.lidar.motion import deskew, firing_times
    pts = np.array([[10, 0, 0, 0], [0, 10, 0, 0], [0, -10, 0, 0], [-10, 1e-9, 0, 0]], np.float32)
    np.testing.assert_allclose(firing_times(pts[:, :3], 0.1), [0, -0.025, 0.025, -0.05], atol=1e-9)
    f = deskew(Frame(pts, scan_id="000000"), np.array([10.0, 0, 0]), 0.1)
    np.testing.assert_allclose(f.points[:, 0], [10, -0.25, 0.25, -10.5], atol=1e-5)
    assert deskew(Frame(pts, scan_id="000000"), None) .points is pts


def test_ego_velocity_from_the_sample_poses_and_times():
    from sal_lite.data import load_sequence
    from sal_lite.lidar.motion import ego_velocity, scan_times
    seq = load_sequence(SAMPLE)
    t = scan_times(seq)
    assert t is not None and len(t) == len(seq.scan_ids) and (np.diff(t) > 0).all()
    np.testing.assert_allclose(ego_velocity(seq, seq.scan_ids[3]), [10.0, 0, 0], atol=1e-6)  # the sample's 10 m/s
    np.testing.assert_allclose(ego_velocity(seq, seq.scan_ids[0]), [10.0, 0, 0], atol=1e-6)  # one-sided at the ends


def test_calibration_refinement_recovers_most_of_the_sample_error():
    import cv2
    from sal_lite.data import load_sequence
    from sal_lite.data.synth.world import calib_error
    from sal_lite.lidar.calibration import refine_sequence, rotation
    seq = load_sequence(SAMPLE)
    dT, _ = calib_error(0, 0, 0.3, 0.02)                       # the sample's rendered error (its README)
    angle = lambda R: float(np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1))))
    assert angle(dT[:3, :3]) == pytest.approx(0.3, abs=1e-6)
    c = refine_sequence(seq, seq.scan_ids[::2])["image_2"]
    assert c["accepted"] and c["score_after"] > c["score_before"]
    assert angle(rotation(c["angles_deg"]) @ dT[:3, :3]) < 0.15   # measured 0.08 with every scan
    true = -np.degrees(cv2.Rodrigues(dT[:3, :3])[0].ravel())
    assert np.sign(c["angles_deg"][0]) == np.sign(true[0])


def test_engine_needs_the_sequence_for_deskew_and_calibration():
    frame, _ = make_frame()
    for kw in (dict(deskew=True), dict(calib_refine="edges")):
        with pytest.raises(ValueError, match="need the scan's sequence"):
            pseudo_label_scan(frame, fake_stages(), get_config("classroom", **kw))


def test_engine_applies_the_sequence_correction_once():
    from sal_lite.data import load_sequence
    from sal_lite.lidar.calibration import refine_sequence
    seq = load_sequence(SAMPLE)
    whole = lambda image: [{"segmentation": np.ones(image.shape[:2], bool), "area": image.shape[0] * image.shape[1],
                            "predicted_iou": 1.0}]
    config = get_config("classroom", calib_refine="edges", refine="none")
    cache: dict = {}
    frame = seq.frame(seq.scan_ids[2])
    res = pseudo_label_scan(frame, fake_stages(generate=whole), config, sequence=seq, cache=cache)
    want = refine_sequence(seq)["image_2"]["angles_deg"]
    assert res.stats["calib_correction"]["image_2"]["angles_deg"] == want and any(want)
    assert len(cache["calib"]) == 1
    res2 = pseudo_label_scan(seq.frame(seq.scan_ids[3]), fake_stages(generate=whole), config, sequence=seq,
                             cache=cache)
    assert len(cache["calib"]) == 1 and res2.stats["calib_correction"] == res.stats["calib_correction"]


def test_real_kitti_car_points_and_their_causes(real_dir):
    from sal_lite.experiments.stuff_attribution import kitti_object_attribution
    r = kitti_object_attribution(real_dir / "kitti_000008")
    car = r["counts"]["car"]
    n = sum(car.values())
    assert n > 4000                                                  # the six labelled cars' points
    assert car["pixel_class"] == 0                                   # no 2D ground truth on a real frame
    assert 0.3 < car["kept"] / n < 0.95                              # measured 0.62: LiteSAM joins near cars to the road

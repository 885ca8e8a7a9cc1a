"""The label edits of the #13 factorial (sal_lite.experiments.label_factorial) on hand-made scans."""
import numpy as np
import pytest

from sal_lite.experiments import label_factorial as lf

ROAD, SIDEWALK, BUILDING, CAR = 9, 11, 13, 1          # learning ids (stuff, stuff, stuff, thing)


def unit(*rows):
    t = np.array(rows, np.float32)
    return t / np.linalg.norm(t, axis=1, keepdims=True)


def test_split_by_class_copies_the_parent_token():
    inst = np.array([1, 1, 1, 2, 2, 0, 1])
    sem = np.array([ROAD, SIDEWALK, ROAD, CAR, CAR, ROAD, SIDEWALK])
    tok = unit([1, 0], [0, 1])
    new, t = lf.split_by(inst, tok, sem)
    # segment 1 -> (1, road) and (1, sidewalk), segment 2 stays one; id order follows (parent, class)
    assert new.tolist() == [1, 2, 1, 3, 3, 0, 2]
    assert np.array_equal(t, tok[[0, 0, 1]])


def test_merge_classes_merges_stuff_only_with_the_mean_token():
    inst = np.array([1, 1, 2, 3, 3, 4, 0])
    seg_class = np.array([ROAD, CAR, ROAD, CAR])        # segments 1 and 3 are road; 2 and 4 cars stay apart
    tok = unit([1, 0], [0, 1], [0, 1], [1, 1])
    new, t = lf.merge_classes(inst, tok, seg_class)
    assert new.tolist() == [1, 1, 2, 1, 1, 3, 0]
    np.testing.assert_allclose(t[0], unit([1, 1])[0], atol=1e-6)       # mean of (1, 0) and (0, 1), unit length
    np.testing.assert_allclose(t[1:], tok[[1, 3]], atol=1e-6)                 # the cars keep theirs


def test_stuff_gt_merges_by_majority_after_dropping_small_segments():
    # segment 1: 3 road + 1 car points (majority road); 2: 4 road; 3: 4 car; 4: 2 road points (below 3: dropped)
    inst = np.array([1, 1, 1, 1, 2, 2, 2, 2, 3, 3, 3, 3, 4, 4])
    sem = np.array([ROAD] * 3 + [CAR] + [ROAD] * 4 + [CAR] * 4 + [ROAD] * 2)
    tok = unit([1, 0], [1, 0], [0, 1], [1, 1])
    new, t = lf.edit_scan("stuff_gt", inst, tok, sem=sem, min_points=3)
    assert new.tolist() == [1] * 8 + [2] * 4 + [0, 0]
    assert len(t) == 2 and np.array_equal(t[1], tok[2])


def test_gt_support_keeps_gt_ids_where_the_teacher_labels():
    inst = np.array([1, 1, 0, 2, 2, 2, 0, 3])         # segment 3 (one point) is below min_points 2
    gtf = np.array([5, 6, 5, 6, 6, 0, 7, 7])
    new, t = lf.edit_scan("gt_support", inst, None, gt_frustum=gtf, min_points=2)
    assert new.tolist() == [1, 2, 0, 2, 2, 0, 0, 0] and t is None


def test_none_is_unchanged_and_unknown_edit_is_refused():
    inst, tok = np.array([1, 0, 2]), unit([1, 0], [0, 1])
    new, t = lf.edit_scan("none", inst, tok)
    assert new is inst and t is tok
    with pytest.raises(ValueError, match="stuff_gt"):
        lf.edit_scan("stuff", inst, tok)


def test_stuff_tokens_names_segments_with_the_real_encoder():
    from sal_lite.tokens import get_encoder
    from sal_lite.tokens.zeroshot import prompt_embeddings
    enc = get_encoder()
    road, car = prompt_embeddings(enc, ["road", "car"])
    tok = np.stack([road, car, road]).astype(np.float32)
    assert lf.token_classes(enc, tok, 3).tolist() == [ROAD, CAR, ROAD]
    inst = np.array([1] * 4 + [2] * 4 + [3] * 4)
    new, _ = lf.edit_scan("stuff_tokens", inst, tok, encoder=enc, min_points=3)
    assert new.tolist() == [1] * 4 + [2] * 4 + [1] * 4


def test_gt_holes_adds_each_gt_segments_unlabelled_points_as_a_new_segment():
    inst = np.array([1, 1, 0, 0, 2, 2, 0, 0])
    gtf = np.array([4, 4, 4, 9, 5, 5, 9, 0])          # GT 4's hole (1 point), GT 9's hole (2 points), one point no GT
    tok = unit([1, 0], [0, 1])
    new, t = lf.edit_scan("gt_holes", inst, tok, gt_frustum=gtf, min_points=2)
    assert new.tolist() == [1, 1, 3, 4, 2, 2, 4, 0]
    np.testing.assert_allclose(t[2:], unit([1, 1])[[0, 0]], atol=1e-6)
    assert np.array_equal(t[:2], tok)


def test_gt_things_puts_gt_instances_on_the_teachers_thing_points():
    # teacher segment 1 holds two cars (GT 7, 8) and a road point; segment 2 is road; one car point unlabelled
    inst = np.array([1, 1, 1, 1, 1, 2, 2, 0])
    sem = np.array([CAR, CAR, CAR, CAR, ROAD, ROAD, ROAD, CAR])
    gtf = np.array([7, 7, 8, 8, 3, 3, 3, 8])
    tok = unit([1, 0], [0, 1])
    new, t = lf.edit_scan("gt_things", inst, tok, sem=sem, gt_frustum=gtf, min_points=1)
    assert new.tolist() == [3, 3, 4, 4, 1, 2, 2, 0]      # teacher ids 1, 2 stay (1 keeps its road point); cars after them
    assert len(t) == 4 and np.array_equal(t[:2], tok)


def test_gt_stuff_puts_one_gt_segment_per_stuff_class_on_the_teachers_stuff_points():
    # teacher segment 1 holds a car and road + sidewalk; segment 2 is road and building; one road point unlabelled
    inst = np.array([1, 1, 1, 1, 2, 2, 2, 0])
    sem = np.array([CAR, CAR, ROAD, SIDEWALK, ROAD, BUILDING, BUILDING, ROAD])
    gtf = np.array([7, 7, 3, 4, 3, 5, 5, 3])             # GT stuff: road 3, sidewalk 4, building 5
    tok = unit([1, 0], [0, 1])
    new, t = lf.edit_scan("gt_stuff", inst, tok, sem=sem, gt_frustum=gtf, min_points=1)
    # the car keeps teacher id 1; segment 2 loses every point (it was all stuff); road, sidewalk, building
    # follow in GT id order, the teacher's hole stays a hole
    assert new.tolist() == [1, 1, 2, 3, 2, 4, 4, 0]
    assert len(t) == 4 and np.array_equal(t[0], tok[0])


def test_gt_stuff_cover_also_fills_the_teachers_stuff_holes():
    inst = np.array([1, 1, 1, 1, 2, 2, 2, 0, 0])
    sem = np.array([CAR, CAR, ROAD, SIDEWALK, ROAD, BUILDING, BUILDING, ROAD, CAR])
    gtf = np.array([7, 7, 3, 4, 3, 5, 5, 3, 7])
    new, t = lf.edit_scan("gt_stuff_cover", inst, unit([1, 0], [0, 1]), sem=sem, gt_frustum=gtf, min_points=1)
    # as gt_stuff, and the unlabelled road point joins the road segment; the unlabelled car point stays a hole
    assert new.tolist() == [1, 1, 2, 3, 2, 4, 4, 2, 0]
    assert len(t) == 4


def test_gt_frustum_edits_refuse_samples_of_other_scans():
    from sal_lite.model.data import Sample
    pts, inst = np.zeros((3, 4), np.float32), np.array([1, 1, 0])
    pseudo = [Sample(pts, inst, None, scan_id="000000"), Sample(pts, inst, None, scan_id="000001")]
    swapped = [Sample(pts, inst, None, scan_id="000001"), Sample(pts, inst, None, scan_id="000000")]
    with pytest.raises(ValueError, match="same scans, in the same order"):
        lf.edit_samples("gt_support", pseudo, swapped)
    with pytest.raises(ValueError, match="same scans"):
        lf.edit_samples("gt_support", pseudo, pseudo[:1])
    out = lf.edit_samples("gt_support", pseudo, pseudo, min_points=1)
    assert [o.instance.tolist() for o in out] == [[1, 1, 0], [1, 1, 0]]

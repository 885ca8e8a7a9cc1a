"""Object coverage diagnostic (split vs merged GT objects) on hand-made cases."""
from __future__ import annotations

import numpy as np
import pytest

from sal_lite.evaluate.fragments import coverage_summary, object_coverage

CAR, ROAD = 1, 9


def _gt(sem, inst):
    return np.asarray(sem), np.asarray(inst)


def test_split_object_counts_pieces_and_best_iou():
    sem = np.array([CAR] * 100 + [ROAD] * 100)
    inst = np.array([1] * 100 + [0] * 100)
    pred = np.array([1] * 60 + [2] * 40 + [3] * 100)
    rows = object_coverage(pred, _gt(sem, inst))
    assert rows.tolist() == [[100, 0.6, 1.0, 2]]


def test_merged_object_has_low_precision_and_mask_and_min_points_apply():
    sem = np.array([CAR] * 100 + [ROAD] * 100 + [CAR] * 30)
    inst = np.array([1] * 100 + [0] * 100 + [2] * 30)               # car 2: 30 points < min_points
    pred = np.array([1] * 200 + [2] * 30)
    rows = object_coverage(pred, _gt(sem, inst))
    assert rows.tolist() == [[100, 0.5, 0.5, 1]]
    s = coverage_summary(rows)
    assert s["found"] == 0.0 and s["best_precision"] == 0.5         # IoU 0.5 is not > 0.5
    mask = np.arange(230) < 150                                       # half the road outside the mask
    assert object_coverage(pred, _gt(sem, inst), mask=mask)[0, 1] == pytest.approx(100 / 150)


def test_unsegmented_object_and_length_check():
    sem, inst = np.array([CAR] * 60), np.array([1] * 60)
    assert object_coverage(np.zeros(60, int), _gt(sem, inst)).tolist() == [[60, 0.0, 0.0, 0]]
    with pytest.raises(ValueError, match="59 predicted ids for 60 GT points"):
        object_coverage(np.zeros(59, int), _gt(sem, inst))
    assert coverage_summary(np.zeros((0, 4)))["objects"] == 0

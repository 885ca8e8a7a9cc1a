"""Linear probe (paper Table 3): segment labels, panoptic conversion, and a probe that must fit."""
from __future__ import annotations

import numpy as np
import pytest

from sal_lite.data import samples
from sal_lite.experiments import partial_labels
from sal_lite.model import probe
from sal_lite.model.infer import load_model
from sal_lite.prompt.zeroshot import label_space, panoptic_from_classes

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def test_majority_classes_counts_labelled_points_only():
    inst = np.array([1, 1, 1, 2, 2, 0, 3, 3])
    gt = np.array([1, 1, 4, 0, 0, 7, 2, 9])             # segment 2: only unlabelled points
    cls = probe.majority_classes(inst, gt, 3)
    assert cls.tolist() == [1, 0, 2]                      # a tie goes to the lower class id
    assert probe.majority_classes(np.array([1, 1, 1]), np.array([4, 4, 9]), 1).tolist() == [4]


def test_panoptic_from_classes_merges_stuff_keeps_things():
    space = label_space("semantic_kitti")
    inst = np.array([0, 1, 1, 2, 3, 3])
    sem, out = panoptic_from_classes(inst, np.array([1, 9, 9]), space)   # car, road, road
    assert sem.tolist() == [0, 1, 1, 9, 9, 9]
    assert out.tolist() == [0, 1, 1, 0, 0, 0]                # road: one segment (instance 0)


def test_fit_probe_refuses_a_single_class():
    with pytest.raises(ValueError, match="at least two"):
        probe.fit_probe(np.zeros((3, 4)), np.array([5, 5, 5]))


def test_probe_on_shipped_model_beats_majority_on_its_training_segments():
    """The probe reads real features: on the segments it was fitted on it must beat always
    answering the most frequent class (it could be wrong: e.g. all-constant features)."""
    model, _ = load_model(samples.checkpoint("gt"))
    X, y = probe.probe_examples(model, partial_labels.train_frames()[:4])
    assert X.shape == (len(y), model.cfg.d_model) and len(y) >= 40
    acc = (probe.fit_probe(X, y).predict(X) == y).mean()
    majority = np.bincount(y).max() / len(y)
    assert acc > majority + 0.1, (acc, majority)

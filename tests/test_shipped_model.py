"""The shipped SAL checkpoints (sal_lite/assets, paper §3.4) are the artefacts the Table-1 JSON describes."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from sal_lite.lidar.pseudo_io import read_pseudo, write_pseudo
from sal_lite.data import samples
from sal_lite.experiments import partial_labels as table1
from sal_lite.model.infer import load_model, predict_points

ASSETS = samples.assets_dir()
RESULT = table1.load_result()


pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def val_frame():
    return table1.val_frames()[0]


def test_pseudo_checkpoint_predicts_in_pseudo_label_format(val_frame, tmp_path):
    model, preset = load_model(ASSETS / "sal_classroom_pseudo.pt")
    assert preset.name == "classroom" and model.token_dim == 128         # LiteCLIP's token size
    inst, tok = predict_points(model, val_frame.points)
    write_pseudo(tmp_path / "p.npz", inst, tok, {"source": "test"})
    inst2, tok2, _ = read_pseudo(tmp_path / "p.npz", len(val_frame.points))
    assert np.array_equal(inst2, inst) and tok2.shape == (int(inst.max()), 128)
    assert np.array_equal(np.unique(inst[inst > 0]), np.arange(1, int(inst.max()) + 1))
    np.testing.assert_allclose(np.linalg.norm(tok2, axis=1), 1.0, atol=1e-5)


@pytest.mark.parametrize("stem", sorted(table1.SHIPPED.values()))
def test_shipped_pq_matches_recorded_json(val_frame, stem):
    """PQ on one val scan, recomputed from the shipped file, equals the JSON's (full cloud)."""
    variant = table1.shipped_variants(RESULT)[stem]
    pred = table1.predict_frames(ASSETS / f"{stem}.pt", [val_frame])
    got = table1.pq_dict(pred, [val_frame])
    want = RESULT["partial_labels"].row(variant).nested(f"per_scan_full/{val_frame.scan_id}")
    assert got == pytest.approx(want, abs=0.011)
    assert got["pq_all"] > 0.0                                            # a trained model, not an empty prediction


def test_shipped_checkpoints_are_small():
    for stem in table1.SHIPPED.values():
        assert (ASSETS / f"{stem}.pt").stat().st_size < 5e6


@pytest.mark.parametrize("stem", sorted(table1.SHIPPED.values()))
def test_shipped_checkpoints_load_though_they_store_removed_options(stem):
    """Written before the options off in both presets were removed (git tag pre-cleanup), the shipped
    files still store some of them — at their "off" values, which load as without them."""
    from sal_lite.model.infer import load_checkpoint
    from sal_lite.model.presets import CLASSROOM, REMOVED_TRAIN, removed_settings
    stored = load_checkpoint(ASSETS / f"{stem}.pt")["preset"]
    assert set(stored["train"]) & set(REMOVED_TRAIN) and not removed_settings(stored)
    model, preset = load_model(ASSETS / f"{stem}.pt")
    refit = stem == table1.SHIPPED["mix"]                 # its final-layer token head and namer are the refit (ours)
    assert preset.model == replace(CLASSROOM.model, final_token_head=refit, segment_namer=128 if refit else 0)
    assert preset.train.seq_labels == 0
    assert (model.decoder.final_token is not None) == refit and (model.namer is not None) == refit
    if refit:                                             # its namer is calibrated (ours): two means and the scale
        from sal_lite.model.namer import SHARPEN
        info = load_checkpoint(ASSETS / f"{stem}.pt")["token_refit"]["namer"]
        assert float(model.namer.sharpen) == info["sharpen"] == SHARPEN
        assert 0.3 < float(model.namer.namer_mean.norm()) < 0.95 and 0.3 < float(model.namer.teacher_mean.norm()) < 0.95


def test_both_token_heads_of_the_shipped_student_agree_across_the_result_files():
    """The claims file (notebook 08's live tables) and the Table-1 seeds table measure the shipped
    seed-0 student's zero-shot PQ on the same four val scans, with the refitted head (ours, "SAL") and
    with the paper's shared head ("SAL paper loss"): the numbers must be the same, and the refit must
    not be the paper's head under another name."""
    from sal_lite.experiments.zero_shot import PAPER_LOSS
    from sal_lite.experiments.report import CLAIMS_FILE
    from sal_lite.experiments.results import read_results
    claims, t1 = read_results(ASSETS / CLAIMS_FILE), read_results(ASSETS / samples.TABLE1_FILE)
    seeds = {r.variant: r for r in t1.tables["seeds"].rows}
    for method in ("SAL", PAPER_LOSS):
        for where in ("frustum", "full"):
            seed0 = seeds[f"zero_shot:{method}/{where}"].info["per_seed"]["semantic_kitti/pq"][0]
            assert round(claims.tables["zero_shot"].value(f"{method}/{where}", "semantic_kitti/pq"), 2) == seed0
    assert claims.tables["zero_shot"].value("SAL/full", "semantic_kitti/pq") != claims.tables["zero_shot"].value(
        f"{PAPER_LOSS}/full", "semantic_kitti/pq")

"""LiteSAM (the learned offline SAM stand-in) and its automatic mask generator (paper §3.2, Table A.1)."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from sal_lite.masks import amg
from sal_lite.masks.litesam import ARCH, LiteSAM, LiteSAMConfig, load_litesam, save_litesam
from sal_lite.masks.litesam_data import MaskSet, nested_targets, reduce_view
from sal_lite.masks.litesam_train import litesam_loss, sample_batch, train_litesam

TINY = LiteSAMConfig(widths=(8, 16, 16, 24, 24), feat=16, embed=8, token=32, pe_freqs=4)


# --- the automatic mask generator's filters, on hand-made logits --------------------------------
def test_point_grid_is_sams_grid():
    g = amg.build_point_grid(4)
    assert g.shape == (16, 2)
    np.testing.assert_allclose(g[:4, 0], [0.125, 0.375, 0.625, 0.875])   # first row: x varies
    np.testing.assert_allclose(g[:4, 1], 0.125)
    np.testing.assert_allclose(g[4, 1], 0.375)


def test_stability_score_is_iou_of_two_thresholds():
    z = torch.full((2, 10, 10), -5.0)
    z[0, 2:8, 2:8] = 3.0          # a sharp square: the same mask at 0 - 1 and 0 + 1 -> 1.0
    z[1, 2:8, 2:8] = 0.5          # 36 px above -1 ...
    z[1, 3:7, 3:7] = 2.0          # ... of which 16 px above +1 -> 16 / 36
    s = amg.stability_score(z, 0.0, 1.0)
    np.testing.assert_allclose(s.numpy(), [1.0, 16 / 36])


def test_mask_to_box_inclusive_xyxy_and_empty():
    m = torch.zeros(2, 6, 9, dtype=torch.bool)
    m[0, 1:4, 2:7] = True
    assert amg.mask_to_box(m).tolist() == [[2, 1, 6, 3], [0, 0, 0, 0]]


def test_box_nms_keeps_best_of_overlapping():
    boxes = torch.tensor([[0, 0, 10, 10], [1, 1, 10, 10], [20, 20, 30, 30]], dtype=torch.float32)
    keep = amg.box_nms(boxes, torch.tensor([0.5, 0.9, 0.1]), 0.7)
    assert keep.tolist() == [1, 2]           # box 0 overlaps box 1 (IoU 0.81) and scores lower


def test_remove_small_regions_holes_and_islands():
    m = np.zeros((40, 40), bool)
    m[5:30, 5:30] = True
    m[10:12, 10:12] = False       # a 4 px hole
    m[35:37, 35:37] = True        # a 4 px island
    filled, c1 = amg.remove_small_regions(m, 10, "holes")
    assert c1 and filled[10:12, 10:12].all()
    cleaned, c2 = amg.remove_small_regions(filled, 10, "islands")
    assert c2 and not cleaned[35:37, 35:37].any() and cleaned.sum() == 25 * 25
    only_small = np.zeros((20, 20), bool)
    only_small[1:3, 1:3] = only_small[10:13, 10:13] = True
    kept, _ = amg.remove_small_regions(only_small, 100, "islands")
    assert kept.sum() == 9        # every island is small: the largest is kept (SAM's rule)


def test_clean_small_in_box_equals_whole_image():
    rng = np.random.default_rng(0)
    for _ in range(20):
        m = np.zeros((60, 80), bool)
        y, x = rng.integers(5, 40), rng.integers(5, 60)
        m[y:y + rng.integers(2, 15), x:x + rng.integers(2, 15)] = True
        m[rng.integers(60, size=8), rng.integers(80, size=8)] ^= True
        full, _ = amg.remove_small_regions(m, 20, "holes")
        full, _ = amg.remove_small_regions(full, 20, "islands")
        fast, _ = amg._clean_small(m, 20)
        assert np.array_equal(full, fast)


def test_generator_filters_on_hand_made_model():
    """A model whose masks and IoUs are fixed: the filters keep exactly what they should."""
    class Fixed(LiteSAM):
        def encode(self, x):
            return {"feat": torch.zeros(1, 1, 16, 16), "emb": None, "stride": 4.0}

        def decode(self, state, points, size):
            P = points.shape[1]
            z = torch.full((1, P, 3, 16, 16), -10.0)
            z[..., 2:6, 2:6] = 10.0                      # level 0: stable square
            z[:, :, 1, 2:6, 2:6] = 0.5                   # level 1: unstable (only above 0 - 1)
            z[:, :, 2, 8:12, 8:12] = 10.0                # level 2: stable, but low predicted IoU
            iou = torch.tensor([0.95, 0.95, 0.5]).expand(1, P, 3)
            return z, iou
    gen = amg.LiteSamMaskGenerator(model=Fixed(TINY), preset="paper", points_per_side=2, min_mask_region_area=0,
                                   decoder="click")                # the paper's score filters drop level 2
    recs = gen.generate(np.zeros((64, 64, 3), np.uint8))
    assert len(recs) == 1                                 # 4 clicks give the same square: NMS keeps one
    r = recs[0]
    assert r["level"] == 0 and r["bbox"] == [8, 8, 16, 16]
    assert 248 <= r["area"] <= 256          # a 4x-upsampled square (bilinear rounds its corners)
    assert r["predicted_iou"] == pytest.approx(0.95) and r["stability_score"] == 1.0


def test_region_decoder_on_hand_made_affinities():
    """Affinities that say "same region" exactly where a hand-made partition agrees (a car of
    two parts on a road, a sign beside it): the generator returns the wholes, the parts nested
    in them, no mask twice, and the paper's flattening by area keeps exactly the wholes."""
    from sal_lite.masks import flatten_masks
    whole = np.ones((16, 24), int)                       # stride-4 grid of a 64 x 96 image
    whole[4:12, 3:13] = 2                                # the car
    whole[2:14, 17:21] = 3                               # the sign
    part = whole.copy()
    part[4:8, 3:13] = 4                                  # the car's cabin (its body stays 2)
    levels = [part, part, whole]                          # sub-part = part here

    def links(ids, offsets):
        out = torch.zeros(2 * len(offsets), *ids.shape)
        for k, d in enumerate(offsets):
            out[2 * k, :, :-d] = torch.from_numpy(np.where(ids[:, d:] == ids[:, :-d], 6.0, -6.0))
            out[2 * k + 1, :-d, :] = torch.from_numpy(np.where(ids[d:, :] == ids[:-d, :], 6.0, -6.0))
        return out

    class Fixed(LiteSAM):
        def encode(self, x):
            offs = (1, 3)
            aff = torch.stack([links(ids, offs) for ids in levels])[None]
            return {"feat": torch.zeros(1, 1, 16, 24), "emb": None, "aff": aff, "offsets": offs, "stride": 4.0}

    gen = amg.LiteSamMaskGenerator(model=Fixed(TINY), preset="classroom", points_per_side=16,
                                   min_mask_region_area=0, seed_min_area=2)
    recs = gen.generate(np.zeros((64, 96, 3), np.uint8))
    by_level = {l: sorted(r["area"] for r in recs if r["level"] == l) for l in range(3)}
    assert len(by_level[2]) == 3                          # road, car, sign: once each
    assert by_level[2][0] == pytest.approx(48 * 16, rel=0.15)        # the sign: 12 x 4 cells of 4 x 4 px
    assert by_level[2][1] == pytest.approx(80 * 16, rel=0.15)        # the car: 8 x 10 cells
    assert len(by_level[1]) == 4                          # road, body, cabin, sign
    wholes = [r["segmentation"] for r in recs if r["level"] == 2]
    for r in recs:                                        # nested: every part lies inside one whole
        inside = max((r["segmentation"] & w).sum() for w in wholes)
        assert inside >= 0.97 * r["area"]
    flat = flatten_masks(recs, sort_by="area")
    assert sorted(r["level"] for r in flat) == [2, 2, 2]
    assert all(0.9 < r["stability_score"] <= 1.0 for r in recs)      # clean partitions are stable


def test_upsample_partition_is_thresholded_bilinear_upsampling():
    """Upsampling a partition once gives, for every region, exactly the pixels where the bilinear
    upsampling of its ±4 indicator logits is > 0 (what the generator did mask by mask), on random
    partitions of odd sizes, and rejects a fractional stride."""
    from sal_lite.masks.litesam import upsample_logits, upsample_partition
    rng = np.random.default_rng(0)
    for _ in range(60):
        H, W = int(rng.integers(1, 50)), int(rng.integers(1, 50))
        lab = rng.integers(1, int(rng.integers(2, 6)), size=(-(-H // 4) + int(rng.integers(0, 2)), -(-W // 4)))
        up = upsample_partition(lab, 4.0, (H, W))
        for r in np.unique(lab):
            z = torch.from_numpy((lab == r).astype(np.float32) * 8 - 4)
            assert np.array_equal((upsample_logits(z[None], 4.0, (H, W))[0] > 0).numpy(), up == r)
    with pytest.raises(ValueError, match="integer stride"):
        upsample_partition(np.ones((3, 3), int), 2.5, (8, 8))


def test_region_masks_upsampled_per_partition_equal_per_mask(one_torch_thread):
    """The generator's shortcut (one upsampling per partition) returns the same records as
    upsampling every candidate's logits, on a rendered street image with the shipped weights."""
    from sal_lite.data.synth.render import render_camera_views

    class PerMask(amg.LiteSamMaskGenerator):
        def _candidates_regions(self, *args):
            cand = super()._candidates_regions(*args)
            cand.pop("partitions")
            return cand

    img = render_camera_views("kitti", 45000, 0)[0]["image"][:, :480]
    fast, slow = amg.LiteSamMaskGenerator(preset="classroom"), PerMask(preset="classroom")
    a, b = fast.generate(img), slow.generate(img)
    assert len(a) == len(b) > 20
    for x, y in zip(a, b):
        assert np.array_equal(x["segmentation"], y["segmentation"])
        assert (x["bbox"], x["predicted_iou"], x["level"]) == (y["bbox"], y["predicted_iou"], y["level"])


# --- the model and its training ----------------------------------------------------------------
def _toy_set(n: int = 4, seed: int = 0) -> MaskSet:
    """Images of coloured rectangles (wholes) made of two halves (parts) on a grey background."""
    rng = np.random.default_rng(seed)
    data = MaskSet()
    for _ in range(n):
        img = np.full((64, 128, 3), 120, np.uint8)
        inst = np.zeros((64, 128), np.uint16)
        part = np.ones((64, 128), np.uint32)
        for k in range(1, 4):
            y, x = rng.integers(0, 40), rng.integers(0, 100)
            h, w = rng.integers(12, 24), rng.integers(12, 28)
            img[y:y + h, x:x + w] = rng.integers(0, 255, 3)
            img[y:y + h // 2, x:x + w] //= 2
            inst[y:y + h, x:x + w] = k
            part[y:y + h, x:x + w] = 10 * k
            part[y:y + h // 2, x:x + w] = 10 * k + 1
        sem = np.where(inst > 0, 10, 0).astype(np.uint16)
        data.images.append(img)
        data.targets.append(nested_targets(sem, inst, part, np.zeros_like(part), img, n_superpixels=40))
        data.sources.append(("toy", seed, 0, "cam"))
    return data


def test_nested_targets_are_nested():
    data = _toy_set(2)
    for t in data.targets:
        sub, part, whole = t.astype(np.int64)
        assert len(np.unique(sub * 10**6 + part)) == len(np.unique(sub))      # a sub-part lies in one part
        assert len(np.unique(part * 10**6 + whole)) == len(np.unique(part))   # a part lies in one whole
        assert len(np.unique(whole)) <= len(np.unique(part)) <= len(np.unique(sub))


def test_reduce_view_halves_and_keeps_ids():
    img = np.zeros((10, 20, 3), np.uint8)
    ids = np.arange(200, dtype=np.int32).reshape(10, 20)
    small, b = reduce_view(img, {"ids": ids})
    assert small.shape == (5, 10, 3) and b["ids"].shape == (5, 10)
    assert b["ids"][0, 0] == ids[1, 1] and b["ids"][4, 9] == ids[9, 19]


def test_training_lowers_loss_and_outputs_nest(one_torch_thread):
    data = _toy_set(4)
    rng = np.random.default_rng(1)
    x, pts, tg = sample_batch(data, rng, 4, (64, 128), 16)
    assert x.shape == (4, 4, 64, 128) and tg.shape == (4, 16, 3, 32, 64)
    torch.manual_seed(0)
    before = LiteSAM(TINY).eval()
    with torch.no_grad():
        l0 = litesam_loss(*before(x, pts, (128, 256)), tg)["mask"].item()
    model, log = train_litesam(data, 60, 4, (64, 128), 16, 3e-3, 1e-4, cfg=TINY, log_every=20)
    with torch.no_grad():
        z, iou = model(x, pts, (128, 256))
        l1 = litesam_loss(z, iou, tg)["mask"].item()
    assert l1 < 0.8 * l0, (l0, l1)
    # whole ⊇ part on average: the whole output covers at least as much as the part output
    area = (z > 0).float().mean((-1, -2))                        # (B, P, 3)
    assert (area[..., 2] >= area[..., 1] - 0.02).float().mean() > 0.7


def test_checkpoint_round_trip_and_bad_files(tmp_path):
    torch.manual_seed(0)
    m = LiteSAM(TINY).eval()
    p = tmp_path / "ls.pt"
    save_litesam(m, p, {"note": "test"})
    m2, meta = load_litesam(p)
    assert meta == {"note": "test"} and m2.cfg == TINY
    x = torch.randn(1, 4, 32, 64)
    pts = torch.tensor([[[10.0, 20.0]]])
    with torch.no_grad():
        assert torch.equal(m(x, pts, (64, 128))[0], m2(x, pts, (64, 128))[0])
    bad = tmp_path / "corrupt.pt"
    bad.write_bytes(b"not a torch file")
    with pytest.raises(ValueError, match=r"corrupt\.pt: expected a LiteSAM checkpoint written by torch.save"):
        load_litesam(bad)
    other = tmp_path / "other.pt"
    torch.save({"arch": "liteclip", "state_dict": {}}, other)
    with pytest.raises(ValueError, match=rf"other\.pt: expected a LiteSAM checkpoint \(arch '{ARCH}'\), got arch 'liteclip'"):
        load_litesam(other)
    with pytest.raises(FileNotFoundError, match="missing.pt: LiteSAM checkpoint not found"):
        load_litesam(tmp_path / "missing.pt")


def test_crafted_pickle_is_refused(tmp_path):
    marker = tmp_path / "pwned"

    class Payload:
        def __reduce__(self):
            return (open, (str(marker), "w"))
    p = tmp_path / "evil.pt"
    torch.save({"arch": ARCH, "x": Payload()}, p)
    with pytest.raises(ValueError, match="evil.pt: expected a LiteSAM checkpoint .*refused"):
        load_litesam(p)
    assert not marker.exists()


@pytest.mark.parametrize("image, msg", [
    (np.zeros((10, 10), np.uint8), r"\(H, W, 3\) uint8"),
    (np.zeros((10, 10, 3), np.float32), r"\(H, W, 3\) uint8"),
    (np.zeros((10, 10, 4), np.uint8), r"\(H, W, 3\) uint8"),
    (np.zeros((0, 0, 3), np.uint8), "non-empty"),
])
def test_bad_images_are_refused(image, msg):
    gen = amg.LiteSamMaskGenerator(model=LiteSAM(TINY), preset="paper", points_per_side=2)
    with pytest.raises(ValueError, match=msg):
        gen.generate(image)


def test_shipped_litesam_loads_weights_only():
    model, meta = load_litesam()
    assert sum(p.numel() for p in model.parameters()) <= 5_000_000
    assert meta["train_seeds"][0] >= 30_000 and meta["data_fingerprint"]

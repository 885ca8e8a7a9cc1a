"""LiteSAM's region decoder (sal_lite.masks.regions) on hand-made affinities."""
import numpy as np
import pytest

from sal_lite.masks import regions


def _links(ids: np.ndarray, offsets=(1,), noise: np.ndarray | None = None, wrong: float = 0.02):
    """Affinity logits (2·len(offsets), h, w) that say "same region" exactly where ``ids`` agree."""
    h, w = ids.shape
    out = np.zeros((2 * len(offsets), h, w), np.float32)
    for k, d in enumerate(offsets):
        out[2 * k, :, :-d] = np.where(ids[:, d:] == ids[:, :-d], 4.0, -4.0)
        out[2 * k + 1, :-d, :] = np.where(ids[d:, :] == ids[:-d, :], 4.0, -4.0)
    return out


def test_two_squares_become_three_regions():
    ids = np.ones((20, 30), int)
    ids[3:10, 3:12] = 2
    ids[8:17, 15:27] = 3
    probs = regions.boundary_probabilities(_links(ids), (1,))
    lab = regions.seeded_watershed(probs[0][1], probs[0][2], 0.1, 4)
    # every true region is one label, and labels follow the true regions (up to the one-pixel border)
    for k in (2, 3):
        inner = np.zeros_like(ids, bool)
        inner[np.nonzero(ids == k)] = True
        vals = np.unique(lab[inner & (regions.boundary_map(probs[0][1], probs[0][2]) < 0.5)])
        assert len(vals) == 1
    assert len(np.unique(lab)) == 3


def test_merge_joins_a_weak_cut_and_keeps_a_strong_one():
    """A square cut in two by a weak line (boundary prob 0.3) and a neighbour behind a strong
    edge (0.98): merging below 0.6 joins the halves only; stability replays the sequence."""
    lab = np.ones((12, 24), np.int32)
    lab[:, 6:12] = 2          # left half of the object
    lab[:, 12:18] = 3         # right half of the object
    lab[:, 18:] = 4
    probs = regions.boundary_probabilities(_links(lab), (1,))
    right = probs[0][1].copy()
    right[:, 11] = 0.3        # the weak cut between 2 and 3
    probs = [(1, right, probs[0][2])]
    seq = regions.merge_regions(lab, probs, 0.99)
    assert [(i, j) for _, i, j in seq][0] == (2, 3) and seq[0][0] == pytest.approx(0.3)
    merged = regions.replay(lab, seq, 0.6)
    assert len(np.unique(merged)) == 3 and (merged[:, 6:18] == merged[0, 6]).all()
    assert len(np.unique(regions.replay(lab, seq, 0.2))) == 4           # nothing merged below 0.3
    assert len(np.unique(regions.replay(lab, seq, 0.999))) == 1          # everything above 0.98


def test_long_range_evidence_decides_a_merge():
    """Two regions whose neighbour links are ambiguous (0.55): long-range links saying
    "same" pull the mean below 0.5, "different" push it above."""
    lab = np.ones((16, 16), np.int32)
    lab[:, 8:] = 2
    same = np.ones_like(lab)
    for verdict, expect in ((same, 1), (lab, 2)):
        p = regions.boundary_probabilities(_links(verdict, (1, 4)), (1, 4))
        short_r = np.full_like(p[0][1], 0.01)
        short_r[:, 7] = 0.55
        p[0] = (1, short_r, np.full_like(p[0][2], 0.01))
        seq = regions.merge_regions(lab, p, 1.0)
        assert len(np.unique(regions.replay(lab, seq, 0.5))) == expect


def test_thin_regions_without_interior_still_get_seeds():
    """Stripes two pixels wide have no pixel with all four links confident: each stripe
    (a link component) is its own seed instead of the image becoming one region."""
    ids = np.repeat(np.arange(12)[:, None] // 2, 20, 1)
    probs = regions.boundary_probabilities(_links(ids), (1,))
    lab = regions.seeded_watershed(probs[0][1], probs[0][2], 0.01, 4)
    assert len(np.unique(lab)) == 6
    assert all(len(np.unique(lab[ids == k])) == 1 for k in range(6))

"""Hungarian matching and loss terms of the SAL model (paper App. A.2) against brute force."""
from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from sal_lite.model.matching import hungarian, matching_cost, pairwise_bce, pairwise_dice


def _brute_force(cost: np.ndarray) -> float:
    """Minimum total cost over all injective maps of the smaller side into the larger."""
    q, t = cost.shape
    if q >= t:
        return min(sum(cost[r, j] for j, r in enumerate(rows)) for rows in itertools.permutations(range(q), t))
    return min(sum(cost[i, c] for i, c in enumerate(cols)) for cols in itertools.permutations(range(t), q))


@pytest.mark.parametrize("shape,seed", [((4, 4), 0), ((6, 3), 1), ((3, 5), 2), ((7, 7), 3)])
def test_hungarian_total_cost_equals_brute_force(shape, seed):
    cost = np.random.default_rng(seed).random(shape)
    rows, cols = hungarian(cost)
    assert len(rows) == min(shape) and len(set(rows)) == len(rows) and len(set(cols)) == len(cols)
    assert cost[rows, cols].sum() == pytest.approx(_brute_force(cost), abs=1e-12)


def test_matching_finds_the_right_query_per_target_on_a_planted_case():
    """Targets are exact copies of query masks 4, 0, 2 (permuted): matching recovers them."""
    g = torch.Generator().manual_seed(0)
    targets = (torch.rand(3, 200, generator=g) < 0.4).float()
    logits = torch.randn(5, 200, generator=g)
    for q, t in ((4, 0), (0, 1), (2, 2)):
        logits[q] = (targets[t] * 2 - 1) * 8
    rows, cols = hungarian(matching_cost(torch.zeros(5), logits, targets, (2.0, 5.0, 5.0)))
    assert dict(zip(cols.tolist(), rows.tolist())) == {0: 4, 1: 0, 2: 2}


def test_pairwise_bce_and_dice_equal_direct_formulas():
    g = torch.Generator().manual_seed(1)
    logits, targets = torch.randn(4, 30, generator=g), (torch.rand(3, 30, generator=g) < 0.5).float()
    bce, dice = pairwise_bce(logits, targets), pairwise_dice(logits, targets)
    for q in range(4):
        for t in range(3):
            ref = F.binary_cross_entropy_with_logits(logits[q], targets[t])
            p = logits[q].sigmoid()
            ref_dice = 1 - (2 * (p * targets[t]).sum() + 1) / (p.sum() + targets[t].sum() + 1)
            assert bce[q, t] == pytest.approx(float(ref), abs=1e-5)
            assert dice[q, t] == pytest.approx(float(ref_dice), abs=1e-6)


def test_dice_hand_case():
    """p = sigmoid(0) = 0.5 on 4 points, target 1 on 2 of them: 1 - (2·1 + 1)/(2 + 2 + 1) = 0.4."""
    d = pairwise_dice(torch.zeros(1, 4), torch.tensor([[1.0, 1.0, 0.0, 0.0]]))
    assert float(d) == pytest.approx(0.4)


def test_hungarian_rejects_non_finite_cost():
    cost = np.array([[0.0, np.nan], [1.0, 0.0]])
    with pytest.raises(ValueError, match="non-finite"):
        hungarian(cost)


def test_loss_point_sampling_covers_small_segments():
    """Half of the sampled points are stratified per segment: a 3-point and a 10-point segment
    beside a 5000-point one are sampled completely (quota 100 / 3 = 33 each); no duplicates."""
    from sal_lite.model.losses import sample_points
    inst = torch.cat([torch.full((5000,), 1), torch.full((10,), 2), torch.full((3,), 3), torch.zeros(50, dtype=torch.long)])
    sel = sample_points(inst, 200, torch.Generator().manual_seed(0))
    assert len(torch.unique(sel)) == len(sel) and (inst[sel] > 0).all()
    assert int((inst[sel] == 2).sum()) == 10 and int((inst[sel] == 3).sum()) == 3
    assert 100 <= int((inst[sel] == 1).sum()) <= 200


def test_matched_bce_dice_are_the_diagonals_of_the_pairwise_costs():
    from sal_lite.model.matching import matched_bce_dice
    g = torch.Generator().manual_seed(4)
    x = torch.randn(9, 300, generator=g) * 4
    y = (torch.rand(9, 300, generator=g) < 0.3).float()
    bce, dice = matched_bce_dice(x, y)
    assert torch.allclose(bce, pairwise_bce(x, y).diagonal().mean(), rtol=1e-6)
    assert torch.allclose(dice, pairwise_dice(x, y).diagonal().mean(), rtol=1e-6)
    assert 0 < float(dice) < 1 and float(bce) > 0

"""LiteSAM's automatic mask generator against SAM's own helpers (segment_anything.utils.amg).

Needs the optional foundation extra (``bash scripts/setup_foundation.sh``; CI runs this file in
``.venv-foundation``); skipped with that reason elsewhere. Same inputs, same outputs: the point
grid, the stability score, mask-to-box and small-region removal (holes and islands).
"""
from __future__ import annotations

import numpy as np
import pytest

_REASON = ("optional foundation extra (segment_anything + torchvision) not installed: run "
           "`bash scripts/setup_foundation.sh`, then `.venv-foundation/bin/pytest tests/test_amg_reference.py`")
torch = pytest.importorskip("torch")
pytest.importorskip("torchvision", reason=_REASON)
sam_amg = pytest.importorskip("segment_anything.utils.amg", reason=_REASON)

from sal_lite.masks import amg  # noqa: E402


def _random_logits(seed: int, n: int = 12, h: int = 40, w: int = 56) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    z = torch.randn(n, 1, h // 4, w // 4, generator=g) * 4
    return torch.nn.functional.interpolate(z, size=(h, w), mode="bilinear", align_corners=False)[:, 0]


@pytest.mark.parametrize("n", [1, 4, 32])
def test_point_grid_equals_sams(n):
    np.testing.assert_allclose(amg.build_point_grid(n), sam_amg.build_point_grid(n))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_stability_score_equals_sams(seed):
    z = _random_logits(seed)
    for thr, off in ((0.0, 1.0), (0.5, 0.25)):
        ours = amg.stability_score(z, thr, off)
        ref = sam_amg.calculate_stability_score(z, thr, off)
        torch.testing.assert_close(ours, ref.float(), equal_nan=True)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_mask_to_box_equals_sams(seed):
    m = _random_logits(seed) > 2.0
    m[0] = False                                       # an empty mask -> [0, 0, 0, 0] in both
    assert torch.equal(amg.mask_to_box(m), sam_amg.batched_mask_to_box(m))


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
@pytest.mark.parametrize("mode", ["holes", "islands"])
def test_remove_small_regions_equals_sams(seed, mode):
    for k, z in enumerate(_random_logits(seed, n=6, h=80, w=96)):
        m = (z > 0).numpy()
        for area in (5, 40, 400):
            ours, c1 = amg.remove_small_regions(m, area, mode)
            ref, c2 = sam_amg.remove_small_regions(m, area, mode)
            assert c1 == c2 and np.array_equal(ours, ref), (k, area)

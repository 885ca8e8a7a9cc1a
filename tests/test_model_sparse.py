"""Sparse voxel ops of the SAL backbone agree with dense torch convolutions (paper §3.4)."""
from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F

from sal_lite.model.backbone import SparseUNet
from sal_lite.model.sparse import (OFFSETS_2, OFFSETS_3, DownConv3d, SparseTensor, SubMConv3d,
                                   UpConv3d, voxel_mean, voxelize)


pytestmark = pytest.mark.usefixtures("one_torch_thread")

D, CIN, COUT = 8, 3, 5


def _grid(seed: int = 0, density: float = 0.3):
    g = torch.Generator().manual_seed(seed)
    occ = torch.rand(D, D, D, generator=g) < density
    xyz = torch.nonzero(occ)
    coords = torch.cat([torch.zeros(len(xyz), 1, dtype=torch.int64), xyz], 1)
    feats = torch.randn(len(xyz), CIN, generator=g)
    dense = torch.zeros(1, CIN, D, D, D)
    dense[0, :, xyz[:, 0], xyz[:, 1], xyz[:, 2]] = feats.T
    return SparseTensor(feats, coords), dense


def _at(dense: torch.Tensor, coords: torch.Tensor) -> torch.Tensor:
    """(1, C, X, Y, Z) dense -> (V, C) at the given voxel coordinates."""
    return dense[0][:, coords[:, 1], coords[:, 2], coords[:, 3]].T


@pytest.mark.parametrize("grad", [True, False])
@pytest.mark.parametrize("density", [0.3, 0.02])
def test_submanifold_conv_equals_dense_conv3d_at_occupied_voxels(grad, density):
    """With autograd (training: one index_add_ per offset) and without (CPU inference: one sparse
    sum, pair_sum_matrix); at density 0.02 most voxels have no neighbour."""
    torch.manual_seed(0)
    x, dense = _grid(density=density)
    conv = SubMConv3d(CIN, COUT)
    w = torch.zeros(COUT, CIN, 3, 3, 3)
    for k, (dx, dy, dz) in enumerate(OFFSETS_3.tolist()):
        w[:, :, dx + 1, dy + 1, dz + 1] = conv.weight[k].detach().T
    ref = _at(F.conv3d(dense, w, padding=1), x.coords)
    with torch.set_grad_enabled(grad):
        got = conv(x).feats
    assert torch.allclose(got, ref, atol=1e-5) and got.requires_grad == grad
    assert (("subm_sum", 1) in x.cache) == (not grad)


def test_submanifold_conv_without_any_neighbour_pair():
    x = SparseTensor(torch.randn(3, CIN), torch.tensor([[0, 0, 0, 0], [0, 4, 4, 4], [1, 0, 0, 0]]))
    conv = SubMConv3d(CIN, COUT)
    with torch.no_grad():
        assert torch.allclose(conv(x).feats, x.feats @ conv.weight[13])


def test_strided_down_and_transposed_up_conv_equal_dense():
    torch.manual_seed(1)
    x, dense = _grid(seed=1)
    down, up = DownConv3d(CIN, COUT), UpConv3d(COUT, CIN)
    y = down(x)
    w = torch.zeros(COUT, CIN, 2, 2, 2)
    for o, (a, b, c) in enumerate(OFFSETS_2.tolist()):
        w[:, :, a, b, c] = down.weight[o].detach().T
    assert torch.allclose(y.feats, _at(F.conv3d(dense, w, stride=2), y.coords), atol=1e-5)
    assert len(y.coords) == len(torch.unique(x.coords[:, 1:] // 2, dim=0))  # one voxel per occupied parent
    z = up(y, x)
    wt = torch.zeros(COUT, CIN, 2, 2, 2)
    for o, (a, b, c) in enumerate(OFFSETS_2.tolist()):
        wt[:, :, a, b, c] = up.weight[o].detach()
    coarse = torch.zeros(1, COUT, D // 2, D // 2, D // 2)
    coarse[0, :, y.coords[:, 1], y.coords[:, 2], y.coords[:, 3]] = y.feats.detach().T
    assert torch.allclose(z.feats, _at(F.conv_transpose3d(coarse, wt, stride=2), x.coords), atol=1e-5)


def test_voxelize_maps_each_point_to_its_floor_cell_and_means():
    g = torch.Generator().manual_seed(2)
    xyz = torch.rand(500, 3, generator=g) * 4 - 2                        # includes negative coordinates
    coords, p2v = voxelize(xyz, 0.5)
    assert torch.equal(coords[p2v, 1:], torch.floor(xyz / 0.5).long())
    assert len(coords) == len(torch.unique(torch.floor(xyz / 0.5), dim=0))
    mean = voxel_mean(xyz, p2v, len(coords))
    v = int(p2v[0])
    assert torch.allclose(mean[v], xyz[p2v == v].mean(0), atol=1e-6)


def test_unet_is_translation_equivariant_by_whole_coarsest_cells():
    """Shifting every voxel by a multiple of the coarsest stride changes nothing (sparse ops
    depend on relative coordinates only); a brute-force check of the kernel maps."""
    torch.manual_seed(3)
    x, _ = _grid(seed=3, density=0.4)
    net = SparseUNet(CIN, (4, 8, 8)).eval()
    shifted = SparseTensor(x.feats, x.coords + torch.tensor([0, 4, -8, 12]))
    assert torch.allclose(net(x).feats, net(shifted).feats, atol=1e-5)


def test_submanifold_conv_gradients_equal_dense_conv3d_gradients():
    torch.manual_seed(4)
    x, dense = _grid(seed=4)
    feats = x.feats.clone().requires_grad_(True)
    conv = SubMConv3d(CIN, COUT)
    g_out = torch.randn(len(feats), COUT)
    (conv(SparseTensor(feats, x.coords)).feats * g_out).sum().backward()
    w = torch.zeros(COUT, CIN, 3, 3, 3)
    for k, (dx, dy, dz) in enumerate(OFFSETS_3.tolist()):
        w[:, :, dx + 1, dy + 1, dz + 1] = conv.weight[k].detach().T
    w.requires_grad_(True)
    d = dense.clone().requires_grad_(True)
    (_at(F.conv3d(d, w, padding=1), x.coords) * g_out).sum().backward()
    assert torch.allclose(feats.grad, _at(d.grad, x.coords), atol=1e-5)
    for k, (dx, dy, dz) in enumerate(OFFSETS_3.tolist()):
        assert torch.allclose(conv.weight.grad[k], w.grad[:, :, dx + 1, dy + 1, dz + 1].T, atol=1e-4)

"""Sparse voxels and sparse 3-D convolutions in plain PyTorch (paper §3.4, App. A.2).

The paper's backbone is a Minkowski U-Net (Choy et al., CVPR 2019). This module
re-implements the three operators such a U-Net needs, without MinkowskiEngine or
spconv, over *occupied voxels only*:

* :func:`voxelize` — points -> unique voxel coordinates + point-to-voxel index.
* :class:`SubMConv3d` — submanifold 3×3×3 convolution: output only at input sites,
  each output sums ``W_d · f(x + d)`` over the 27 offsets ``d`` whose neighbour is
  occupied (equal to a dense ``conv3d(padding=1)`` evaluated at occupied voxels).
* :class:`DownConv3d` / :class:`UpConv3d` — kernel 2, stride 2 strided convolution and
  its transpose (equal to dense ``conv3d`` / ``conv_transpose3d`` with kernel 2, stride 2).

Voxel coordinates are (V, 4) int64 rows ``(b, x, y, z)`` (b = sample in the batch) in the
grid units of their level. Neighbour lookup packs coordinates into one int64 key, sorts
the keys once and finds the neighbours with a sorted search (:func:`submanifold_map`). The
submanifold conv then, per offset, gathers the features of the existing (input, output) pairs
(``index_select``), multiplies by that offset's (Cin, Cout) kernel and scatter-adds in place — on
lidar surfaces only ~8 of the 27 neighbours exist, so this is ~5× faster on 2 CPU cores than gathering a dense
(V, 27·Cin) neighbour matrix. Kernel maps are cached in :attr:`SparseTensor.cache` so all
layers of one level share them.
"""
from __future__ import annotations

import itertools
import math
import warnings
from dataclasses import dataclass, field

import numpy as np
import torch
from torch import nn

_BITS = 18                    # bits per spatial axis: |coord| < 2**17 voxels
_OFF = 1 << (_BITS - 1)
OFFSETS_3 = torch.tensor(list(itertools.product((-1, 0, 1), repeat=3)), dtype=torch.int64)  # (27, 3)
OFFSETS_2 = torch.tensor(list(itertools.product((0, 1), repeat=3)), dtype=torch.int64)      # (8, 3)
CENTER = 13                   # index of (0, 0, 0) in OFFSETS_3


def pack_keys(coords: torch.Tensor) -> torch.Tensor:
    """(V, 4) int64 ``(b, x, y, z)`` -> (V,) int64 keys, monotone in (b, x, y, z)."""
    if coords.numel() and (coords[:, 1:].abs().max() >= _OFF or coords[:, 0].min() < 0):
        raise ValueError(f"voxel coordinates must satisfy |xyz| < {_OFF} and b >= 0; "
                         f"got |xyz| max {int(coords[:, 1:].abs().max())}, b min {int(coords[:, 0].min())}")
    b, x, y, z = (coords[:, i] for i in range(4))
    return (b << (3 * _BITS)) | ((x + _OFF) << (2 * _BITS)) | ((y + _OFF) << _BITS) | (z + _OFF)


def unpack_keys(keys: torch.Tensor) -> torch.Tensor:
    """Inverse of :func:`pack_keys`: (V,) int64 keys -> (V, 4) int64 ``(b, x, y, z)``."""
    field = (1 << _BITS) - 1
    return torch.stack([keys >> (3 * _BITS), ((keys >> (2 * _BITS)) & field) - _OFF,
                        ((keys >> _BITS) & field) - _OFF, (keys & field) - _OFF], 1)


def _key_delta(d: torch.Tensor) -> torch.Tensor:
    """Key difference of a spatial offset (K, 3): key(c + d) = key(c) + delta (no field overflow)."""
    return (d[:, 0] << (2 * _BITS)) + (d[:, 1] << _BITS) + d[:, 2]


@dataclass
class SparseTensor:
    """Features on occupied voxels of one level.

    feats:  (V, C) float32.  coords: (V, 4) int64 ``(b, x, y, z)`` in this level's grid units.
    stride: voxel size of this level / input voxel size (1, 2, 4, ...).
    cache:  kernel maps shared by every tensor derived from the same input (keyed by stride).
    """

    feats: torch.Tensor
    coords: torch.Tensor
    stride: int = 1
    cache: dict = field(default_factory=dict)

    def replace(self, feats: torch.Tensor) -> "SparseTensor":
        return SparseTensor(feats, self.coords, self.stride, self.cache)


def voxelize(xyz: torch.Tensor, voxel_size: float, batch: torch.Tensor | None = None
             ) -> tuple[torch.Tensor, torch.Tensor]:
    """Points -> occupied voxels.

    xyz: (N, 3) float, metres. batch: (N,) int64 sample index or None (all 0).
    Returns ``coords`` (V, 4) int64 ``(b, floor(x/s), floor(y/s), floor(z/s))`` sorted by key,
    and ``point2voxel`` (N,) int64 with ``coords[point2voxel[i]]`` the voxel of point i.
    """
    if voxel_size <= 0:
        raise ValueError(f"voxel_size must be > 0 metres, got {voxel_size}")
    if xyz.ndim != 2 or xyz.shape[1] != 3:
        raise ValueError(f"xyz must be (N, 3), got {tuple(xyz.shape)}")
    dev = xyz.device
    b = torch.zeros(len(xyz), dtype=torch.int64, device=dev) if batch is None else batch.to(torch.int64)
    grid = torch.floor(xyz / voxel_size).to(torch.int64)
    uniq, point2voxel = torch.unique(pack_keys(torch.cat([b[:, None], grid], 1)), return_inverse=True)
    return unpack_keys(uniq), point2voxel


def voxel_mean(values: torch.Tensor, point2voxel: torch.Tensor, n_voxels: int) -> torch.Tensor:
    """(N, C) per-point values -> (V, C) mean over the points of each voxel."""
    total = values.new_zeros(n_voxels, values.shape[1]).index_add_(0, point2voxel, values)
    count = values.new_zeros(n_voxels).index_add_(0, point2voxel, torch.ones_like(values[:, 0]))
    return total / count.clamp_min(1)[:, None]


def submanifold_map(coords: torch.Tensor) -> list[tuple[int, torch.Tensor, torch.Tensor]]:
    """Kernel map of a 3×3×3 submanifold conv: for each non-centre offset k with any pair,
    ``(k, in_idx, out_idx)`` (M_k,) int64 with ``coords[in_idx] = coords[out_idx] + OFFSETS_3[k]``,
    in increasing k (the order the conv accumulates in).

    Only the 13 offsets before the centre are searched: offset ``26 - k`` is ``-OFFSETS_3[k]``, so
    its pairs are offset k's with in and out swapped. The queries ``sorted_keys + delta`` are
    sorted, and on CPU numpy's ``searchsorted`` (which exploits sorted queries) runs them ~2×
    faster than torch's. When ``coords`` are already sorted by key (as :func:`voxelize` and
    :func:`downsample_map` return them) every ``out_idx`` is increasing, and on CPU the whole map
    is built in numpy."""
    keys = pack_keys(coords)
    V = len(keys)
    if V == 0:
        return []
    deltas = _key_delta(OFFSETS_3.to(keys.device))
    half: dict[int, tuple[torch.Tensor, torch.Tensor]] = {}
    if keys.device.type == "cpu" and (V == 1 or bool((keys[1:] > keys[:-1]).all())):
        # already sorted (voxelize, downsample_map): every step in numpy, whose searchsorted exploits the
        # sorted queries (measured ~2× faster than torch's; the whole map 1.7× faster than in torch ops)
        sk, dk = keys.numpy(), deltas.numpy()
        for k in range(CENTER):
            query = sk + dk[k]                                           # sorted
            pos = np.searchsorted(sk, query)
            np.minimum(pos, V - 1, out=pos)
            here = np.flatnonzero(sk[pos] == query)                      # voxels with a neighbour at d_k
            if len(here):
                half[k] = (torch.from_numpy(pos[here]), torch.from_numpy(here))   # (in, out)
    else:
        order = torch.argsort(keys)
        sorted_keys = keys[order]
        for k in range(CENTER):
            query = sorted_keys + deltas[k]                              # sorted
            pos = torch.searchsorted(sorted_keys, query).clamp_max_(V - 1)
            here = torch.nonzero(sorted_keys[pos] == query).flatten()    # sorted positions with a neighbour
            if len(here):
                half[k] = (order[pos[here]], order[here])               # (in, out): coords[in] = coords[out] + d_k
    maps = [(k, i, o) for k, (i, o) in half.items()]
    maps += [(26 - k, o, i) for k, (i, o) in reversed(half.items())]   # -d_k: the same pairs, swapped
    return maps


def downsample_map(coords: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, list[torch.Tensor]]:
    """Stride-2 map: coarse coords (Vc, 4), parent (V,) index into them, and per offset
    o in OFFSETS_2 the fine voxels whose ``coords % 2`` equals it."""
    fine = coords[:, 1:]
    coarse = torch.cat([coords[:, :1], torch.div(fine, 2, rounding_mode="floor")], 1)
    uniq, parent = torch.unique(pack_keys(coarse), return_inverse=True)
    coarse_coords = unpack_keys(uniq)
    off = fine - 2 * coarse[:, 1:]                                       # (V, 3) in {0, 1}
    code = off[:, 0] * 4 + off[:, 1] * 2 + off[:, 2]
    groups = [torch.nonzero(code == o).flatten() for o in range(8)]
    return coarse_coords, parent, groups


def _kernel_param(k: int, cin: int, cout: int) -> nn.Parameter:
    w = torch.empty(k, cin, cout)
    bound = 1.0 / math.sqrt(k * cin)
    nn.init.uniform_(w, -bound * math.sqrt(3), bound * math.sqrt(3))
    return nn.Parameter(w)


class SubMConv3d(nn.Module):
    """Submanifold 3×3×3 convolution. weight (27, Cin, Cout); ``weight[k]`` multiplies the
    neighbour at ``x + OFFSETS_3[k]`` (dense equivalent: ``w[:, :, dx+1, dy+1, dz+1].T``)."""

    def __init__(self, cin: int, cout: int, bias: bool = False):
        super().__init__()
        self.weight = _kernel_param(27, cin, cout)
        self.bias = nn.Parameter(torch.zeros(cout)) if bias else None

    def forward(self, x: SparseTensor) -> SparseTensor:
        key = ("subm", x.stride)
        if key not in x.cache:
            x.cache[key] = submanifold_map(x.coords)
        maps = x.cache[key]
        if torch.is_grad_enabled() or x.feats.device.type != "cpu":
            out = x.feats @ self.weight[CENTER]                         # (V, Cout), fresh tensor
            for k, i, o in maps:
                out.index_add_(0, o, x.feats.index_select(0, i) @ self.weight[k])   # in place: no copy of out
        else:                                                           # CPU inference: one sparse sum
            if ("subm_sum", x.stride) not in x.cache:
                x.cache[("subm_sum", x.stride)] = pair_sum_matrix(maps, len(x.coords))
            out = _gather_gemm_sum(x.feats, self.weight, maps, *x.cache[("subm_sum", x.stride)])
        return x.replace(out if self.bias is None else out + self.bias)


def pair_sum_matrix(maps: list[tuple[int, torch.Tensor, torch.Tensor]], n: int) -> tuple[torch.Tensor, list[int]]:
    """The scatter of a kernel map as one sparse matrix: (S, starts) with S (n, M) CSR, M the pairs of
    ``maps`` (:func:`submanifold_map`) stacked offset after offset from ``starts[j]`` on, and
    ``S[o, m] = 1`` where pair m writes output voxel o. ``S @ Y`` adds every pair's row of Y (M, C)
    into its output: the sums of ``index_add_`` (per output, in the order of increasing offset), as
    one row-parallel product. Built once per level without sorting: each output has at most one pair
    per offset, so its pairs' slots are counted offset by offset."""
    sizes = [len(o) for _, _, o in maps]
    starts = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    outs = [o.numpy() for _, _, o in maps]
    count = np.bincount(np.concatenate(outs), minlength=n) if outs else np.zeros(n, np.int64)   # pairs per output
    crow = np.concatenate([[0], np.cumsum(count)])
    col = np.empty(int(starts[-1]), np.int64)
    fill = crow[:-1].copy()
    for j, o in enumerate(outs):                                        # outputs of one offset are distinct
        col[fill[o]] = np.arange(starts[j], starts[j + 1])
        fill[o] += 1
    with warnings.catch_warnings():                                     # CSR support is "beta" in torch
        warnings.simplefilter("ignore", UserWarning)
        S = torch.sparse_csr_tensor(torch.from_numpy(crow), torch.from_numpy(col), torch.ones(len(col)),
                                    (n, len(col)), check_invariants=False)
    return S, starts.tolist()


def _gather_gemm_sum(feats: torch.Tensor, weight: torch.Tensor, maps: list, S: torch.Tensor,
                     starts: list[int]) -> torch.Tensor:
    """The submanifold conv of :class:`SubMConv3d` without autograd: every pair's product
    ``feats[in] @ weight[k]`` into one (M, Cout) buffer, then one sparse product ``S @ Y``
    (:func:`pair_sum_matrix`) in place of 26 ``index_add_`` — measured ~1.7× faster on two threads
    (``index_add_`` runs on one), the same sums to float rounding."""
    y = feats.new_empty(starts[-1], weight.shape[2])
    for (k, i, _), a, b in zip(maps, starts[:-1], starts[1:]):
        torch.mm(feats.index_select(0, i), weight[k], out=y[a:b])
    out = feats @ weight[CENTER]
    return out.add_(torch.sparse.mm(S, y)) if len(y) else out


class DownConv3d(nn.Module):
    """Kernel-2, stride-2 sparse convolution: each coarse voxel sums its ≤ 8 children,
    ``weight[o]`` (Cin, Cout) for the child at offset OFFSETS_2[o]."""

    def __init__(self, cin: int, cout: int):
        super().__init__()
        self.weight = _kernel_param(8, cin, cout)

    def forward(self, x: SparseTensor) -> SparseTensor:
        key = ("down", x.stride)
        if key not in x.cache:
            x.cache[key] = downsample_map(x.coords)
        coarse, parent, groups = x.cache[key]
        out = x.feats.new_zeros(len(coarse), self.weight.shape[2])      # (Vc, Cout)
        used = [(o, idx) for o, idx in enumerate(groups) if len(idx)]
        if used:
            src = torch.cat([x.feats.index_select(0, idx) @ self.weight[o] for o, idx in used])  # (V, Cout)
            out.index_add_(0, torch.cat([parent[idx] for _, idx in used]), src)
        return SparseTensor(out, coarse, x.stride * 2, x.cache)


class UpConv3d(nn.Module):
    """Transposed kernel-2, stride-2 sparse convolution back onto the finer level's voxels
    (those of ``skip``): fine voxel at offset o of its parent gets ``parent_feat @ weight[o]``."""

    def __init__(self, cin: int, cout: int):
        super().__init__()
        self.weight = _kernel_param(8, cin, cout)

    def forward(self, x: SparseTensor, skip: SparseTensor) -> SparseTensor:
        _, parent, groups = skip.cache[("down", skip.stride)]
        out = x.feats.new_zeros(len(skip.coords), self.weight.shape[2])  # (V_fine, Cout)
        used = [(o, idx) for o, idx in enumerate(groups) if len(idx)]
        if used:
            src = torch.cat([x.feats.index_select(0, parent[idx]) @ self.weight[o] for o, idx in used])
            out.index_add_(0, torch.cat([idx for _, idx in used]), src)
        return SparseTensor(out, skip.coords, skip.stride, skip.cache)

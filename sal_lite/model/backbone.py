"""Sparse-voxel U-Net backbone (paper §3.4: "Minkowski U-Net backbone", App. A.2).

Encoder: a submanifold stem, then per level a stride-2 down-convolution followed by
residual submanifold blocks. Decoder: per level a transposed stride-2 convolution back
onto the finer voxels, concatenation with the skip features, a fusing submanifold conv and
residual blocks. The output lives on the input voxels (stride 1), the single feature scale
the SAL decoder attends to (App. A.2: "only on a single backbone feature scale").
"""
from __future__ import annotations

import torch
from torch import nn

from .sparse import DownConv3d, SparseTensor, SubMConv3d, UpConv3d


class NormAct(nn.Module):
    """BatchNorm over voxels + ReLU on a SparseTensor's features."""

    def __init__(self, c: int):
        super().__init__()
        self.bn = nn.BatchNorm1d(c)

    def forward(self, x: SparseTensor) -> SparseTensor:
        f = self.bn(x.feats) if len(x.feats) > 1 or not self.training else x.feats
        return x.replace(torch.relu(f))


class ResBlock(nn.Module):
    """Two submanifold 3×3×3 convs with a residual connection (channels unchanged)."""

    def __init__(self, c: int):
        super().__init__()
        self.conv1, self.act1 = SubMConv3d(c, c), NormAct(c)
        self.conv2, self.bn2 = SubMConv3d(c, c), nn.BatchNorm1d(c)

    def forward(self, x: SparseTensor) -> SparseTensor:
        y = self.act1(self.conv1(x))
        f = self.conv2(y).feats
        f = self.bn2(f) if len(f) > 1 or not self.training else f
        return x.replace(torch.relu(f + x.feats))


def _blocks(c: int, n: int) -> nn.Sequential:
    return nn.Sequential(*[ResBlock(c) for _ in range(n)])


class SparseUNet(nn.Module):
    """U-Net over occupied voxels.

    in_channels: per-voxel input features. channels: (c0, c1, ..., cL) — c0 at stride 1,
    c_i at stride 2**i. blocks: residual blocks per level. Output: (V, c0) at stride 1.
    """

    def __init__(self, in_channels: int, channels: tuple[int, ...], blocks: int = 1):
        super().__init__()
        c = list(channels)
        self.stem = nn.Sequential(SubMConv3d(in_channels, c[0]), NormAct(c[0]), _blocks(c[0], blocks))
        self.down = nn.ModuleList(DownConv3d(c[i], c[i + 1]) for i in range(len(c) - 1))
        self.down_act = nn.ModuleList(NormAct(c[i + 1]) for i in range(len(c) - 1))
        self.enc = nn.ModuleList(_blocks(c[i + 1], blocks) for i in range(len(c) - 1))
        self.up = nn.ModuleList(UpConv3d(c[i + 1], c[i]) for i in range(len(c) - 1))
        self.up_act = nn.ModuleList(NormAct(c[i]) for i in range(len(c) - 1))
        self.fuse = nn.ModuleList(SubMConv3d(2 * c[i], c[i]) for i in range(len(c) - 1))
        self.fuse_act = nn.ModuleList(NormAct(c[i]) for i in range(len(c) - 1))
        self.dec = nn.ModuleList(_blocks(c[i], blocks) for i in range(len(c) - 1))
        self.out_channels = c[0]

    def forward(self, x: SparseTensor) -> SparseTensor:
        x = self.stem(x)
        skips = []
        for down, act, enc in zip(self.down, self.down_act, self.enc):
            skips.append(x)
            x = enc(act(down(x)))
        for i in reversed(range(len(skips))):
            skip = skips[i]
            x = self.up_act[i](self.up[i](x, skip))                      # back to skip's voxels
            x = x.replace(torch.cat([x.feats, skip.feats], 1))            # (V_i, 2 c_i)
            x = self.dec[i](self.fuse_act[i](self.fuse[i](x)))
        return x

"""The full SAL zero-shot model: voxelise -> sparse U-Net -> query decoder (paper §3.4, Fig. A.1).

Input: a list of scans, each (N, 4) float32 lidar-frame points (x, y, z metres, remission).
Output per scan: the decoder's per-layer predictions on voxels, the point -> voxel index
(point predictions are their voxel's), and — in training mode — the auxiliary per-voxel
token head after the backbone (App. A.2: "only added for training and discarded during
inference").
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from .backbone import SparseUNet
from .decoder import QueryDecoder, mlp
from .namer import SegmentNamer
from .presets import ModelConfig
from .sparse import SparseTensor, voxel_mean, voxelize

IN_CHANNELS = 7   # per voxel: mean offset in voxel (3, voxel units), mean xyz / coord_scale (3), remission (1)


class FourierFeatures(nn.Module):
    """xyz / coord_scale (V, 3) -> (V, 6F) sin / cos at F geometric wavelengths per axis, from
    2·coord_scale down to ``pos_min_wavelength`` metres (Tancik et al. 2020, arXiv:2006.10739):
    the mask head's dot product can then select a bounded region of space, not only a half-space."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        lo = cfg.pos_min_wavelength / cfg.coord_scale                         # shortest wavelength, scaled units
        wl = torch.logspace(0, 1, cfg.pos_freqs, base=lo / 2.0) * 2.0         # 2 ... lo (geometric)
        self.register_buffer("omega", 2 * torch.pi / wl, persistent=False)
        self.dim = 6 * cfg.pos_freqs

    def forward(self, xyz: torch.Tensor) -> torch.Tensor:
        a = (xyz[:, :, None] * self.omega).flatten(1)                        # (V, 3F)
        return torch.cat([a.sin(), a.cos()], 1)


class SALModel(nn.Module):
    """Sparse-voxel U-Net + Transformer decoder + objectness / mask / token heads.

    cfg: :class:`ModelConfig`. token_dim: size of the CLIP tokens of the training labels
    (0 = no token head, e.g. GT training without tokens).
    """

    def __init__(self, cfg: ModelConfig, token_dim: int):
        super().__init__()
        self.cfg, self.token_dim = cfg, int(token_dim)
        self.backbone = SparseUNet(IN_CHANNELS, tuple(cfg.channels), cfg.blocks)
        c0, d = self.backbone.out_channels, cfg.d_model
        self.mem_proj = nn.Linear(c0, d)
        self.mask_proj = nn.Linear(c0, d)
        self.fourier = FourierFeatures(cfg) if cfg.pos_freqs > 0 else None
        din = self.fourier.dim if self.fourier is not None else 3
        self.pos = mlp(din, d, d, 2)               # positional encoding of voxel centres (keys)
        self.mask_pos = mlp(din, d, d, 2)          # ... added to the mask features: separates look-alike instances
        self.decoder = QueryDecoder(d, cfg.heads, cfg.num_queries, cfg.num_layers, cfg.ffn_dim, self.token_dim,
                                    cfg.final_token_head)
        self.aux_token = mlp(c0, c0, self.token_dim, 2) if self.token_dim > 0 else None
        # ours: names the predicted segments from their points (fitted after training, model.namer)
        self.namer = (SegmentNamer(self.token_dim, set_points=cfg.segment_namer)
                      if cfg.segment_namer > 0 and self.token_dim > 0 else None)

    def voxel_input(self, points: list[torch.Tensor]):
        """Voxelise a batch. Returns SparseTensor (V_total, 7), per-scan point2voxel (into the
        batch's voxels), and per-scan voxel index ranges."""
        xyz = torch.cat([p[:, :3] for p in points])
        batch = torch.cat([torch.full((len(p),), i, dtype=torch.int64, device=xyz.device) for i, p in enumerate(points)])
        coords, p2v = voxelize(xyz, self.cfg.voxel_size, batch)
        centre = (coords[:, 1:].to(xyz.dtype) + 0.5)                         # voxel units
        rem = torch.cat([p[:, 3:4] for p in points])
        per_point = torch.cat([xyz / self.cfg.voxel_size, xyz / self.cfg.coord_scale, rem], 1)
        feats = voxel_mean(per_point, p2v, len(coords))                      # (V, 7)
        feats[:, :3] -= centre
        counts = torch.bincount(coords[:, 0], minlength=len(points))
        starts = torch.cat([counts.new_zeros(1), counts.cumsum(0)])
        p2v_list = list(torch.split(p2v, [len(p) for p in points]))
        return SparseTensor(feats, coords), p2v_list, starts

    def forward(self, points: list[torch.Tensor], final_only: bool = False) -> list[dict]:
        """points: list of (N_i, 4) float32. Returns per scan dict with ``preds`` (L+1 dicts of
        obj (Q,), masks (Q, V_i), tokens (Q, D); with ``final_only``, inference, only the last
        layer's), ``point2voxel`` (N_i,) and ``aux_tokens`` (V_i, D) in training mode (else None)."""
        x, p2v, starts = self.voxel_input(points)
        f = self.backbone(x).feats                                           # (V_total, c0)
        centres = (x.coords[:, 1:].to(f.dtype) + 0.5) * self.cfg.voxel_size / self.cfg.coord_scale
        enc = self.fourier(centres) if self.fourier is not None else centres
        mem, mpos = self.mem_proj(f), self.pos(enc)
        mfeat = self.mask_proj(f) + self.mask_pos(enc)                       # (V_total, d)
        outs = []
        for i in range(len(points)):
            a, b = int(starts[i]), int(starts[i + 1])
            aux = None
            if self.training and self.aux_token is not None:
                aux = F.normalize(self.aux_token(f[a:b]), dim=-1)
            outs.append({"preds": self.decoder(mem[a:b], mpos[a:b], mfeat[a:b], final_only),
                         "point2voxel": p2v[i] - a, "aux_tokens": aux})
        return outs


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())

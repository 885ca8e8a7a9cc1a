"""Transformer decoder and task heads of the SAL model (paper §3.4, App. A.2).

Q learned object queries attend to the voxel features of one backbone scale (voxel space,
not point space — App. A.2). Each of the L layers is masked cross-attention (Mask2Former /
MaskPLS: a query only attends to voxels its previous mask predicts as foreground) ->
self-attention -> FFN. After the initial queries and after every layer the heads predict:

* objectness: 1 logit per query (class-agnostic, BCE);
* mask: dot product of a query embedding with the per-voxel mask features, (Q, V) logits;
* CLIP token: 3-layer MLP, L2-normalised, dimension of the token encoder in use.

The list of per-layer predictions feeds the auxiliary (deep-supervision) losses.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


def mlp(din: int, dhid: int, dout: int, layers: int = 3) -> nn.Sequential:
    """``layers`` Linear layers with ReLU between them."""
    dims = [din] + [dhid] * (layers - 1) + [dout]
    mods: list[nn.Module] = []
    for i in range(layers):
        mods.append(nn.Linear(dims[i], dims[i + 1]))
        if i < layers - 1:
            mods.append(nn.ReLU())
    return nn.Sequential(*mods)


class DecoderLayer(nn.Module):
    """Masked cross-attention -> self-attention -> FFN, post-norm, residuals."""

    def __init__(self, d: int, heads: int, ffn: int):
        super().__init__()
        self.cross = nn.MultiheadAttention(d, heads, batch_first=True)
        self.self_attn = nn.MultiheadAttention(d, heads, batch_first=True)
        self.ffn = nn.Sequential(nn.Linear(d, ffn), nn.ReLU(), nn.Linear(ffn, d))
        self.n1, self.n2, self.n3 = nn.LayerNorm(d), nn.LayerNorm(d), nn.LayerNorm(d)

    def forward(self, q, qpos, mem, mpos, attn_mask):
        """q, qpos: (1, Q, d); mem, mpos: (1, V, d); attn_mask: (Q, V) bool, True = blocked."""
        a = self.cross(q + qpos, mem + mpos, mem, attn_mask=attn_mask, need_weights=False)[0]
        q = self.n1(q + a)
        s = self.self_attn(q + qpos, q + qpos, q, need_weights=False)[0]
        q = self.n2(q + s)
        return self.n3(q + self.ffn(q))


class Heads(nn.Module):
    """Objectness, mask and token heads on decoder queries."""

    def __init__(self, d: int, token_dim: int):
        super().__init__()
        self.norm = nn.LayerNorm(d)
        self.obj = nn.Linear(d, 1)
        self.mask_embed = mlp(d, d, d, 3)
        self.token = mlp(d, d, token_dim, 3) if token_dim > 0 else None
        self.token_dim = token_dim

    def forward(self, q: torch.Tensor, mask_feats: torch.Tensor) -> dict:
        """q: (Q, d); mask_feats: (V, d). Returns obj (Q,), masks (Q, V), tokens (Q, D) and
        embed (Q, d), the normalised query the heads read (the linear probe's features)."""
        q = self.norm(q)
        masks = self.mask_embed(q) @ mask_feats.T                           # (Q, V)
        if self.token is None:
            tokens = q.new_zeros(len(q), 0)
        else:
            tokens = F.normalize(self.token(q), dim=-1)                     # (Q, D)
        return {"obj": self.obj(q)[:, 0], "masks": masks, "tokens": tokens, "embed": q}


def attention_mask(mask_logits: torch.Tensor) -> torch.Tensor:
    """(Q, V) logits -> (Q, V) bool, True where sigmoid < 0.5 (blocked); a query whose
    whole row would be blocked attends everywhere (Mask2Former)."""
    blocked = mask_logits.detach() < 0.0
    blocked[blocked.all(1)] = False
    return blocked


class QueryDecoder(nn.Module):
    """Q queries, L layers, heads after the initial queries and after each layer."""

    def __init__(self, d: int, heads: int, num_queries: int, num_layers: int, ffn: int, token_dim: int):
        super().__init__()
        self.query = nn.Embedding(num_queries, d)
        self.query_pos = nn.Embedding(num_queries, d)
        self.layers = nn.ModuleList(DecoderLayer(d, heads, ffn) for _ in range(num_layers))
        self.heads = Heads(d, token_dim)

    def forward(self, mem: torch.Tensor, mpos: torch.Tensor, mask_feats: torch.Tensor) -> list[dict]:
        """mem, mpos, mask_feats: (V, d) voxel features of one scan. Returns L+1 prediction dicts."""
        q = self.query.weight[None]                                          # (1, Q, d)
        qpos = self.query_pos.weight[None]
        preds = [self.heads(q[0], mask_feats)]
        for layer in self.layers:
            blocked = attention_mask(preds[-1]["masks"])       # (Q, V)
            q = layer(q, qpos, mem[None], mpos[None], blocked)
            preds.append(self.heads(q[0], mask_feats))
        return preds

"""Transformer decoder and task heads of the SAL model (paper §3.4, App. A.2).

Q learned object queries attend to the voxel features of one backbone scale (voxel space,
not point space — App. A.2). Each of the L layers is masked cross-attention (Mask2Former /
MaskPLS: a query only attends to voxels its previous mask predicts as foreground) ->
self-attention -> FFN. After the initial queries and after every layer the heads predict:

* objectness: 1 logit per query (class-agnostic, BCE);
* mask: dot product of a query embedding with the per-voxel mask features, (Q, V) logits;
* CLIP token: 3-layer MLP, L2-normalised, dimension of the token encoder in use.

The list of per-layer predictions feeds the auxiliary (deep-supervision) losses.

Training and inference compute masked attention at the cost of what it reads: a query whose mask
is one object attends to ≈ 1 % of the voxels, so such rows are computed over their open (query,
key) pairs only (:func:`sparse_cross_attention` and :func:`split_cross_attention`, both through
:func:`pairs_attention`); the mask losses take their logits at the sampled points only and
inference the last masks of the queries it keeps only (:func:`mask_logits`). ``bench model``
measures both against the dense computation.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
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

    def forward(self, q, qpos, mem, mpos, attn_mask, key=None):
        """q, qpos: (1, Q, d); mem, mpos: (1, V, d); attn_mask: (Q, V) float, -inf = blocked
        (:func:`attention_mask`, through ``nn.MultiheadAttention``), (Q, V) bool, True = blocked
        (:func:`attention_blocked`, training: :func:`sparse_cross_attention`), or an
        :class:`AttentionSplit` (inference, :func:`attention_split`, where ``key`` is
        ``mem + mpos`` computed once for every layer)."""
        if isinstance(attn_mask, AttentionSplit):
            a = split_cross_attention(self.cross, q + qpos, mem + mpos if key is None else key, mem, attn_mask)
        elif attn_mask.dtype == torch.bool:
            a = sparse_cross_attention(self.cross, q + qpos, mem + mpos if key is None else key, mem, attn_mask)
        else:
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

    def mask_embedding(self, q: torch.Tensor) -> torch.Tensor:
        """(Q, d) queries -> (Q, d) mask embeddings: ``masks = mask_embedding(q) @ mask_feats.T``."""
        return self.mask_embed(self.norm(q))

    def forward(self, q: torch.Tensor, mask_feats: torch.Tensor, lazy: bool = False) -> dict:
        """q: (Q, d); mask_feats: (V, d). Returns obj (Q,), masks (Q, V), tokens (Q, D) and
        embed (Q, d), the normalised query the heads read (the linear probe's features).
        ``lazy`` (training; the last layer of ``final_only`` inference): instead of ``masks``,
        ``mask_embed`` (Q, d) and ``mask_feats`` (V, d), whose product the loss takes at its sampled
        points only and inference for the queries it keeps only (:func:`mask_logits`)."""
        q = self.norm(q)
        if lazy:
            masks = {"mask_embed": self.mask_embed(q), "mask_feats": mask_feats}
        else:
            masks = {"masks": self.mask_embed(q) @ mask_feats.T}            # (Q, V)
        if self.token is None:
            tokens = q.new_zeros(len(q), 0)
        else:
            tokens = F.normalize(self.token(q), dim=-1)                     # (Q, D)
        return {"obj": self.obj(q)[:, 0], **masks, "tokens": tokens, "embed": q}


def mask_logits(pred: dict, cols: torch.Tensor | None = None) -> torch.Tensor:
    """(Q, V) mask logits of one prediction, or (Q, len(cols)) at the voxels ``cols`` only; for a
    lazy prediction (training; ``final_only`` inference) computed as ``mask_embed @ mask_feats[cols].T``,
    so the training loss neither stores nor back-propagates the full (Q, V) product (the attention
    masks need it without gradient only)."""
    if "masks" in pred:
        return pred["masks"] if cols is None else pred["masks"][:, cols]
    f = pred["mask_feats"] if cols is None else pred["mask_feats"][cols]
    return pred["mask_embed"] @ f.T


def attention_blocked(mask_logits: torch.Tensor) -> torch.Tensor:
    """(Q, V) logits -> (Q, V) bool, True = blocked: where sigmoid < 0.5, except that a query whose
    whole row would be blocked attends everywhere (Mask2Former)."""
    logits = mask_logits.detach()
    blocked = logits < 0.0
    blocked &= ~(logits.amax(1) < 0.0)[:, None]                           # all-blocked rows open
    return blocked


def attention_mask(mask_logits: torch.Tensor) -> torch.Tensor:
    """(Q, V) logits -> (Q, V) float additive attention mask of :func:`attention_blocked`: -inf
    where blocked, 0 elsewhere. The float form is what ``nn.MultiheadAttention`` turns a bool
    mask into; built here in one pass."""
    return torch.zeros_like(mask_logits).masked_fill_(attention_blocked(mask_logits), float("-inf"))


_OPEN, _BLOCKED = torch.tensor(0.0), torch.tensor(float("-inf"))


class AttentionSplit(NamedTuple):
    """:func:`attention_mask` of one layer in the form inference computes with (:func:`attention_split`).

    ``open`` (R_o,): queries whose whole row would be blocked (they attend everywhere; no row stored).
    ``sparse`` (R_s,): queries with at most ``SPARSE_SHARE`` of the keys open, given as their open
    (query, key) pairs ``pair_row`` (positions into ``sparse``) and ``pair_key``, voxel-major (each
    row's keys in increasing order, the order a row-major listing gives them).
    ``dense`` (R_d,): the other queries, with ``bias`` (R_d, V) their rows of the float mask."""
    open: torch.Tensor
    sparse: torch.Tensor
    pair_row: torch.Tensor
    pair_key: torch.Tensor
    dense: torch.Tensor
    bias: torch.Tensor


@torch.no_grad()                                                          # a mask: never differentiated
def attention_split(embed: torch.Tensor, mask_feats: torch.Tensor, chunk: int = 4096,
                    sparse_share: float | None = None) -> AttentionSplit:
    """:func:`attention_mask` of the logits ``embed @ mask_feats.T`` (Q, V), split for inference
    (:class:`AttentionSplit`): rows all blocked (attend everywhere), rows open on at most
    ``sparse_share`` · V keys (default :data:`SPARSE_SHARE`; as pairs) and the others (as float mask
    rows; on a trained model's scans there are few or none). The logits are computed
    ``chunk`` voxels at a time, voxel-major (``mask_feats[a:b] @ embed.T``: measured 1.8× faster than
    query-major chunks on two threads) into one reused buffer, and only which of them are open is kept
    ((V, Q) bool); on CPU the open entries are found with numpy's ``flatnonzero`` (measured ~10× faster
    than ``torch.nonzero`` on such a mask). A key is open where the logit is not < 0 (NaN is open), as
    in :func:`attention_blocked`; every row equals ``attention_mask(embed @ mask_feats.T)`` (the tests)."""
    Q, V = len(embed), len(mask_feats)
    dev = embed.device
    lim = int((SPARSE_SHARE if sparse_share is None else sparse_share) * V)
    et = embed.T
    logits = embed.new_empty(min(chunk, V), Q)
    cpu = dev.type == "cpu"
    is_open = np.empty((V, Q), bool) if cpu else torch.empty(V, Q, dtype=torch.bool, device=dev)
    n_open = torch.zeros(Q, dtype=torch.int64, device=dev)
    keys, rows = [], []
    for a in range(0, V, chunk):
        op = is_open[a:a + chunk]
        lg = torch.mm(mask_feats[a:a + chunk], et, out=logits[:len(op)])
        if cpu:
            np.logical_not(np.less(lg.numpy(), 0.0, out=op), out=op)
            k, r = (torch.from_numpy(x) for x in np.divmod(np.flatnonzero(op), Q))   # (voxel, query), voxel-major
        else:
            torch.logical_not(torch.lt(lg, 0.0), out=op)
            k, r = torch.nonzero(op, as_tuple=True)
        alive = n_open[r] <= lim                      # drop the pairs of rows already known dense (bounded memory)
        keys.append(k[alive] + a)
        rows.append(r[alive])
        n_open += torch.bincount(r, minlength=Q)
    key, row = torch.cat(keys), torch.cat(rows)
    dense = n_open > lim
    sparse = (n_open > 0) & ~dense
    pick = sparse[row]                                                    # pairs of the sparse rows, voxel-major:
    pair_row = (torch.cumsum(sparse, 0) - 1)[row[pick]]                   # each row's keys in increasing order
    dense_i = torch.nonzero(dense).flatten()
    bias = embed.new_empty(len(dense_i), V)
    if len(dense_i):
        cols = torch.from_numpy(is_open[:, dense_i.numpy()]) if cpu else is_open[:, dense_i]
        torch.where(cols.T, _OPEN.to(embed), _BLOCKED.to(embed), out=bias)
    return AttentionSplit(torch.nonzero(n_open == 0).flatten(), torch.nonzero(sparse).flatten(), pair_row,
                          key[pick], dense_i, bias)


def split_cross_attention(mha: nn.MultiheadAttention, query: torch.Tensor, key: torch.Tensor,
                          value: torch.Tensor, split: AttentionSplit) -> torch.Tensor:
    """``mha(query, key, value, attn_mask=M, need_weights=False)[0]`` for one scan (batch 1,
    ``batch_first``, key ≠ value, no dropout) with M in the split form of :func:`attention_split`:
    the ``open`` queries attend without a mask, the ``dense`` ones with their ``bias`` rows (the same
    projections, head layout and ``scaled_dot_product_attention`` calls as
    ``F.multi_head_attention_forward``), the ``sparse`` ones over their open pairs only
    (:func:`pairs_attention`: a query whose mask is one object reads ≈ 1 % of the keys). Equal to the
    full masked attention to float rounding (the tests: 1e-6)."""
    E, H = mha.embed_dim, mha.num_heads
    hd = E // H
    w_q, w_k, w_v = mha.in_proj_weight.chunk(3)
    b_q, b_k, b_v = mha.in_proj_bias.chunk(3)
    q = F.linear(query[0], w_q, b_q)                                         # (Q, E)
    k = F.linear(key[0], w_k, b_k)                                           # (V, E)
    v = F.linear(value[0], w_v, b_v)
    Q, S = q.shape[0], k.shape[0]
    out = q.new_empty(Q, E)
    if len(split.open) or len(split.dense):
        kh = k.view(S, H, hd).transpose(0, 1)[None].contiguous()             # (1, H, S, hd); contiguous: faster
        vh = v.view(S, H, hd).transpose(0, 1)[None].contiguous()
        for rows, bias in ((split.open, None), (split.dense, split.bias)):
            if len(rows):
                qh = q.index_select(0, rows).view(len(rows), H, hd).transpose(0, 1)[None]
                o = F.scaled_dot_product_attention(qh, kh, vh, None if bias is None else bias[None, None])
                out[rows] = o[0].transpose(0, 1).reshape(len(rows), E)
    if len(split.sparse):
        out[split.sparse] = pairs_attention(q.index_select(0, split.sparse), k, v, split.pair_row,
                                            split.pair_key, H)
    a = F.linear(out, mha.out_proj.weight, mha.out_proj.bias)
    return a[None]                                                           # (1, Q, E)


def pair_attention(q: torch.Tensor, k: torch.Tensor, v: torch.Tensor, allowed: torch.Tensor, heads: int
                   ) -> torch.Tensor:
    """Multi-head softmax attention over the allowed (query, key) pairs only: q (R, E), k and v
    (V, E) projected, ``allowed`` (R, V) bool with ≥ 1 True per row. Returns (R, E), the heads'
    outputs side by side (as ``scaled_dot_product_attention`` with the additive mask of
    ``allowed``, to float rounding). Cost and memory grow with the number of allowed pairs."""
    r, j = torch.nonzero(allowed, as_tuple=True)                             # allowed pairs
    return pairs_attention(q, k, v, r, j, heads)


def pairs_attention(q: torch.Tensor, k: torch.Tensor, v: torch.Tensor, r: torch.Tensor, j: torch.Tensor,
                    heads: int) -> torch.Tensor:
    """:func:`pair_attention` given the pairs: query ``r`` (n,) reads key ``j`` (n,), every row of q
    in ``r`` at least once."""
    R, E = q.shape
    hd, n = E // heads, len(r)
    score = (q.index_select(0, r).view(n, heads, hd) * k.index_select(0, j).view(n, heads, hd)).sum(-1)
    score = score * hd ** -0.5                                               # (n, H)
    top = torch.full((R, heads), float("-inf"), dtype=q.dtype, device=q.device)
    top = top.scatter_reduce(0, r[:, None].expand(-1, heads), score.detach(), "amax")
    e = torch.exp(score - top.index_select(0, r))                            # stable softmax numerators
    w = e / e.new_zeros(R, heads).index_add(0, r, e).index_select(0, r)
    wv = (w[..., None] * v.index_select(0, j).view(n, heads, hd)).view(n, E)
    return q.new_zeros(R, E).index_add(0, r, wv)


#: rows of a masked cross-attention with at most this share of the keys open are computed pair by pair
SPARSE_SHARE = 1 / 16


def sparse_cross_attention(mha: nn.MultiheadAttention, query: torch.Tensor, key: torch.Tensor,
                           value: torch.Tensor, blocked: torch.Tensor, sparse_share: float | None = None
                           ) -> torch.Tensor:
    """``mha(query, key, value, attn_mask=blocked, need_weights=False)[0]`` for one scan (batch 1,
    ``batch_first``, no dropout) with ``blocked`` (Q, V) bool, True = blocked, no row all blocked
    (:func:`attention_mask`'s rule), computed for training with gradients and at lower cost.

    Mask2Former's masked attention leaves a query whose mask is an object only that object's
    voxels: on the classroom model's training clouds ≈ 1 % of the keys for the 150–200 such
    queries (the others have an empty mask and attend everywhere). Rows with at most
    ``sparse_share`` · V open keys are computed over their open (query, key) pairs only — scores,
    a per-row softmax (``scatter_reduce`` max, ``index_add`` sums) and the weighted values — and
    the other rows densely (``scaled_dot_product_attention``, with the mask only where a row
    has blocked keys). The same function as the dense masked softmax; values agree to float
    rounding (the tests: 1e-5), not to the bit."""
    E, H = mha.embed_dim, mha.num_heads
    hd = E // H
    sparse_share = SPARSE_SHARE if sparse_share is None else sparse_share
    w_q, w_k, w_v = mha.in_proj_weight.chunk(3)
    b_q, b_k, b_v = mha.in_proj_bias.chunk(3)
    q = F.linear(query[0], w_q, b_q)                                         # (Q, E)
    k = F.linear(key[0], w_k, b_k)                                           # (V, E)
    v = F.linear(value[0], w_v, b_v)
    Q, V = blocked.shape
    n_open = V - blocked.sum(1)                                              # (Q,) open keys per row
    sparse = n_open <= int(sparse_share * V)                                # 0: every row dense
    rows_s = torch.nonzero(sparse).flatten()
    rows_full = torch.nonzero(~sparse & (n_open == V)).flatten()             # nothing blocked
    rows_mask = torch.nonzero(~sparse & (n_open < V)).flatten()
    parts, order = [], []
    kh = k.view(V, H, hd).transpose(0, 1)[None]                              # (1, H, V, hd)
    vh = v.view(V, H, hd).transpose(0, 1)[None]
    for rows, has_mask in ((rows_full, False), (rows_mask, True)):
        if len(rows):
            qh = q[rows].view(len(rows), H, hd).transpose(0, 1)[None]      # (1, H, R, hd)
            m = q.new_zeros(len(rows), V).masked_fill_(blocked[rows], float("-inf"))[None, None] if has_mask else None
            o = F.scaled_dot_product_attention(qh, kh, vh, m)                # (1, H, R, hd)
            parts.append(o[0].transpose(0, 1).reshape(len(rows), E))
            order.append(rows)
    if len(rows_s):
        parts.append(pair_attention(q[rows_s], k, v, ~blocked[rows_s], H))
        order.append(rows_s)
    out = torch.cat(parts)[torch.argsort(torch.cat(order))]                  # back to query order
    a = F.linear(out, mha.out_proj.weight, mha.out_proj.bias)
    return a[None]                                                           # (1, Q, E)


class QueryDecoder(nn.Module):
    """Q queries, L layers, heads after the initial queries and after each layer."""

    def __init__(self, d: int, heads: int, num_queries: int, num_layers: int, ffn: int, token_dim: int,
                 final_token_head: bool = False):
        super().__init__()
        self.query = nn.Embedding(num_queries, d)
        self.query_pos = nn.Embedding(num_queries, d)
        self.layers = nn.ModuleList(DecoderLayer(d, heads, ffn) for _ in range(num_layers))
        self.heads = Heads(d, token_dim)
        # ours: the last layer's token from a head of its own (ModelConfig.final_token_head); the shared
        # head, deep-supervised on the scan-independent initial queries too, leans every token to their mean
        self.final_token = mlp(d, d, token_dim, 3) if final_token_head and token_dim > 0 else None

    def _last(self, pred: dict) -> dict:
        """The last layer's prediction with its token from :attr:`final_token` (if there is one)."""
        if self.final_token is not None:
            pred["tokens"] = F.normalize(self.final_token(pred["embed"]), dim=-1)
        return pred

    def forward(self, mem: torch.Tensor, mpos: torch.Tensor, mask_feats: torch.Tensor,
                final_only: bool = False) -> list[dict]:
        """mem, mpos, mask_feats: (V, d) voxel features of one scan. Returns L+1 prediction dicts;
        ``final_only`` (inference): only the last, in lazy form (``mask_embed`` / ``mask_feats``: the
        caller takes :func:`mask_logits` of the queries it keeps), the earlier layers' masks computed as
        attention masks only (:func:`attention_split`; the same last prediction to float rounding, faster)."""
        q = self.query.weight[None]                                          # (1, Q, d)
        qpos = self.query_pos.weight[None]
        lazy = self.training and not final_only                              # training: masks at sampled points
        preds = [] if final_only else [self.heads(q[0], mask_feats, lazy=lazy)]
        key = (mem + mpos)[None] if final_only else None                     # the same keys in every layer
        for layer in self.layers:
            if final_only:
                blocked = attention_split(self.heads.mask_embedding(q[0]), mask_feats)
            elif lazy:
                with torch.no_grad():                                        # (Q, V) bool: sparse attention
                    blocked = attention_blocked(mask_logits(preds[-1]))
            else:                                                            # eval, every layer's prediction
                blocked = attention_mask(preds[-1]["masks"])                 # (Q, V)
            q = layer(q, qpos, mem[None], mpos[None], blocked, key)
            if not final_only:
                preds.append(self.heads(q[0], mask_feats, lazy=lazy))
        if final_only:
            return [self._last(self.heads(q[0], mask_feats, lazy=True))]      # masks: for kept queries
        preds[-1] = self._last(preds[-1])
        return preds

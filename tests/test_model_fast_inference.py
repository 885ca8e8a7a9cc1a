"""The shortcuts of the SAL model give the slow, readable computation's result: the half-searched
kernel map and the vectorised query flattening to the bit, the decoder's ``final_only`` path
(chunked split attention masks, one-object rows over their open pairs, masks of the kept queries
only) and training's sparse attention rows to float rounding, with the same segments (``bench
model`` measures the speed and checks the segments on every scan it times)."""
from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch
from torch import nn

from sal_lite.model.decoder import attention_mask, attention_split, mask_logits, split_cross_attention
from sal_lite.model.infer import flatten_queries, predict_points
from sal_lite.model.network import SALModel
from sal_lite.model.presets import InferConfig, get_preset
from sal_lite.model.sparse import OFFSETS_3, submanifold_map

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _brute_force_map(coords: torch.Tensor) -> dict[int, set[tuple[int, int]]]:
    where = {tuple(c): i for i, c in enumerate(coords.tolist())}
    out: dict[int, set[tuple[int, int]]] = {}
    for k, d in enumerate(OFFSETS_3.tolist()):
        if k == 13:
            continue
        for o, (b, x, y, z) in enumerate(coords.tolist()):
            i = where.get((b, x + d[0], y + d[1], z + d[2]))
            if i is not None:
                out.setdefault(k, set()).add((i, o))
    return out


@pytest.mark.parametrize("shuffle", [False, True])
def test_kernel_map_matches_brute_force(shuffle):
    g = torch.Generator().manual_seed(3)
    xyz = torch.nonzero(torch.rand(2, 7, 6, 5, generator=g) < 0.35)          # (b, x, y, z), two scans
    coords = xyz - torch.tensor([0, 3, 3, 2])                                 # negative coordinates too
    coords[:, 0] = xyz[:, 0]
    if shuffle:
        coords = coords[torch.randperm(len(coords), generator=g)]
    maps = submanifold_map(coords)
    assert [k for k, _, _ in maps] == sorted(k for k, _, _ in maps)          # the order the conv accumulates in
    got = {k: set(zip(i.tolist(), o.tolist())) for k, i, o in maps}
    assert got == _brute_force_map(coords)
    if not shuffle:                                                           # sorted input: outputs increasing
        assert all(bool((o[1:] > o[:-1]).all()) for _, _, o in maps)


def _masks_with_blocked_rows(Q: int, V: int, seed: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    logits = torch.randn(Q, V, generator=g) - 0.5
    logits[::3] = -logits[::3].abs() - 0.1                                    # every third row all blocked
    return logits


def test_split_cross_attention_equals_multihead_attention_with_the_full_mask():
    """All three kinds of rows (all blocked, open on a few keys, open on many): the split holds every
    row once, its pairs and bias rows are the full mask's, and the attention equals
    nn.MultiheadAttention with the full mask to float rounding (with no pair rows: to the bit)."""
    torch.manual_seed(0)
    Q, V, d = 19, 157, 16
    mha = nn.MultiheadAttention(d, 4, batch_first=True).eval()
    q, key, value = torch.randn(1, Q, d), torch.randn(1, V, d), torch.randn(1, V, d)
    feats = torch.randn(V, d)
    feats[:, 0] = 1.0                                                         # a bias channel
    feats[:3, 1] = 100.0
    embed = torch.randn(Q, d)
    embed[::4] = 0.0
    embed[::4, 0] = -1.0                                                      # rows 0, 4, 8, ...: all logits < 0
    embed[1::4] = 0.0
    embed[1::4, 0], embed[1::4, 1] = -50.0, 1.0                               # rows 1, 5, ...: keys 0-2 open
    logits = embed @ feats.T
    full = attention_mask(logits)
    with torch.no_grad():
        ref = mha(q, key, value, attn_mask=full, need_weights=False)[0]
        for chunk, share in itertools.product((1, 5, 64), (0.0, 0.1, 1.0)):
            sp = attention_split(embed, feats, chunk=chunk, sparse_share=share)
            rows = torch.cat([sp.open, sp.sparse, sp.dense])
            assert torch.equal(torch.sort(rows)[0], torch.arange(Q)) and len(sp.open) == 5
            assert bool((full[sp.open] == 0).all()) and torch.equal(sp.bias, full[sp.dense])
            opened = torch.zeros(len(sp.sparse), V, dtype=torch.bool)
            opened[sp.pair_row, sp.pair_key] = True
            assert len(sp.pair_row) == int(opened.sum()) and torch.equal(opened, full[sp.sparse] == 0)
            assert (len(sp.sparse) > 0) == (share > 0) and (len(sp.dense) > 0) == (share < 1)
            got = split_cross_attention(mha, q, key, value, sp)
            assert torch.allclose(got, ref, atol=1e-6), (chunk, share)
            if share == 0:
                assert torch.equal(got, ref)


def test_split_opens_nan_and_zero_logits_like_attention_mask():
    g = torch.Generator().manual_seed(1)
    embed = -torch.rand(12, 8, generator=g) - 0.1                              # logits < 0 with positive feats
    feats = torch.rand(40, 8, generator=g) + 0.1
    embed[0] = 0.0                                                            # row 0: every logit 0: all open
    feats[3] = float("nan")                                                   # key 3: NaN in every row: open
    full = attention_mask(embed @ feats.T)
    sp = attention_split(embed, feats, sparse_share=0.1, chunk=7)
    assert len(sp.open) == 0 and sp.dense.tolist() == [0] and torch.equal(sp.bias, full[:1])
    assert sp.sparse.tolist() == list(range(1, 12)) and sp.pair_key.tolist() == [3] * 11
    assert sp.pair_row.tolist() == list(range(11)) and bool((full[1:, 3] == 0).all())


def test_attention_mask_opens_all_blocked_rows_like_the_bool_form():
    logits = _masks_with_blocked_rows(12, 40, 1)
    logits[1, 3] = float("nan")                                               # NaN: not blocked, row not opened
    blocked = logits < 0.0
    blocked[blocked.all(1)] = False
    ref = torch.zeros_like(logits).masked_fill_(blocked, float("-inf"))
    assert torch.equal(attention_mask(logits), ref)
    assert bool((attention_mask(logits)[::3] == 0).all())


def _same_last_prediction(last: dict, full: dict) -> None:
    """The final_only (lazy) prediction equals the plain forward's last one to float rounding."""
    assert set(last) == {"obj", "mask_embed", "mask_feats", "tokens", "embed"} and "masks" in full
    for k in ("obj", "tokens", "embed"):
        assert torch.allclose(last[k], full[k], atol=1e-5), k
    assert torch.allclose(mask_logits(last), full["masks"], atol=1e-4)


def test_final_only_prediction_equals_the_full_decoder():
    torch.manual_seed(0)
    model = SALModel(get_preset("classroom").model, 8).eval()
    g = np.random.default_rng(0)
    pts = np.concatenate([g.uniform(-20, 20, (3000, 3)), g.uniform(0, 1, (3000, 1))], 1).astype(np.float32)
    with torch.no_grad():
        full = model([torch.from_numpy(pts)])[0]["preds"]
        last = model([torch.from_numpy(pts)], final_only=True)[0]["preds"]
    assert len(full) == get_preset("classroom").model.num_layers + 1 and len(last) == 1
    _same_last_prediction(last[0], full[-1])
    inst, tok = predict_points(model, pts)                                   # the path predict takes
    ids, kept = flatten_queries(full[-1]["obj"], full[-1]["masks"], InferConfig(0.5, 0.0))
    p2v = model.voxel_input([torch.from_numpy(pts)])[1][0]
    assert np.array_equal(inst, ids[p2v].numpy()) and inst.max() == len(tok) > 0
    assert np.allclose(tok, full[-1]["tokens"][kept].numpy(), atol=1e-5)


def _flatten_by_definition(obj, masks, cfg):
    """One query at a time, as the docstring says (the loop flatten_queries replaced)."""
    keep = torch.nonzero(obj.sigmoid() >= cfg.obj_threshold).flatten()
    V = masks.shape[1]
    if len(keep) == 0 or V == 0:
        return torch.zeros(V, dtype=torch.int64), keep[:0]
    prob = masks[keep].sigmoid()
    best = (obj[keep].sigmoid()[:, None] * prob).argmax(0)
    fg = prob.gather(0, best[None])[0] >= 0.5
    ids, kept = torch.zeros(V, dtype=torch.int64), []
    for j in range(len(keep)):
        seg = fg & (best == j)
        area, own = int(seg.sum()), int((prob[j] >= 0.5).sum())
        if area == 0 or (own and area / own < cfg.overlap_threshold):
            continue
        kept.append(int(keep[j]))
        ids[seg] = len(kept)
    return ids, torch.tensor(kept, dtype=torch.int64)


def test_flatten_queries_matches_its_definition():
    g = torch.Generator().manual_seed(0)
    for trial, thr, ov in itertools.product(range(40), (0.0, 0.5, 0.9), (0.0, 0.5, 0.8)):
        Q, V = int(torch.randint(1, 30, (1,), generator=g)), int(torch.randint(0, 120, (1,), generator=g))
        obj = torch.randn(Q, generator=g) * 2
        masks = torch.randn(Q, V, generator=g) * 3 - 1.5
        masks[: Q // 3] = masks[: Q // 3].round()
        if Q > 2:                                                           # exact ties between queries
            obj[2], masks[2] = obj[0], masks[0]
        ids, kept = flatten_queries(obj, masks, InferConfig(thr, ov))
        ref_ids, ref_kept = _flatten_by_definition(obj, masks, InferConfig(thr, ov))
        assert torch.equal(ids, ref_ids) and torch.equal(kept, ref_kept), (trial, thr, ov)


def _object_masks(Q: int, V: int, seed: int) -> torch.Tensor:
    """Logits like a trained decoder's: a third of the rows all blocked (they attend everywhere),
    most of the others open on a few keys only (one object), two rows open on most keys."""
    g = torch.Generator().manual_seed(seed)
    logits = -torch.rand(Q, V, generator=g) - 0.1
    for r in range(Q):
        if r % 3:
            logits[r, torch.randperm(V, generator=g)[: 2 + r % 5]] = 1.0
    logits[1, : V // 2] = logits[2, : V - 3] = 1.0
    return logits


def test_pair_attention_rows_equal_multihead_attention_to_float_rounding():
    """The sparse rows (at most 1/16 of the keys open) are computed over their open pairs only: the
    same attention as the dense masked softmax, forward and gradients, to float rounding (training's
    path); with ``sparse_share=0`` every row is dense."""
    from sal_lite.model.decoder import SPARSE_SHARE, attention_blocked, sparse_cross_attention
    torch.manual_seed(1)
    Q, V, d = 30, 400, 16
    mha = nn.MultiheadAttention(d, 4, batch_first=True)
    logits = _object_masks(Q, V, 2)
    blocked = attention_blocked(logits)
    n_open = (~blocked).sum(1)
    assert int((n_open <= SPARSE_SHARE * V).sum()) >= 15 and int((n_open == V).sum()) == 10   # all three kinds
    q = torch.randn(1, Q, d, requires_grad=True)
    key, value = torch.randn(1, V, d), torch.randn(1, V, d, requires_grad=True)
    ref = mha(q, key, value, attn_mask=attention_mask(logits), need_weights=False)[0]
    got = sparse_cross_attention(mha, q, key, value, blocked)
    assert torch.allclose(got, ref, atol=1e-6) and not torch.equal(got, ref)
    w = torch.randn_like(ref)
    g_ref = torch.autograd.grad((ref * w).sum(), [q, value, mha.in_proj_weight])
    g_got = torch.autograd.grad((got * w).sum(), [q, value, mha.in_proj_weight])
    for a, b in zip(g_ref, g_got):
        assert torch.allclose(a, b, atol=1e-5)
    dense = sparse_cross_attention(mha, q, key, value, blocked, sparse_share=0)
    assert torch.allclose(dense, ref, atol=1e-6)


def test_shipped_model_final_only_equals_its_plain_forward():
    """On the shipped checkpoint (object masks: most masked rows open on a few voxels, computed
    pair by pair) the inference path and the plain forward of every layer give the same segments,
    the rest to float rounding."""
    from sal_lite.data import read_bin
    from sal_lite.data.samples import checkpoint, kitti_sequence
    from sal_lite.model.infer import load_model
    model, _ = load_model(checkpoint("pseudo"))
    pts = read_bin(kitti_sequence() / "velodyne" / "000013.bin")
    with torch.no_grad():
        full = model([torch.from_numpy(pts)])[0]["preds"][-1]
        last = model([torch.from_numpy(pts)], final_only=True)[0]["preds"][0]
    _same_last_prediction(last, full)
    inst, tok = predict_points(model, pts)
    inst_plain, tok_plain = predict_points(model, pts, final_only=False)
    assert np.array_equal(inst, inst_plain) and inst.max() == len(tok) > 5
    assert np.abs(tok - tok_plain).max() < 1e-6

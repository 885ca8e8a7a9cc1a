"""SAL training loss (paper Eq. model_loss_full, App. A.2, Table A.1).

L_SAL = 2·L_obj + 5·L_mask + 5·L_dice + 5·L_token + 2·L_token_aux, applied to the final
and every intermediate decoder prediction (deep supervision) after Hungarian matching:

* L_obj: BCE of every query's objectness (1 for matched queries, 0 otherwise);
* L_mask, L_dice: mask BCE and Dice of matched queries on sampled points (as MaskPLS);
* L_token: cosine distance ``1 - cos(f̂_i, f_i)`` of matched queries' tokens;
* L_token_aux: cosine distance of the per-voxel auxiliary token head at sampled points.

Token terms are skipped (0) when the targets carry no tokens (e.g. GT training).
"""
from __future__ import annotations

import torch
import torch.nn.functional as F

from .decoder import mask_logits
from .matching import hungarian, matched_bce_dice, matching_cost

NAMES = ("obj", "mask", "dice", "token", "token_aux")


def sample_points(instance: torch.Tensor, n: int, gen: torch.Generator | None,
                  background: bool = False) -> torch.Tensor:
    """Indices (≤ n,) of labelled points (instance > 0) for the mask losses: half uniformly at
    random (as MaskPLS), half stratified — up to n / (2K) per segment — so that small segments
    get gradient early (a CPU-budget deviation from MaskPLS's uniform sampling).
    ``background``: the uniform half is drawn from all points, so unlabelled points (id 0)
    enter the mask losses as negatives (the "naive" training of paper Table 1)."""
    labelled = torch.nonzero(instance > 0).flatten()
    pool = torch.arange(len(instance), device=instance.device) if background else labelled
    if len(pool) <= n:
        return pool
    r = torch.rand(len(labelled), generator=gen).to(labelled.device)
    if len(labelled) == 0:
        return labelled
    r_pool = torch.rand(len(pool), generator=gen).to(pool.device) if background else r
    uniform = pool[torch.argsort(r_pool)[: n // 2]]
    seg = instance[labelled]
    order = torch.argsort(seg.to(r.dtype) * 2 + r)                     # by segment, random within
    seg_sorted = seg[order]
    rank = torch.arange(len(order), device=labelled.device) - torch.searchsorted(seg_sorted, seg_sorted)
    quota = max(1, (n - n // 2) // int(seg.max()))
    strat = labelled[order[rank < quota]]
    return torch.unique(torch.cat([uniform, strat]))


def target_segments(size: torch.Tensor, min_points: int = 0, max_targets: int = 0,
                    eligible: torch.Tensor | None = None) -> torch.Tensor:
    """(K,) bool: which of K segments (``size`` (K,) points each) are targets of the loss — those
    with at least ``min_points`` (and ≥ 1) points, among ``eligible`` if given, and with
    ``max_targets`` > 0 only the largest that many (ties: lower id). The one rule of
    :func:`scan_loss` and :func:`sal_lite.model.augment.unlabel_non_targets`."""
    keep = (size >= max(min_points, 1)) if eligible is None else eligible & (size >= max(min_points, 1))
    if max_targets and int(keep.sum()) > max_targets:
        order = torch.argsort(torch.where(keep, size, -1), descending=True, stable=True)
        keep = torch.zeros_like(keep)
        keep[order[:max_targets]] = True
    return keep


def one_hot_targets(instance: torch.Tensor, k: int) -> torch.Tensor:
    """(P,) ids 1..k -> (k, P) float {0, 1}; row t is instance t+1."""
    return (instance[None, :] == torch.arange(1, k + 1, device=instance.device)[:, None]).float()


def layer_loss(pred: dict, targets: torch.Tensor, pts_vox: torch.Tensor, tokens: torch.Tensor | None,
               weights: tuple) -> dict:
    """Unweighted loss terms of one prediction layer.

    pred: obj (Q,), masks (Q, V) (or, lazy: mask_embed / mask_feats), tokens (Q, D). targets: (T, P)
    one-hot at sampled points whose voxels are ``pts_vox`` (P,). tokens: (T, D) unit target tokens or None.
    """
    logits = mask_logits(pred, pts_vox)                                    # (Q, P)
    with torch.no_grad():                                                  # the matching is not differentiated
        rows, cols = hungarian(matching_cost(pred["obj"], logits, targets, weights[:3]))
    r, c = (torch.from_numpy(a).to(logits.device) for a in (rows, cols))
    obj_t = torch.zeros_like(pred["obj"])
    obj_t[r] = 1.0
    out = {"obj": F.binary_cross_entropy_with_logits(pred["obj"], obj_t)}
    zero = pred["obj"].sum() * 0
    if len(r):
        out["mask"], out["dice"] = matched_bce_dice(logits[r], targets[c])
    else:
        out["mask"] = out["dice"] = zero
    use_tok = tokens is not None and pred["tokens"].shape[1] and len(r)
    out["token"] = (1 - (pred["tokens"][r] * tokens[c]).sum(1)).mean() if use_tok else zero
    return out


def scan_loss(out: dict, instance: torch.Tensor, tokens: torch.Tensor | None, weights: tuple,
              n_points: int, gen: torch.Generator | None = None, min_points: int = 0,
              background: bool = False, max_targets: int = 0) -> tuple[torch.Tensor, dict]:
    """Weighted loss of one scan summed over all decoder layers.

    out: a :class:`SALModel` output of the scan. instance: (N,) int64 ids (0 = unlabelled,
    1..K). tokens: (K, D) float32 unit tokens or None. Segments with fewer than ``min_points``
    points are not targets (their points stay, as background); ``max_targets`` > 0 keeps only
    the largest that many segments (paper Table 1: 100 instances with FrankenFrustum). Returns
    (total, final-layer terms as floats). ``background``: unlabelled points are negatives of every mask
    (see :func:`sample_points`).
    """
    k = int(instance.max()) if len(instance) else 0
    size = torch.bincount(instance, minlength=k + 1)[1:]                    # (K,) points per segment
    sel = sample_points(instance, n_points, gen, background)
    targets = one_hot_targets(instance[sel], k)                            # (K, P)
    keep = target_segments(size, min_points, max_targets, eligible=targets.sum(1) > 0)   # targets of this scan
    targets = targets[keep]
    tok = tokens[keep] if tokens is not None and len(tokens) else None
    pts_vox = out["point2voxel"][sel]
    total, last = 0.0, {}
    for pred in out["preds"]:
        terms = layer_loss(pred, targets, pts_vox, tok, weights)
        total = total + sum(w * terms[n] for w, n in zip(weights[:4], NAMES[:4]))
        last = terms
    aux = out.get("aux_tokens")
    lab = sel[instance[sel] > 0]                                           # token targets: labelled only
    if aux is not None and tokens is not None and len(lab):
        pt_tok = tokens[instance[lab] - 1]                                 # (P', D)
        last["token_aux"] = (1 - (aux[out["point2voxel"][lab]] * pt_tok).sum(1)).mean()
        total = total + weights[4] * last["token_aux"]
    else:
        last["token_aux"] = total * 0
    return total, {n: float(last[n].detach()) if torch.is_tensor(last[n]) else float(last[n]) for n in NAMES}

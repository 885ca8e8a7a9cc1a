"""From LiteSAM's affinities to regions: seeded watershed, then greedy region merging.

Part of LiteSAM's automatic mask generator (:mod:`.amg`, decoder ``"regions"``; paper §3.2,
Alg. 1 L6). LiteSAM predicts, per granularity, the logit that the pixel ``d`` to the right
(below) lies in the same region (offset 1 = the neighbour, longer offsets = "long-range
affinities", Lee et al. 2017, arXiv:1706.00120). Cutting every neighbour link below a
threshold and taking connected components (decoder ``"components"``) is fragile: one
wrongly kept link merges a car into the road, one wrongly cut ring splits it. Here, the
standard remedy from affinity-based segmentation, in three steps:

1. **Boundary map**: ``b(x)`` = the largest boundary probability σ(−a) of the four
   neighbour links of x.
2. **Seeded watershed**: seeds are the connected regions where ``b < seed_thresh`` (the
   confident interiors) of at least ``seed_min_area`` pixels (and every connected component
   of the links with boundary probability < 0.5 that holds no such interior); every other pixel joins the
   seed it floods from over ``b`` (``skimage.segmentation.watershed``; Beucher & Meyer 1993).
   Over-segmented by design: a car may get several seeds.
3. **Greedy region merging** (a region adjacency graph, agglomeration by mean boundary
   evidence): for every pair of adjacent regions, the mean boundary probability of all
   pixel pairs (x, x + d) that straddle them, over every predicted offset ``d``; repeatedly
   merge the adjacent pair with the lowest mean (the evidence of merged regions adds up)
   until it is ``>= merge_thresh``. :func:`merge_regions` returns the merge sequence, so a
   partition at any threshold (for the stability score) is a replay of its prefix.

All three on the stride-4 grid; numbers in the module's presets are measured (see
:mod:`.amg`), not the paper's (the paper uses SAM, which has no such step).
"""
from __future__ import annotations

import heapq

import numpy as np
from scipy import ndimage


def boundary_probabilities(aff: np.ndarray, offsets: tuple) -> list[tuple[int, np.ndarray, np.ndarray]]:
    """(2·len(offsets), h, w) affinity logits of one granularity -> [(d, right (h, w−d), down (h−d, w))]
    boundary probabilities σ(−a) per offset."""
    out = []
    for k, d in enumerate(offsets):
        right = 1.0 / (1.0 + np.exp(aff[2 * k, :, :-d].astype(np.float64)))
        down = 1.0 / (1.0 + np.exp(aff[2 * k + 1, :-d, :].astype(np.float64)))
        out.append((int(d), right, down))
    return out


def boundary_map(right: np.ndarray, down: np.ndarray) -> np.ndarray:
    """(h, w) largest boundary probability of each pixel's four neighbour links (offset-1 maps)."""
    h, w = down.shape[0] + 1, right.shape[1] + 1
    b = np.zeros((h, w))
    b[:, :-1] = np.maximum(b[:, :-1], right)
    b[:, 1:] = np.maximum(b[:, 1:], right)
    b[:-1, :] = np.maximum(b[:-1, :], down)
    b[1:, :] = np.maximum(b[1:, :], down)
    return b


def link_components(right: np.ndarray, down: np.ndarray, thresh: float = 0.5) -> np.ndarray:
    """(h, w) int32 ids >= 1: connected components of the neighbour links with boundary
    probability < ``thresh`` (decoder ``"components"`` at logit 0)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    h, w = down.shape[0] + 1, right.shape[1] + 1
    idx = np.arange(h * w).reshape(h, w)
    rk, dk = right < thresh, down < thresh
    rows = np.r_[idx[:, :-1][rk], idx[:-1, :][dk]]
    cols = np.r_[idx[:, 1:][rk], idx[1:, :][dk]]
    g = coo_matrix((np.ones(len(rows), np.int8), (rows, cols)), shape=(h * w, h * w))
    return (connected_components(g, directed=False)[1] + 1).reshape(h, w).astype(np.int32)


def seeded_watershed(right: np.ndarray, down: np.ndarray, seed_thresh: float, seed_min_area: int) -> np.ndarray:
    """(h, w) int32 region ids >= 1: watershed of the boundary map from the interiors
    ``b < seed_thresh`` (4-connected, >= ``seed_min_area`` px). A link component
    (:func:`link_components`) of at least ``seed_min_area`` px that holds no such interior
    (a granularity whose regions are all thin, e.g. superpixels) is a seed of its own."""
    from skimage.segmentation import watershed

    b = boundary_map(right, down)
    seeds, n = ndimage.label(b < seed_thresh)
    sizes = np.bincount(seeds.ravel(), minlength=n + 1)
    small = sizes < seed_min_area
    small[0] = False
    seeds[small[seeds]] = 0
    cc = link_components(right, down)
    has_seed = np.zeros(int(cc.max()) + 1, bool)
    has_seed[cc[seeds > 0]] = True
    big = np.bincount(cc.ravel()) >= seed_min_area
    extra = ~has_seed[cc] & big[cc]
    seeds[extra] = cc[extra] + int(seeds.max())
    if not seeds.any():
        return np.ones(b.shape, np.int32)
    return watershed(b, seeds).astype(np.int32)


def _pair_evidence(lab: np.ndarray, probs: list) -> tuple[dict, set]:
    """{(i, j): [sum, count]} boundary evidence of every region pair straddled by a pixel pair
    (i < j), and the set of pairs that touch (a differing offset-1 link)."""
    n = int(lab.max()) + 1
    keys, vals, adjacent = [], [], []
    for d, right, down in probs:
        for a, b, v in ((lab[:, :-d], lab[:, d:], right), (lab[:-d, :], lab[d:, :], down)):
            m = a != b
            lo, hi = np.minimum(a[m], b[m]).astype(np.int64), np.maximum(a[m], b[m]).astype(np.int64)
            keys.append(lo * n + hi)
            vals.append(v[m])
            if d == 1:
                adjacent.append(keys[-1])
    key = np.concatenate(keys)
    uk, inv = np.unique(key, return_inverse=True)
    s = np.bincount(inv, np.concatenate(vals))
    c = np.bincount(inv)
    ev = {(int(k // n), int(k % n)): [float(a), float(b)] for k, a, b in zip(uk, s, c)}
    adj = {(int(k // n), int(k % n)) for k in np.unique(np.concatenate(adjacent))}
    return ev, adj


def merge_regions(lab: np.ndarray, probs: list, until: float) -> list[tuple[float, int, int]]:
    """Greedy merging (module docstring, step 3) of the regions of ``lab`` (ids >= 1) under the
    boundary probabilities ``probs`` (:func:`boundary_probabilities`), while the lowest mean
    evidence of an adjacent pair is below ``until``. Returns the merge sequence [(mean, kept
    id, merged id)] in order; :func:`replay` turns a prefix into a partition."""
    ev, adj = _pair_evidence(lab, probs)
    nbr: dict[int, dict[int, list]] = {}
    for (i, j), e in ev.items():
        nbr.setdefault(i, {})[j] = e
        nbr.setdefault(j, {})[i] = e
    touching: dict[int, set] = {}
    for i, j in adj:
        touching.setdefault(i, set()).add(j)
        touching.setdefault(j, set()).add(i)
    heap = [(e[0] / e[1], i, j) for (i, j), e in ev.items() if (i, j) in adj]
    heapq.heapify(heap)
    alive = set(nbr) | set(np.unique(lab).tolist())
    seq = []
    while heap:
        w, i, j = heapq.heappop(heap)
        if w >= until:
            break
        if i not in alive or j not in alive or j not in nbr.get(i, {}):
            continue
        e = nbr[i][j]
        if e[0] / e[1] != w:                       # stale entry: the pair's evidence changed
            continue
        seq.append((w, i, j))
        alive.discard(j)
        del nbr[i][j], nbr[j][i]
        moved = nbr.pop(j)
        for k, (s, c) in moved.items():            # j's evidence moves to i
            del nbr[k][j]
            if k in nbr[i]:
                nbr[i][k][0] += s
                nbr[i][k][1] += c
            else:
                nbr[i][k] = [s, c]
            nbr[k][i] = nbr[i][k]
        tj = touching.pop(j, set()) - {i}
        ti = touching.setdefault(i, set())
        ti.discard(j)
        for k in tj:
            touching[k].discard(j)
            touching[k].add(i)
        ti |= tj
        for k in ti & (set(moved) | tj):           # only pairs whose evidence or contact changed
            e = nbr[i].get(k)
            if e is not None:
                heapq.heappush(heap, (e[0] / e[1], min(i, k), max(i, k)))
    return seq


def replay(lab: np.ndarray, seq: list, thresh: float) -> np.ndarray:
    """The partition after the merges of ``seq`` made before the first one with mean >= ``thresh``."""
    root = np.arange(int(lab.max()) + 1)
    for w, i, j in seq:
        if w >= thresh:
            break
        root[j] = i
    for _ in range(len(root)):                    # path compression until every id is its root's
        nxt = root[root]
        if np.array_equal(nxt, root):
            break
        root = nxt
    return root[lab]

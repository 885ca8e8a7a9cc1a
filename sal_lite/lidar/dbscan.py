"""The DBSCAN ensemble and its cluster pool (paper §3.2 "refinement via clustering", App. A.1).

The paper removes the ground (Patchwork++, see :mod:`sal_lite.lidar.ground`) and runs DBSCAN
(Ester et al., KDD 1996) at six radii (Table A.1, "DBSCAN density thresholds") on the rest; the
union of all clusters is the pool of overlapping lidar segments that the ``replace`` / ``filter``
refinement matches lidar masks against (IoU > 0.5).

:func:`dbscan_ensemble` returns, for every radius, **exactly** the labels that
``sklearn.cluster.DBSCAN(eps=r, min_samples=m).fit(xyz).labels_`` returns — the same numbers,
not only the same partition: clusters are numbered in order of their first core point, as
sklearn's labelling loop does, border points take the first such cluster within ``r``, noise is
-1. It never builds the all-pairs radius graph: one voxel contraction and one KD-tree query
(a few nearest neighbours) are shared by all radii, and the radii are processed from small to
large, each starting from the components of the previous one (:mod:`sal_lite.lidar.dbscan_grid`).
On the real KITTI scan (52k non-ground points) the six radii take ~0.17 s of CPU against
~2.5-3 s for six sklearn runs: ``python -m sal_lite bench dbscan``.

``min_samples=m > 1`` is supported exactly as well: a point is core when at least ``m`` points
(itself included) lie within ``r``; the core points' clusters are the components of the radius
graph restricted to core points (same engine); a non-core point has fewer than ``m``
neighbours, all inside its ``m + 2`` nearest ones, so its sklearn label (first cluster by
number with a core point within ``r``, else -1) is read off its neighbour list.

Exactness caveat: distances are ``dx*dx + dy*dy + dz*dz`` in float64 compared with ``r*r``, as in
sklearn's KD-tree. For N <= 11 sklearn switches to brute force (dot-product distances), whose
rounding can differ at exact ties ``d == r``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from .dbscan_grid import first_index_labels, grow, single_linkage, squared_dist

#: DBSCAN radii of the paper, metres (Table A.1, "DBSCAN density thresholds")
PAPER_RADII: tuple[float, ...] = (1.2488, 0.8136, 0.6952, 0.594, 0.4353, 0.3221)


@dataclass(frozen=True)
class DBSCANConfig:
    """Settings of the ensemble and its pool."""

    radii: tuple[float, ...] = PAPER_RADII
    min_samples: int = 1
    min_points: int = 1


PRESETS: dict[str, DBSCANConfig] = {
    # paper: Table A.1 radii. min_samples and a minimum cluster size are not stated; we use
    # min_samples=1 (single linkage) and keep every cluster: on the real KITTI scan 000000 the
    # six radii give 5,028 clusters (2,737 distinct), close to the paper's 5,413 per scan
    # (App. A.1); sklearn's default min_samples=5 would give only 1,324.
    "paper": DBSCANConfig(radii=PAPER_RADII, min_samples=1, min_points=1),
    # classroom: the same six radii (the exact ensemble costs ~0.15 s CPU on that scan, see
    # `bench dbscan`) and, like the paper preset, every cluster kept: the engine's pool
    # (sal_lite.lidar.engine, cluster_pool's default) keeps clusters of any size and every shipped
    # pseudo-label was made so. (Dropping clusters of 1-2 points would shrink that scan's distinct
    # pool from 2,737 to 1,221 clusters, but it changes the pseudo-labels: not done.)
    "classroom": DBSCANConfig(radii=PAPER_RADII, min_samples=1, min_points=1),
}


def _as_points(xyz: np.ndarray, name: str = "xyz") -> np.ndarray:
    """(N, 3) finite float64 copy of ``xyz`` or a ValueError naming what is wrong."""
    arr = np.asarray(xyz)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name}: expected an (N, 3) array of x y z (metres), got shape "
                         f"{arr.shape}; pass points[:, :3] for an (N, 4) scan")
    if not np.issubdtype(arr.dtype, np.number):
        raise ValueError(f"{name}: expected a numeric array, got dtype {arr.dtype}")
    arr = arr.astype(np.float64)
    if not np.isfinite(arr).all():
        raise ValueError(f"{name}: {int((~np.isfinite(arr)).any(1).sum())} points are NaN or inf")
    return arr


def _check_args(radii, min_samples) -> tuple[tuple[float, ...], int]:
    radii = tuple(float(r) for r in np.atleast_1d(np.asarray(radii, dtype=float)))
    if not radii or not all(np.isfinite(r) and r > 0 for r in radii):
        raise ValueError(f"radii: expected one or more positive finite radii (metres), got {radii}")
    if isinstance(min_samples, bool) or int(min_samples) != min_samples or min_samples < 1:
        raise ValueError(f"min_samples: expected an integer >= 1, got {min_samples!r}")
    return radii, int(min_samples)


def neighbour_lists(xyz: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """The ``k`` nearest points of each point (itself included) -> (N, k) int64, (N, k) float64.

    Squared distances are recomputed with sklearn's arithmetic and each row is sorted by them.
    """
    k = min(k, len(xyz))
    _, nbr = cKDTree(xyz).query(xyz, k=k)
    nbr = np.asarray(nbr, np.int64).reshape(len(xyz), k)                  # (N, k)
    rows = np.repeat(np.arange(len(xyz)), k)
    d2 = squared_dist(xyz, rows, nbr.ravel()).reshape(nbr.shape)          # (N, k)
    sort = np.argsort(d2, axis=1, kind="stable")
    return np.take_along_axis(nbr, sort, 1), np.take_along_axis(d2, sort, 1)


def _core_level(xyz, prev, core, r, nbr, d2):
    """Core points' components at radius ``r`` -> (N,) labels (sklearn numbers, -1 elsewhere).

    ``prev`` (N,) int: the groups the core graph at a smaller radius found (updated in place).
    """
    idx = np.flatnonzero(core)
    to_sub = np.full(len(xyz), -1)
    to_sub[idx] = np.arange(len(idx))
    ok = core[:, None] & core[nbr] & (d2 <= r * r)                        # (N, k) core edges
    a, b = to_sub[np.nonzero(ok)[0]], to_sub[nbr[ok]]
    start = np.unique(prev[idx], return_inverse=True)[1].ravel()
    sub = grow(xyz[idx], start, r, a, b)
    prev[idx] = sub
    labels = np.full(len(xyz), -1, np.int64)
    labels[idx] = first_index_labels(sub)
    return labels


def _assign_border(labels, core, r, nbr, d2):
    """Non-core points take the lowest cluster number among core points within ``r``."""
    big = np.iinfo(np.int64).max
    cand = np.where(core[nbr] & (d2 <= r * r), labels[nbr], big)          # (N, k)
    best = cand.min(1)
    border = ~core & (best < big)
    labels[border] = best[border]
    return labels


def _with_min_samples(xyz, radii, m, nbr, d2) -> dict[float, np.ndarray]:
    """min_samples=m > 1, exact: core components, then sklearn's border assignment."""
    core_d2 = d2[:, m - 1] if d2.shape[1] >= m else np.full(len(xyz), np.inf)
    prev = len(xyz) + np.arange(len(xyz))          # never-core points: a group of their own
    out = {}
    for r in sorted(set(radii)):
        core = core_d2 <= r * r
        labels = _core_level(xyz, prev, core, r, nbr, d2)
        out[r] = _assign_border(labels, core, r, nbr, d2)
    return out


def dbscan_ensemble(xyz: np.ndarray, radii=PAPER_RADII, min_samples: int = 1) -> list[np.ndarray]:
    """DBSCAN of ``xyz`` at every radius, identical to scikit-learn's labels.

    Args:
        xyz: (N, 3) float array, x y z in metres (any frame; the lidar frame in this project),
            normally the non-ground points of one scan.
        radii: DBSCAN ``eps`` values in metres (any order; duplicates allowed).
        min_samples: DBSCAN ``min_samples`` (points within ``eps``, the point itself included).

    Returns:
        one (N,) int64 label array per radius, in the order of ``radii``: clusters 0..K-1
        numbered as sklearn numbers them, -1 = noise (only possible when ``min_samples > 1``).
    """
    points = _as_points(xyz)
    radii, m = _check_args(radii, min_samples)
    if len(points) == 0:
        return [np.zeros(0, np.int64) for _ in radii]
    if m == 1:
        out = single_linkage(points, radii)
    else:
        out = _with_min_samples(points, radii, m, *neighbour_lists(points, k=m + 2))
    return [out[r].copy() for r in radii]


def same_partition(a: np.ndarray, b: np.ndarray) -> bool:
    """True when two (N,) label arrays define the same clusters up to renumbering (-1 = noise,
    which must be noise in both)."""
    a, b = np.asarray(a), np.asarray(b)
    if a.shape != b.shape or not np.array_equal(a < 0, b < 0):
        return False
    pairs = np.unique(np.stack([a, b], 1)[a >= 0], axis=0)           # (K, 2) label pairs
    return len(np.unique(pairs[:, 0])) == len(pairs) == len(np.unique(pairs[:, 1]))


def cluster_pool(xyz: np.ndarray, labels_list: list[np.ndarray], min_points: int = 1,
                 unique: bool = True) -> list[np.ndarray]:
    """The pool of (overlapping) clusters of all radii, as sorted (n_i,) int64 point indices.

    Args:
        xyz: (N, 3) points the labels belong to (used to check lengths).
        labels_list: per-radius (N,) labels from :func:`dbscan_ensemble` (-1 = noise, skipped).
        min_points: smallest cluster kept. The paper gives no minimum; the default 1 keeps every
            cluster (a cluster smaller than a mask can still reach IoU > 0.5 with it).
        unique: drop clusters identical to one already in the pool (the same set of points at
            two radii); IoU matching is unchanged by this.

    Returns:
        clusters in order of ``labels_list``, then cluster number.
    """
    n = len(_as_points(xyz))
    if min_points < 1:
        raise ValueError(f"min_points: expected an integer >= 1, got {min_points!r}")
    pool, seen = [], set()
    for r_i, labels in enumerate(labels_list):
        labels = np.asarray(labels)
        if labels.shape != (n,):
            raise ValueError(f"labels_list[{r_i}]: expected shape ({n},), got {labels.shape}")
        order = np.argsort(labels, kind="stable")
        groups = np.split(order, np.flatnonzero(np.diff(labels[order])) + 1)
        for g in groups:
            if len(g) < min_points or labels[g[0]] < 0:
                continue
            key = g.tobytes()
            if unique and key in seen:
                continue
            seen.add(key)
            pool.append(g.astype(np.int64))
    return pool

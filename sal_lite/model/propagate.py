"""Sequence labels: pseudo-labels of neighbouring scans, moved by the poses, label the rest of a scan
(our addition; not in the paper, whose partial labels cover the camera frustum and which fills the
rest of the 360° cloud with FrankenFrustum, App. A.4). The label factorial trains with them
(:data:`sal_lite.experiments.label_factorial.RECIPE`, ``TrainConfig.seq_labels``).

The camera looks ahead, so the ground beside and behind the sensor at scan t was in the camera's view
a few scans earlier. With the scans' poses (``poses.txt``, lidar -> world) the frustum labels of scans
t ± k (k ≤ ``window``) are moved into scan t's frame and each of scan t's unlabelled points takes the
label of its nearest labelled neighbour within ``radius`` metres, nearest scan in time first. A street's
strips then run beside the sensor in the training cloud as they do at test time, which rotated frustum
copies cannot show.

Instance ids must agree across scans (one road, not one road per scan): :func:`link_segments` links
segment a of scan i and segment b of scan j when, on the points of j labelled by both, each is the
other's most frequent partner (mutual best, at least ``min_link`` points); the links are merged
largest first, never joining two segments of one scan (the teacher's own split stays). A merged
segment's token is the normalised mean of its members'. Scans without a pose are left unchanged.
"""
from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from .data import Sample, compact_ids


def to_world(s: Sample) -> np.ndarray:
    """(N, 3) float64 points of ``s`` in the world frame (its ``pose``: lidar -> world)."""
    xyz = np.asarray(s.points[:, :3], np.float64)
    return xyz @ s.pose[:3, :3].T + s.pose[:3, 3]


def transfer(src_xyz, src_ids: np.ndarray, dst_xyz: np.ndarray, radius: float) -> np.ndarray:
    """(M,) int64: for each point of ``dst_xyz`` the id of its nearest point of ``src_xyz`` (points
    (K, 3) or a ``cKDTree`` of them) within ``radius`` metres (``src_ids``), 0 where none is that close."""
    out = np.zeros(len(dst_xyz), np.int64)
    if len(src_ids) == 0 or len(dst_xyz) == 0:
        return out
    tree = src_xyz if isinstance(src_xyz, cKDTree) else cKDTree(src_xyz)
    d, j = tree.query(dst_xyz, distance_upper_bound=radius)
    hit = np.isfinite(d)
    out[hit] = src_ids[j[hit]]
    return out


def link_segments(moved: np.ndarray, own: np.ndarray, min_link: int = 20) -> list[tuple[int, int, int]]:
    """Links (a, b, count) between ids ``moved`` (N,) carried over from another scan and ``own`` (N,)
    ids of the same points: a and b are each other's most frequent partner on the points both label,
    with at least ``min_link`` points. Ids 0 are no segment."""
    both = (moved > 0) & (own > 0)
    if not both.any():
        return []
    pairs, count = np.unique(np.stack([moved[both], own[both]], 1), axis=0, return_counts=True)
    best_b, best_a = {}, {}
    for (a, b), c in zip(pairs.tolist(), count.tolist()):
        if c > best_b.get(a, (0, 0))[1]:
            best_b[a] = (b, c)
        if c > best_a.get(b, (0, 0))[1]:
            best_a[b] = (a, c)
    return [(a, b, c) for a, (b, c) in best_b.items() if c >= min_link and best_a[b][0] == a]


class _Groups:
    """Union-find over (scan, id) nodes that never joins two ids of one scan."""

    def __init__(self):
        self.parent, self.scans = {}, {}

    def find(self, x):
        self.parent.setdefault(x, x)
        self.scans.setdefault(x, {x[0]})
        while self.parent[x] != x:
            self.parent[x] = self.parent[self.parent[x]]
            x = self.parent[x]
        return x

    def union(self, x, y) -> bool:
        rx, ry = self.find(x), self.find(y)
        if rx == ry or self.scans[rx] & self.scans[ry]:
            return False
        self.parent[ry] = rx
        self.scans[rx] |= self.scans.pop(ry)
        return True


def propagate_sequence(samples: list[Sample], window: int = 6, radius: float = 0.5,
                       min_link: int = 20) -> list[Sample]:
    """Sequence labels for the scans of one sequence, in time order, each with a ``pose`` (see the
    module docstring). Returns new Samples: own labels kept, unlabelled points labelled from scans
    t ± 1 .. t ± ``window`` (nearest in time first; points no labelled neighbour is within ``radius``
    metres of stay unlabelled), ids global over the sequence and compacted per scan, tokens merged."""
    if any(s.pose is None for s in samples) or len(samples) < 2:
        return list(samples)
    world = [to_world(s) for s in samples]
    lab = [np.flatnonzero(s.instance > 0) for s in samples]
    trees = [cKDTree(w[li]) for w, li in zip(world, lab)]              # each scan's labelled points, built once
    groups = _Groups()
    links = []
    for i in range(len(samples)):
        for j in range(i + 1, min(len(samples), i + window + 1)):
            moved = transfer(trees[i], samples[i].instance[lab[i]], world[j][lab[j]], radius)
            links += [(c, (i, a), (j, b)) for a, b, c in link_segments(moved, samples[j].instance[lab[j]], min_link)]
    for _, x, y in sorted(links, key=lambda l: -l[0]):
        groups.union(x, y)
    nodes = [(i, int(a)) for i, s in enumerate(samples) for a in np.unique(s.instance[lab[i]])]
    roots = sorted({groups.find(n) for n in nodes})
    gid = {r: g + 1 for g, r in enumerate(roots)}
    luts = [np.zeros(int(s.instance.max()) + 1 if len(s.instance) else 1, np.int64) for s in samples]
    for i, a in nodes:                                                  # scan i's id a -> its global id
        luts[i][a] = gid[groups.find((i, a))]
    glob = [lut[s.instance] for lut, s in zip(luts, samples)]
    tokens = None
    if all(s.tokens is not None for s in samples) and nodes:
        acc = np.zeros((len(roots) + 1, samples[0].tokens.shape[1]), np.float64)
        for i, a in nodes:
            acc[luts[i][a]] += samples[i].tokens[a - 1]
        tokens = (acc / np.maximum(np.linalg.norm(acc, axis=1, keepdims=True), 1e-12))[1:].astype(np.float32)
    out = []
    lab_ids = [g[li] for g, li in zip(glob, lab)]                      # per scan: its labelled points' global ids
    for t, s in enumerate(samples):
        inst = glob[t].copy()
        for k in sorted((k for k in range(-window, window + 1) if k and 0 <= t + k < len(samples)),
                        key=lambda k: (abs(k), k)):
            todo = np.flatnonzero(inst == 0)
            if not len(todo):
                break
            src = t + k
            inst[todo] = transfer(trees[src], lab_ids[src], world[t][todo], radius)
        new, tok = compact_ids(inst, tokens)
        out.append(Sample(s.points, new, tok, s.scan_id, s.partial, s.pose, s.sequence))
    return out


def propagate_samples(samples: list[Sample], window: int = 6, radius: float = 0.5,
                      min_link: int = 20) -> list[Sample]:
    """:func:`propagate_sequence` on each run of consecutive samples of one sequence (``Sample.sequence``)
    that carry partial labels and poses; other samples unchanged (a warning names each sequence whose
    partially labelled scans have no pose: no ``poses.txt``, nothing to carry). Order kept. A
    ``poses.txt`` that is there but malformed (e.g. a singular rotation) raises its ValueError."""
    bare = sorted({s.sequence or "(unnamed)" for s in samples if s.partial and s.pose is None})
    from ..data.kitti import read_poses
    for seq in bare:
        if seq != "(unnamed)" and (Path(seq) / "poses.txt").is_file():
            read_poses(Path(seq) / "poses.txt")                     # the reason it was ignored, naming the line
    if bare:
        warnings.warn(f"sequence labels: no pose (poses.txt) for the partially labelled scans of {', '.join(bare)}; "
                      f"their labels stay frustum-only", stacklevel=2)
    out, run = [], []

    def flush():
        out.extend(propagate_sequence(run, window, radius, min_link))
        run.clear()
    for s in samples:
        if s.partial and s.pose is not None and s.sequence:
            if run and s.sequence != run[-1].sequence:
                flush()
            run.append(s)
        else:
            flush()
            out.append(s)
    flush()
    return out

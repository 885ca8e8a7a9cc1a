"""Sequence labels (sal_lite.model.propagate; our addition): frustum labels of neighbouring scans,
moved by the poses, label the rest of a scan, with ids linked across scans."""
from __future__ import annotations

import argparse

import numpy as np
import pytest
from scipy.spatial import cKDTree

from sal_lite.model.data import Sample
from sal_lite.model.propagate import link_segments, propagate_samples, propagate_sequence, to_world, transfer

STEP = 5.0          # metres driven between scans (the rendered streets: 10 m/s, a scan every 0.5 s)


def _world(seed: int = 0):
    """A static street on a 0.25 m grid: road |y| < 3 (id 1), sidewalk 3 <= y < 6 (id 2), one car
    box at x 20..24, y -2..0 lifted above the road (id 3); x from -30 to 80 m."""
    xs, ys = np.meshgrid(np.arange(-30, 80, 0.25), np.arange(-3, 6, 0.25), indexing="ij")
    ground = np.stack([xs.ravel(), ys.ravel(), np.full(xs.size, -1.7)], 1)
    cx, cy, cz = np.meshgrid(np.arange(20, 24, 0.25), np.arange(-2, 0, 0.25), np.arange(-1.2, 0.0, 0.25), indexing="ij")
    car = np.stack([cx.ravel(), cy.ravel(), cz.ravel()], 1)
    xyz = np.concatenate([ground, car])
    gt = np.concatenate([np.where(ground[:, 1] < 3, 1, 2), np.full(len(car), 3)])
    return xyz, gt


def _scans(n: int = 4, tokens: bool = True, yaw: float = 0.1):
    """``n`` scans of :func:`_world` from a sensor driving +x by STEP per scan (turned by ``yaw`` rad,
    so lidar and world frames differ); each labels only what its camera sees: 5 <= x' <= 40 m ahead,
    |y'| <= x'. Scan i's labels are GT ids offset by 10 * i (every scan numbers its own segments);
    tokens: one fixed unit token per GT segment, so merged tokens can be checked."""
    xyz, gt = _world()
    c, s = np.cos(yaw), np.sin(yaw)
    rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    tok = np.eye(3, 8, dtype=np.float32)
    out = []
    for i in range(n):
        pose = np.eye(4)
        pose[:3, :3], pose[:3, 3] = rot, [STEP * i, 0, 0]
        local = (xyz - pose[:3, 3]) @ rot                                  # world -> lidar (R^T (x - t))
        near = np.hypot(local[:, 0], local[:, 1]) < 25
        local, g = local[near], gt[near]
        seen = (local[:, 0] >= 5) & (local[:, 0] <= 40) & (np.abs(local[:, 1]) <= local[:, 0])
        ids = np.where(seen, g, 0)
        present = np.unique(ids[ids > 0])                                 # compact 1..K per scan
        lut = np.zeros(4, np.int64)
        lut[present] = np.arange(1, len(present) + 1)
        pts = np.concatenate([local, np.zeros((len(local), 1))], 1).astype(np.float32)
        out.append((Sample(pts, lut[ids], tok[present - 1] if tokens else None, f"{i:06d}", True, pose, "seq"), g))
    return out


def test_transfer_takes_the_nearest_label_within_the_radius():
    src = np.array([[0.0, 0, 0], [1.0, 0, 0]])
    dst = np.array([[0.1, 0, 0], [0.9, 0, 0], [3.0, 0, 0]])
    assert transfer(src, np.array([4, 7]), dst, 0.5).tolist() == [4, 7, 0]
    assert transfer(src[:0], np.array([], np.int64), dst, 0.5).tolist() == [0, 0, 0]


def test_links_are_mutual_best_partners_with_enough_points():
    moved = np.array([1] * 30 + [1] * 5 + [2] * 25 + [3] * 10 + [0] * 50)
    own = np.array([5] * 30 + [6] * 5 + [6] * 25 + [7] * 10 + [5] * 50)
    assert sorted(link_segments(moved, own, min_link=20)) == [(1, 5, 30), (2, 6, 25)]   # 3 -> 7: only 10 points
    assert link_segments(np.zeros(5, np.int64), np.ones(5, np.int64)) == []


def test_sequence_labels_reach_beside_and_behind_the_sensor_with_one_id_per_segment():
    scans = _scans(4)
    out = propagate_sequence([s for s, _ in scans], window=3, radius=0.3)
    last, gt = out[-1], scans[-1][1]
    own_share = (scans[-1][0].instance > 0).mean()
    assert (last.instance > 0).mean() > own_share + 0.25                  # beside / behind labelled from scans 0..2
    wx = to_world(last)[:, 0]
    behind = last.points[:, 0] < 0
    assert (last.instance[behind & (wx > 6)] > 0).mean() > 0.95           # behind, where scan 0's camera looked
    assert not (last.instance[wx < 4] > 0).any()                          # no camera saw x < 5: nothing invented
    for g in (1, 2, 3):                                                   # each GT segment is one id, and pure
        ids = np.unique(last.instance[(gt == g) & (last.instance > 0)])
        assert len(ids) == 1
        assert (gt[last.instance == ids[0]] == g).all()
        assert np.allclose(last.tokens[ids[0] - 1], np.eye(8)[g - 1], atol=1e-6)   # merged token = the shared one
    assert np.array_equal(out[0].points, scans[0][0].points)              # points untouched, only labels grow
    own = scans[-1][0].instance > 0                                       # own labels kept (renumbered only)
    assert all(len(np.unique(last.instance[own & (scans[-1][0].instance == a)])) == 1 for a in (1, 2))


def test_a_segment_carried_over_never_joins_two_segments_of_one_scan():
    a, b, c = [s for s, _ in _scans(3, tokens=False)]                    # scan 1 splits the road at x' = 15
    split = (b.instance == 1) & (b.points[:, 0] > 15)
    b = Sample(b.points, np.where(split, b.instance.max() + 1, b.instance), None, b.scan_id, True, b.pose, "seq")
    out = propagate_sequence([a, b, c], window=2, radius=0.3)            # scans 0 and 2 link to both halves
    assert len(np.unique(out[1].instance[b.instance > 0])) == len(np.unique(b.instance[b.instance > 0]))
    assert out[1].tokens is None


def test_scans_without_pose_or_full_labels_are_left_alone():
    s0, s1 = [s for s, _ in _scans(2)]
    full = Sample(s0.points, s0.instance, s0.tokens, "g", False, s0.pose, "seq")
    bare = Sample(s1.points, s1.instance, s1.tokens, "x", True, None, "seq")
    with pytest.warns(UserWarning, match="no pose.*seq"):
        out = propagate_samples([full, bare, s0, s1])
    assert out[0] is full and out[1] is bare
    assert (out[3].instance > 0).sum() > (s1.instance > 0).sum()          # s0, s1: one sequence, propagated
    other = Sample(s1.points, s1.instance, s1.tokens, s1.scan_id, True, s1.pose, "other")
    out = propagate_samples([s0, other])                                  # two sequences: nothing to carry
    assert np.array_equal(out[1].instance, s1.instance) and np.array_equal(out[0].instance, s0.instance)


def test_load_samples_attaches_poses_and_sequence():
    from sal_lite.data.samples import kitti_sequence
    from sal_lite.model.data import load_samples
    s = load_samples(kitti_sequence(), "gt-frustum", limit=2)
    assert s[0].sequence == str(kitti_sequence()) and s[1].pose.shape == (4, 4)
    assert abs(np.linalg.norm(s[1].pose[:3, 3] - s[0].pose[:3, 3]) - 5.0) < 0.2   # the sample drives 5 m a scan
    out = propagate_samples(s, window=1)
    assert (out[1].instance > 0).sum() > (s[1].instance > 0).sum()


def test_seq_label_flags():
    from sal_lite.model import train
    p = argparse.ArgumentParser()
    train.add_arguments(p)
    base = ["--data", "d", "--out", "o.pt"]
    t = train.preset_for_args(p.parse_args(base + ["--seq-labels", "6", "--seq-radius", "0.4", "--seq-p", "0.5",
                                                   "--seq-best-view", "--seq-min-fragment", "50"])).train
    assert (t.seq_labels, t.seq_radius, t.seq_p, t.seq_best_view, t.seq_min_fragment) == (6, 0.4, 0.5, True, 50)
    t = train.preset_for_args(p.parse_args(base)).train
    assert (t.seq_labels, t.seq_p, t.seq_best_view, t.seq_min_fragment) == (0, 1.0, False, 0)   # off in the presets
    for bad in (["--seq-labels", "-1"], ["--seq-radius", "0"], ["--seq-p", "1.5"], ["--seq-min-fragment", "-3"]):
        with pytest.raises(SystemExit):                                   # argparse: "argument --seq-...: expected"
            p.parse_args(base + bad)
    with pytest.raises(ValueError, match="only applies with --seq-labels"):
        train.preset_for_args(p.parse_args(base + ["--seq-p", "0.5"]))


def test_training_steps_use_sequence_labels_with_probability_seq_p(tmp_path, monkeypatch, one_torch_thread):
    from dataclasses import replace

    from sal_lite.model import train
    from test_model_train import TINY
    scans = [s for s, _ in _scans(3)]
    own = {s.scan_id: (s.instance > 0).sum() for s in scans}
    seq = propagate_sequence(scans, window=2, radius=0.5)
    assert all((q.instance > 0).sum() > own[q.scan_id] for q in seq[1:])   # scan 0 gains nothing
    seen = []
    real = train.prepare
    monkeypatch.setattr(train, "prepare", lambda s, *a: seen.append((s.scan_id, (s.instance > 0).sum())) or real(s, *a))
    for p, want in ((1.0, "carried"), (0.0, "own"), (0.5, "both")):
        seen.clear()
        t = replace(TINY.train, epochs=4, seq_labels=2, seq_radius=0.5, seq_p=p, franken_p=0.0)
        rows = train.train(replace(TINY, train=t), scans, tmp_path / f"{p}.pt", progress=False)
        got = {"carried" if n > own[sid] else "own" for sid, n in seen if sid != scans[0].scan_id}
        assert got == ({"carried", "own"} if want == "both" else {want}), (p, seen)
    again = train.train(replace(TINY, train=t), scans, tmp_path / "again.pt", progress=False)
    assert [r["loss"] for r in again] == [r["loss"] for r in rows]        # same seed, same result


def test_a_scan_without_labels_is_labelled_from_its_neighbours():
    a, b, c = [s for s, _ in _scans(3)]
    empty = Sample(b.points, np.zeros_like(b.instance), b.tokens[:0], b.scan_id, True, b.pose, "seq")
    out = propagate_sequence([a, empty, c], window=1, radius=0.3)
    assert (out[1].instance > 0).mean() > 0.5 and len(out[1].tokens) == out[1].instance.max()


def test_best_view_relabels_far_points_from_the_scan_that_saw_them_near():
    """The teacher merges sidewalk into road beyond 12 m (as LiteSAM's far-range labels blur); with
    ``best_view`` scan 1's far sidewalk takes the sidewalk label of scans 2 / 3, which saw it near."""
    scans = _scans(4)
    bad = []
    for s, g in scans:
        inst = s.instance.copy()
        far = (np.hypot(s.points[:, 0], s.points[:, 1]) > 12) & (g == 2) & (inst > 0)
        inst[far] = inst[(g == 1) & (inst > 0)][0]                        # far sidewalk labelled road
        bad.append(Sample(s.points, inst, s.tokens, s.scan_id, s.partial, s.pose, s.sequence))
    g1 = scans[1][1]
    far_walk = (np.hypot(bad[1].points[:, 0], bad[1].points[:, 1]) > 12) & (g1 == 2) & (bad[1].instance > 0)
    w1, seen_near = to_world(bad[1]), np.zeros(len(g1), bool)             # ... by scan 2 or 3 within 12 m
    for s, _ in scans[2:]:
        near = (s.instance > 0) & (np.hypot(s.points[:, 0], s.points[:, 1]) <= 12)
        seen_near |= np.isfinite(cKDTree(to_world(s)[near]).query(w1, distance_upper_bound=0.3)[0])

    def merged(out, where):                                               # share sharing the road's id
        road = np.unique(out[1].instance[(g1 == 1) & (out[1].instance > 0)])
        return np.isin(out[1].instance[where], road).mean()
    assert merged(propagate_sequence(bad, window=3, radius=0.3), far_walk) == 1.0      # own labels kept
    best = propagate_sequence(bad, window=3, radius=0.3, best_view=True)
    assert far_walk.sum() > 500 and (far_walk & seen_near).sum() > 400
    assert merged(best, far_walk & seen_near) < 0.05                      # (border points within 0.3 m of road)
    assert merged(best, far_walk & ~seen_near) == 1.0                     # no nearer view: own label stays
    assert (best[1].instance[g1 == 3] > 0).all() and len(np.unique(best[1].instance[g1 == 3])) == 1   # car whole
    assert (best[1].instance > 0).sum() >= (bad[1].instance > 0).sum()             # nothing lost


def test_carried_over_fragments_below_min_fragment_are_dropped_own_segments_stay():
    """A segment of scan 0 that reaches scan 1 with a handful of points is dropped there; scan 1's
    own segments stay however small they are."""
    a, b = [s for s, _ in _scans(2)]
    ia = a.instance.copy()
    tip = np.flatnonzero((ia > 0) & (to_world(a)[:, 0] < 8))[:5]          # a tiny segment of scan 0 where scan 1
                                                                          # has no labels of its own ...
    ia[tip] = ia.max() + 1
    a = Sample(a.points, ia, np.concatenate([a.tokens, a.tokens[-1:]]), a.scan_id, a.partial, a.pose, a.sequence)
    ib = b.instance.copy()
    ib[np.flatnonzero(ib == 0)[:3]] = ib.max() + 1                        # ... and one of scan 1 (3 points)
    b = Sample(b.points, ib, np.concatenate([b.tokens, b.tokens[-1:]]), b.scan_id, b.partial, b.pose, b.sequence)
    keep, drop = (propagate_sequence([a, b], window=1, radius=0.3, min_fragment=k) for k in (0, 50))
    small = lambda s: sorted(np.bincount(s.instance)[1:][np.bincount(s.instance)[1:] < 50].tolist())  # noqa: E731
    assert small(drop[1]) == [3]                                          # scan 1's own 3-point segment stays
    assert len(small(keep[1])) > len(small(drop[1]))                      # carried-over pieces were there
    assert (drop[1].instance[b.instance > 0] > 0).all()                   # own labels untouched
    assert drop[1].tokens.shape[0] == drop[1].instance.max()

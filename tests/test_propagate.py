"""Sequence labels (sal_lite.model.propagate; our addition): frustum labels of neighbouring scans,
moved by the poses, label the rest of a scan, with ids linked across scans."""
from __future__ import annotations

import numpy as np
import pytest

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


@pytest.mark.parametrize("text, words", [(b"1 0 0 0 0 1 0 0 0 0 1 0\n" + b"0 " * 12 + b"\n", r"poses\.txt:2: .*rigid"),
                                         (b"\xff\xd8\xff\xe0 binary \x00\x01", r"poses\.txt: .*binary file")])
def test_a_malformed_poses_file_is_named_not_ignored(tmp_path, text, words):
    """A sequence whose poses.txt the loader ignored (malformed) is named with the reason."""
    (tmp_path / "poses.txt").write_bytes(text)
    s0 = _scans(1)[0][0]
    bare = Sample(s0.points, s0.instance, s0.tokens, "x", True, None, str(tmp_path))
    with pytest.raises(ValueError, match=words):
        propagate_samples([bare])


def test_load_samples_attaches_poses_and_sequence():
    from sal_lite.data.samples import kitti_sequence
    from sal_lite.model.data import load_samples
    s = load_samples(kitti_sequence(), "gt-frustum", limit=2)
    assert s[0].sequence == str(kitti_sequence()) and s[1].pose.shape == (4, 4)
    assert abs(np.linalg.norm(s[1].pose[:3, 3] - s[0].pose[:3, 3]) - 5.0) < 0.2   # the sample drives 5 m a scan
    out = propagate_samples(s, window=1)
    assert (out[1].instance > 0).sum() > (s[1].instance > 0).sum()


def test_training_with_seq_labels_trains_every_step_on_the_sequence_labels(tmp_path, monkeypatch, one_torch_thread):
    """``TrainConfig.seq_labels`` (the label factorial's recipe): every step sees a scan's carried-over labels."""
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
    t = replace(TINY.train, epochs=4, seq_labels=2, seq_radius=0.5, franken_p=0.0)
    rows = train.train(replace(TINY, train=t), scans, tmp_path / "seq.pt", progress=False)
    assert {"carried" if n > own[sid] else "own" for sid, n in seen if sid != scans[0].scan_id} == {"carried"}
    again = train.train(replace(TINY, train=t), scans, tmp_path / "again.pt", progress=False)
    assert [r["loss"] for r in again] == [r["loss"] for r in rows]        # same seed, same result


def test_a_scan_without_labels_is_labelled_from_its_neighbours():
    a, b, c = [s for s, _ in _scans(3)]
    empty = Sample(b.points, np.zeros_like(b.instance), b.tokens[:0], b.scan_id, True, b.pose, "seq")
    out = propagate_sequence([a, empty, c], window=1, radius=0.3)
    assert (out[1].instance > 0).mean() > 0.5 and len(out[1].tokens) == out[1].instance.max()

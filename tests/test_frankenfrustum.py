"""FrankenFrustum and the partial-label augmentations (paper §3.4, App. A.4)."""
from __future__ import annotations

import numpy as np

from sal_lite.model.augment import (azimuth_extent, frankenfrustum, remove_unlabelled,
                                    standard_augment)
from sal_lite.model.data import Sample

HALF_FOV = np.deg2rad(40)   # labelled frustum: azimuth in [-40°, 40°] (KITTI camera ~80°)


def _scan(seed: int, n: int = 20000, tag: float = 0.0) -> Sample:
    """Ring scan, 360°; points inside the frustum labelled by 10°-sector instance ids; the
    remission channel carries ``tag + point index / n`` so each output point can be traced."""
    rng = np.random.default_rng(seed)
    az = rng.uniform(-np.pi, np.pi, n)
    r = rng.uniform(5, 30, n)
    pts = np.stack([r * np.cos(az), r * np.sin(az), rng.normal(-1.5, 0.3, n), tag + np.arange(n) / n], 1)
    inside = np.abs(az) <= HALF_FOV
    inst = np.where(inside, np.floor((az + HALF_FOV) / np.deg2rad(10)).astype(np.int64) + 1, 0)
    k = int(inst.max())
    tok = rng.normal(size=(k, 8)).astype(np.float32)
    tok /= np.linalg.norm(tok, axis=1, keepdims=True)
    return Sample(pts.astype(np.float32), inst, tok, f"s{seed}", True)


def _trace(out: Sample):
    """Source tag and point index of every output point (from the remission channel)."""
    tag = np.floor(out.points[:, 3]).astype(int)
    idx = np.rint((out.points[:, 3] - tag) * 20000).astype(int)
    return tag, idx


def test_remove_unlabelled_keeps_labelled_points_with_contiguous_ids():
    s = _scan(0)
    r = remove_unlabelled(s)
    assert (r.instance > 0).all() and len(r.points) == int((s.instance > 0).sum())
    assert np.array_equal(np.unique(r.instance), np.arange(1, len(r.tokens) + 1))


def test_frankenfrustum_keeps_labels_and_tokens_aligned_with_points():
    base = remove_unlabelled(_scan(1))
    out = frankenfrustum(base, np.random.default_rng(0))
    tag, idx = _trace(out)
    src_inst = _scan(1).instance[idx]                          # instance of the source point
    # rotation about z: range and height of every point are unchanged
    src = _scan(1).points[idx]
    assert np.allclose(np.hypot(out.points[:, 0], out.points[:, 1]), np.hypot(src[:, 0], src[:, 1]), atol=1e-3)
    assert np.allclose(out.points[:, 2], src[:, 2])
    full = _scan(1)
    for i in range(1, int(out.instance.max()) + 1):
        members = src_inst[out.instance == i]
        assert len(members) and (members == members[0]).all()   # one source instance per output id
        assert np.allclose(out.tokens[i - 1], full.tokens[members[0] - 1])
    assert int(out.instance.max()) > int(base.instance.max())   # copies got fresh ids


def test_frankenfrustum_covers_360_degrees_without_overlap():
    base = remove_unlabelled(_scan(2))
    start, width = azimuth_extent(base.points)
    assert abs(width - 2 * HALF_FOV) < 0.01
    out = frankenfrustum(base, np.random.default_rng(0))
    az = np.arctan2(out.points[:, 1], out.points[:, 0])
    counts = np.histogram(az, bins=36, range=(-np.pi, np.pi))[0]   # 10° bins
    per_bin = len(base.points) / 8                                 # base covers 8 bins of 10°
    assert counts.min() > 0.7 * per_bin                            # every direction covered ...
    assert counts.max() < 1.3 * per_bin                            # ... exactly once (no stacked copies)
    assert abs(len(out.points) - 4.5 * len(base.points)) < 0.02 * len(out.points)  # 360° / 80°


def test_frankenfrustum_mix_draws_copies_from_other_scans():
    pool = [remove_unlabelled(_scan(10 + i, tag=float(i))) for i in range(3)]
    out = frankenfrustum(pool[0], np.random.default_rng(4), pool=pool, mix=True)
    tags = np.floor(out.points[:, 3]).astype(int)
    assert len(set(tags.tolist())) >= 2
    for i in range(1, int(out.instance.max()) + 1):                # an instance never spans scans
        assert len(set(tags[out.instance == i].tolist())) == 1


def test_frankenfrustum_leaves_full_scans_alone_and_augment_preserves_labels():
    full = Sample(_scan(3).points, np.arange(20000) % 5 + 1, None, "full", False)
    assert frankenfrustum(full, np.random.default_rng(0)) is full
    aug = standard_augment(full, np.random.default_rng(1), scale=(2.0, 2.0), translate=0.0)
    assert np.array_equal(aug.instance, full.instance)
    r0 = np.linalg.norm(full.points[:, :3], axis=1)
    assert np.allclose(np.linalg.norm(aug.points[:, :3], axis=1), 2 * r0, rtol=1e-5)


def test_frankenfrustum_on_the_shipped_kitti_sample(samples_dir):
    """The KITTI-like sample's camera frustum spans the camera's horizontal field of view,
    2·atan(W / 2fx) = 2·atan(1242 / 1443.1) ≈ 81.4°; FrankenFrustum of its labelled frustum
    fills all 36 sectors of 10° with ≈ 360 / 81.4 = 4.4× the points."""
    import pytest

    from sal_lite.data import frustum_mask, load_sequence
    from sal_lite.model.data import gt_instances
    seq_dir = samples_dir / "kitti" / "sequences" / "00"
    if not (seq_dir / "velodyne").is_dir():
        pytest.skip(f"{seq_dir} not present")
    frame = load_sequence(seq_dir).frame(0, images=False)
    inst = gt_instances(frame.labels)
    inst[~frustum_mask(frame)] = 0
    base = remove_unlabelled(Sample(frame.points, inst, None, frame.scan_id, True))
    cam = frame.cameras[0]
    fov = 2 * np.arctan(cam.size[0] / (2 * cam.P[0, 0]))
    assert abs(azimuth_extent(base.points)[1] - fov) < np.deg2rad(2)
    out = frankenfrustum(base, np.random.default_rng(0))
    counts = np.histogram(np.arctan2(out.points[:, 1], out.points[:, 0]), bins=36, range=(-np.pi, np.pi))[0]
    assert (counts > 0).all()
    assert abs(len(out.points) / len(base.points) - 2 * np.pi / azimuth_extent(base.points)[1]) < 0.3


def test_prepare_stitches_copies_about_the_sensor_as_the_training_config_says():
    from dataclasses import replace

    from sal_lite.model.presets import CLASSROOM
    from sal_lite.model.train import prepare
    base = _scan(7)
    t = replace(CLASSROOM.train, rot=False, flip=False, scale=(1.0, 1.0), translate=0.0, drop_non_targets=False,
                franken_mix_p=0.0)
    n = int((base.instance > 0).sum())
    rotated = prepare(base, np.random.default_rng(0), [base], t)
    assert abs(len(rotated.points) / n - 4.5) < 0.1                     # 360° / 80° of copies about the sensor
    assert np.hypot(rotated.points[:, 0], rotated.points[:, 1]).min() > 5.0   # each copy keeps its range
    assert len(prepare(base, np.random.default_rng(0), [base], replace(t, franken_p=0.0)).points) == n

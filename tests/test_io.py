"""SemanticKITTI / KITTI I/O: round trips, label encoding, bad input, real-data facts."""
from __future__ import annotations

import numpy as np
import pytest

from sal_lite.data import (Camera, Frame, encode_labels, decode_labels, from_learning,
                           load_kitti_object_frame, load_sequence, project_points, read_bin,
                           read_calib, read_label, to_learning, write_frame, write_rig)
from sal_lite.data.kitti import calib_to_camera, write_lidar_poses
from sal_lite.data.labels import LEARNING_MAP, LEARNING_MAP_INV

P2 = np.array([[721.5377, 0, 609.5593, 44.85728], [0, 721.5377, 172.854, 0.2163791],
               [0, 0, 1, 0.002745884]])
# lidar (x fwd, y left, z up) -> camera (x right, y down, z fwd)
TR = np.array([[0, -1, 0, 0], [0, 0, -1, -0.08], [1, 0, 0, -0.27], [0, 0, 0, 1]], float)


def _frame(rng: np.random.Generator, n: int = 500, size=(64, 32)) -> Frame:
    pts = rng.normal(size=(n, 4)).astype(np.float32)
    sem = rng.choice(list(LEARNING_MAP), n)
    inst = rng.integers(0, 70000 % 65536, n)
    img = rng.integers(0, 256, (size[1], size[0], 3), dtype=np.uint8)
    cam = Camera("image_2", P2, TR, size, img)
    return Frame(pts, encode_labels(sem, inst), [cam], scan_id="000003",
                 meta={"instances": {"1": {"name": "trash bin", "label": 99}}})


def test_round_trip_sequence(tmp_path):
    rng = np.random.default_rng(0)
    frames = [_frame(rng), _frame(rng)]
    frames[1].scan_id = "000004"
    root = tmp_path / "sequences" / "00"
    for f in frames:
        write_frame(root, f)
    write_rig(root, frames[0].cameras)
    poses = np.stack([np.eye(4), np.eye(4)])
    poses[1, :3, 3] = [2.0, 0.5, 0.0]
    write_lidar_poses(root, poses, TR)
    seq = load_sequence(root)
    assert seq.scan_ids == ["000003", "000004"]
    for f in frames:
        g = seq.frame(f.scan_id)
        assert np.array_equal(g.points, f.points)
        assert np.array_equal(g.labels, f.labels)
        assert np.array_equal(g.cameras[0].image, f.cameras[0].image)
        assert np.allclose(g.cameras[0].P, P2) and np.allclose(g.cameras[0].T_cam_lidar, TR)
        assert g.meta == f.meta
    assert np.allclose(seq.poses_lidar, poses, atol=1e-9)


def test_multi_camera_round_trip(tmp_path):
    rng = np.random.default_rng(1)
    f = _frame(rng)
    f.cameras.append(Camera("CAM_BACK", P2, TR, (64, 32), rng.integers(0, 256, (32, 64, 3), dtype=np.uint8)))
    root = tmp_path / "seq"
    write_frame(root, f)
    write_rig(root, f.cameras)
    g = load_sequence(root).frame(0)
    assert [c.name for c in g.cameras] == ["image_2", "CAM_BACK"]
    assert np.array_equal(g.cameras[1].image, f.cameras[1].image)


def test_labels_encode_decode_exact():
    rng = np.random.default_rng(2)
    sem = rng.integers(0, 1 << 16, 1000)
    inst = rng.integers(0, 1 << 16, 1000)
    s, i = decode_labels(encode_labels(sem, inst))
    assert np.array_equal(s, sem) and np.array_equal(i, inst)
    assert encode_labels(np.array([10]), np.array([3]))[0] == (3 << 16) | 10


def test_learning_map_round_trip():
    learning = to_learning(np.array(list(LEARNING_MAP_INV.values())))
    assert learning.tolist() == list(LEARNING_MAP_INV.keys())
    assert from_learning(np.arange(20)).tolist() == list(LEARNING_MAP_INV.values())
    assert to_learning(np.array([252, 60, 99])).tolist() == [1, 9, 0]  # moving-car, lane-marking, other-object


def test_truncated_bin(tmp_path):
    p = tmp_path / "000000.bin"
    p.write_bytes(np.zeros(4 * 10 + 3, np.float32).tobytes())
    with pytest.raises(ValueError, match=r"000000\.bin.*not a multiple of 16"):
        read_bin(p)


def test_nan_points(tmp_path):
    p = tmp_path / "x.bin"
    pts = np.zeros((5, 4), np.float32)
    pts[2, 1] = np.nan
    pts.tofile(p)
    with pytest.raises(ValueError, match=r"x\.bin: 1 of 5 points contain NaN"):
        read_bin(p)


def test_label_wrong_length(tmp_path):
    p = tmp_path / "000000.label"
    np.zeros(7, np.uint32).tofile(p)
    with pytest.raises(ValueError, match=r"000000\.label: 7 labels, expected 9"):
        read_label(p, 9)


def test_label_id_outside_map():
    with pytest.raises(ValueError, match=r"scan 5: label ids \[7\]"):
        to_learning(np.array([10, 7]), source="scan 5")


@pytest.mark.parametrize("drop", ["P2", "Tr"])
def test_calib_missing_key(tmp_path, drop):
    p = tmp_path / "calib.txt"
    lines = [f"P{i}: " + " ".join(["1"] * 12) for i in range(4)] + ["Tr: " + " ".join(["0"] * 12)]
    p.write_text("\n".join(l for l in lines if not l.startswith(drop + ":")))
    with pytest.raises(ValueError, match=rf"calib\.txt: calibration key '{drop}'"):
        calib_to_camera(read_calib(p), p, (10, 10))


def test_image_wrong_size(tmp_path):
    rng = np.random.default_rng(3)
    f = _frame(rng)
    root = tmp_path / "seq"
    write_frame(root, f)
    write_rig(root, f.cameras)
    f2 = _frame(rng, size=(40, 32))
    f2.scan_id = "000009"
    write_frame(root, f2)
    seq = load_sequence(root)
    with pytest.raises(ValueError, match=r"image_2/000009\.png: image is 40x32, expected 64x32"):
        seq.frame("000009")


def test_projection_matches_hand_computation():
    cam = Camera("c", P2, TR, (1242, 375))
    xyz = np.array([[10.0, 1.0, -1.0], [-5.0, 0.0, 0.0]])       # ahead-left-below, behind
    pr = project_points(xyz, cam)
    c = TR[:3, :3] @ xyz[0] + TR[:3, 3]
    h = P2[:, :3] @ c + P2[:, 3]
    assert np.allclose(pr.uv[0], h[:2] / h[2])
    assert pr.depth[0] == pytest.approx(c[2])
    assert pr.valid.tolist() == [True, False]


# ---------------------------------------------------------------- real KITTI frame facts
def test_real_kitti_all_points_project_into_image(real_dir):
    frame, _ = load_kitti_object_frame(real_dir / "kitti_000008")
    assert len(frame.points) == 17238
    assert project_points(frame.xyz, frame.cameras[0]).valid.all()


def test_real_kitti_car_points_inside_2d_boxes(real_dir):
    frame, objs = load_kitti_object_frame(real_dir / "kitti_000008")
    cam = frame.cameras[0]
    pr = project_points(frame.xyz, cam)
    xyz_cam = frame.xyz @ cam.T_cam_lidar[:3, :3].T + cam.T_cam_lidar[:3, 3]
    cars = [o for o in objs if o.type == "Car"]
    assert len(cars) == 6
    for o in cars:
        inside = o.contains(xyz_cam)
        assert inside.sum() > 20
        u, v = pr.uv[inside].T
        x1, y1, x2, y2 = o.box2d
        frac = np.mean((u >= x1) & (u <= x2) & (v >= y1) & (v <= y2))
        assert frac >= 0.95, (o.box2d, frac)

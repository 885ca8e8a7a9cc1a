"""Plausibility checks of input data (``sal_lite.data.checks``): the shipped samples pass
silently; each silent-wrong-result case of issue 14 is caught with a message naming the file."""
from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

from sal_lite.data import Camera, load_sequence
from sal_lite.data.checks import (check_camera_geometry, check_points, check_projection, check_rigid,
                                  check_sequence, check_transform, projected_fraction)


@pytest.fixture(params=["kitti", "nuscenes"])
def seq(request, samples_dir):
    root = samples_dir / request.param / "sequences" / "00"
    if not (root / "velodyne").is_dir():
        pytest.skip(f"sample not found at {root}")
    return load_sequence(root)


def test_shipped_samples_pass_silently(seq):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_sequence(seq)
        for sid in seq.scan_ids:
            check_points(seq.frame(sid, images=False, labels=False).points, sid)


def test_raw_intensities_and_far_points_are_refused(seq):
    pts = seq.frame(0, images=False, labels=False).points.copy()
    raw = pts.copy()
    raw[:, 3] *= 255
    with pytest.raises(ValueError, match=r"x\.bin: expected remission .* in \[0, 1\].*divide column 4 by 255"):
        check_points(raw, "x.bin")
    raw[:, 3] = -pts[:, 3] - 0.1
    with pytest.raises(ValueError, match="remission"):
        check_points(raw, "x.bin")
    far = pts.copy()
    far[7, 1] = 1e30
    with pytest.raises(ValueError, match=r"x\.bin: expected points within 1000 m.*got 1 of"):
        check_points(far, "x.bin")
    far[7, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        check_points(far, "x.bin")


@pytest.mark.parametrize("scale", [0.5, 0.8, 1.25, 2.0])
def test_images_of_another_size_than_the_calibration_are_refused(seq, scale):
    cam = seq.cameras[0]
    w, h = round(cam.width * scale), round(cam.height * scale)
    bad = Camera(cam.name, cam.P, cam.T_cam_lidar, (w, h))
    with pytest.raises(ValueError, match=rf"image_dir: expected images of about .* got {w}x{h}"):
        check_camera_geometry(bad, "image_dir")


def test_inverted_transform_is_refused_and_the_true_one_projects_more(seq):
    pts = seq.frame(0, images=False, labels=False).points
    inv = [Camera(c.name, c.P, np.linalg.inv(c.T_cam_lidar), c.size) for c in seq.cameras]
    near = pts[np.linalg.norm(pts[:, :3], axis=1) < 80, :3]
    assert projected_fraction(near, seq.cameras) > 1.5 * projected_fraction(near, inv)
    with pytest.raises(ValueError, match=r"calib: expected lidar->camera transforms.*give the inverse"):
        check_transform(pts, inv, "calib")
    check_transform(pts, seq.cameras, "calib")


def test_no_point_in_view_warns(seq):
    up = np.zeros((200, 4), np.float32)
    up[:, 2] = np.linspace(1.0, 79.0, 200)            # straight above the rig: in no camera
    with pytest.warns(UserWarning, match="none of 200 points .* projects into any camera"):
        check_transform(up, seq.cameras, "calib")


def test_real_sensors_pass_and_their_inverse_is_caught(real_dir):
    """KITTI object frame 000008 and two raw KITTI scans pass; its inverted Tr is refused;
    raw nuScenes intensities (0-255) are refused, divided by 255 they pass."""
    import glob
    import pickle

    from sal_lite.data import load_kitti_object_frame
    frame, _ = load_kitti_object_frame(real_dir / "kitti_000008")
    check_points(frame.points, "kitti_000008")
    for cam in frame.cameras:
        check_camera_geometry(cam, "kitti_000008")
    check_transform(frame.points, frame.cameras, "kitti_000008")
    inv = [Camera(c.name, c.P, np.linalg.inv(c.T_cam_lidar), c.size) for c in frame.cameras]
    with pytest.raises(ValueError, match="give the inverse"):
        check_transform(frame.points, inv, "kitti_000008")
    for f in sorted((real_dir / "kitti_raw_scans").glob("*.bin")):
        check_points(np.fromfile(f, np.float32).reshape(-1, 4), str(f))
    nus = real_dir / "nuscenes_mini_sample"
    pts = np.fromfile(glob.glob(str(nus / "*LIDAR_TOP*.pcd.bin"))[0], np.float32).reshape(-1, 5)[:, :4]
    with pytest.raises(ValueError, match=r"got 0 \.\. 255; raw 0-255 intensities"):
        check_points(pts, "nuscenes")
    pts[:, 3] /= 255
    check_points(pts, "nuscenes")
    info = pickle.loads(Path(glob.glob(str(nus / "*.pkl"))[0]).read_bytes())["data_list"][0]
    cams = [Camera(n, np.c_[np.array(c["cam2img"])[:3, :3], np.zeros(3)], np.array(c["lidar2cam"]), (1600, 900))
            for n, c in info["images"].items()]
    check_transform(pts, cams, "nuscenes")
    assert projected_fraction(pts[:, :3], cams) == pytest.approx(20206 / 34688, abs=0.01)   # README fact


def test_projection_and_rigid_transform_checks(seq):
    """The samples' P and T pass; all-zero, singular, scaled or NaN matrices are refused, naming ``where``."""
    for cam in seq.cameras:
        check_projection(cam.P, "P")
        check_rigid(cam.T_cam_lidar, "T")
    with pytest.raises(ValueError, match=r"calib: expected a projection .* all zeros"):
        check_projection(np.zeros((3, 4)), "calib")
    with pytest.raises(ValueError, match="NaN"):
        check_projection(np.full((3, 4), np.nan), "calib")
    T = seq.cameras[0].T_cam_lidar.copy()
    with pytest.raises(ValueError, match=r"poses\.txt:3: expected a rigid transform .*not a rotation"):
        check_rigid(np.diag([2.0, 2.0, 2.0, 1.0]) @ T, "poses.txt:3")
    with pytest.raises(ValueError, match="all zeros"):
        check_rigid(np.zeros((3, 4)), "Tr")
    T[0, 3] = np.inf
    with pytest.raises(ValueError, match="NaN or inf"):
        check_rigid(T, "Tr")

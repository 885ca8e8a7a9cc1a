"""Tests of the data tour (sal_lite.data.tour): summary numbers, pixel shift, the figure CLI."""
from __future__ import annotations

import argparse
from collections import Counter

import cv2
import numpy as np
import pytest

from sal_lite.data import Camera, Frame, load_sequence
from sal_lite.commands import tour as tour_cmd
from sal_lite.data import tour
from sal_lite.data.labels import encode_labels
from sal_lite.data.synth import generate_sequence, render_frame

K = np.array([[700.0, 0, 320, 0], [0, 700.0, 240, 0], [0, 0, 1, 0]])
T_FRONT = np.array([[0, -1, 0, 0], [0, 0, -1, 0], [1, 0, 0, 0], [0, 0, 0, 1.0]])   # lidar -> camera axes


def _rot_x(deg: float) -> np.ndarray:
    a = np.deg2rad(deg)
    T = np.eye(4)
    T[1:3, 1:3] = [[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]
    return T


def test_pixel_shift_hand_derived():
    # points on the optical axis (lidar x) at 5..50 m; a rotation θ about the camera x axis moves
    # them by exactly f·tan(θ) pixels, whatever their depth
    xyz = np.c_[np.linspace(5, 50, 20), np.zeros(20), np.zeros(20)]
    a = Camera("c", K, T_FRONT, (640, 480))
    b = Camera("c", K, _rot_x(1.5) @ T_FRONT, (640, 480))
    sh = tour.pixel_shift(xyz, a, b)
    assert sh["n"] == 20
    assert sh["median"] == pytest.approx(700 * np.tan(np.deg2rad(1.5)), rel=1e-9)
    assert sh["mean"] == pytest.approx(sh["median"], rel=1e-9)


def test_scan_summary_matches_brute_force():
    rng = np.random.default_rng(0)
    xyz = np.c_[rng.uniform(-20, 20, (500, 2)), rng.uniform(-1, 2, 500)]
    sem = rng.choice([40, 48, 10, 99], 500)
    inst = np.where(sem == 10, 7, np.where(sem == 99, 9, 0))
    frame = Frame(np.c_[xyz, np.zeros(500)], encode_labels(sem, inst), [Camera("c", K, T_FRONT, (640, 480))],
                  meta={"instances": {"7": {"name": "car", "label": 10}, "9": {"name": "bench", "label": 99}}})
    s = tour.scan_summary(frame)
    assert s["points"] == 500
    names = {40: "road", 48: "sidewalk", 10: "car", 99: "other-object"}
    assert s["classes"] == {f"{k} {names[k]}": c for k, c in sorted(Counter(sem.tolist()).items())}
    in_view = 0
    for p in xyz:   # brute force: in front and inside the 640x480 image
        c = T_FRONT[:3, :3] @ p
        if c[2] > 0.1:
            u, v = 700 * c[0] / c[2] + 320, 700 * c[1] / c[2] + 240
            in_view += (0 <= u < 640) and (0 <= v < 480)
    assert s["frustum_fraction"] == pytest.approx(in_view / 500)
    assert s["instances"] == 2 and s["instance_names"] == {"bench": 1, "car": 1}


def test_true_camera_needs_synthetic_meta():
    frame = Frame(np.zeros((3, 4)), cameras=[Camera("c", K, T_FRONT, (640, 480))])
    with pytest.raises(KeyError, match="T_cam_lidar_true"):
        tour.true_camera(frame)
    f = render_frame("kitti", 0, 0, calib_rot_deg=2.0, azimuth_steps=128, image_scale=0.2)
    assert not np.allclose(tour.true_camera(f).T_cam_lidar, f.cameras[0].T_cam_lidar)


@pytest.mark.parametrize("rig,n_figs", [("kitti", 6), ("nuscenes", 7)])
def test_tour_cli_writes_figures(tmp_path, rig, n_figs, capsys):
    root = generate_sequence(tmp_path / "data", rig, 1, seed=1, azimuth_steps=128, image_scale=0.25,
                             calib_rot_deg=1.0)
    p = argparse.ArgumentParser()
    tour_cmd.add_arguments(p)
    assert tour_cmd.run(p.parse_args(["--data", str(root), "--scan", "0", "--out", str(tmp_path / "fig")])) == 0
    pngs = sorted((tmp_path / "fig").glob("*.png"))
    assert len(pngs) == n_figs
    img = cv2.imread(str(tmp_path / "fig" / "bev.png"))
    assert img.shape[0] > 300 and img.std() > 10          # a real figure, not a blank canvas
    n = len(np.fromfile(root / "velodyne" / "000000.bin", np.float32)) // 4
    assert f"{n} points" in capsys.readouterr().out


def _unlabelled_copy(tmp_path, rig: str, columns: int = 4):
    """A generated sequence with labels, meta and gt2d removed (and, for columns > 4, the scans
    rewritten with extra zero columns and a layout.json)."""
    import shutil

    from sal_lite.data.kitti import write_layout
    root = generate_sequence(tmp_path / "data", rig, 1, seed=1, azimuth_steps=128, image_scale=0.25)
    for d in ("labels", "meta", "gt2d"):
        shutil.rmtree(root / d, ignore_errors=True)
    if columns > 4:
        f = root / "velodyne" / "000000.bin"
        pts = np.fromfile(f, np.float32).reshape(-1, 4)
        np.c_[pts, np.zeros((len(pts), columns - 4), np.float32)].tofile(f)
        write_layout(root, columns)
    return root


@pytest.mark.parametrize("rig,n_figs", [("kitti", 3), ("nuscenes", 4)])
def test_tour_on_unlabelled_scan(tmp_path, rig, n_figs, capsys):
    """Unlabelled scans: image, BEV by height, depth overlay (+ camera ring); no class legend."""
    root = _unlabelled_copy(tmp_path, rig, columns=5)
    p = argparse.ArgumentParser()
    tour_cmd.add_arguments(p)
    assert tour_cmd.run(p.parse_args(["--data", str(root), "--out", str(tmp_path / "fig")])) == 0
    names = sorted(q.stem for q in (tmp_path / "fig").glob("*.png"))
    assert names == sorted(["image", "bev", "depth_overlay"] + (["camera_ring"] if rig == "nuscenes" else []))
    assert len(names) == n_figs and "no labels" in capsys.readouterr().out
    frame = load_sequence(root).frame(0)
    s = tour.scan_summary(frame)
    assert s["labelled"] is False and s["classes"] == {} and s["instances"] == 0 and s["points"] > 1000


def test_bev_unlabelled_has_colourbar_not_legend():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sal_lite import viz
    f = render_frame("kitti", 0, 0, azimuth_steps=128, image_scale=0.2)
    g = Frame(f.points, cameras=f.cameras)
    ax = viz.data.bev(g)
    assert ax.get_legend() is None and len(ax.figure.axes) == 2          # the plot and its colour bar
    assert ax.figure.axes[1].get_ylabel() == "height z (m)" and ax.get_xlabel() == "x forward (m)"
    ax2 = viz.data.bev(f)
    assert ax2.get_legend() is not None                                  # labelled: legend of classes
    ax3 = viz.lidar.bev(g.xyz)
    assert ax3.get_xlabel() == ax.get_xlabel() == "x forward (m)" and len(ax3.figure.axes) == 2   # one BEV convention
    with pytest.raises(ValueError, match="has no labels: panoptic_overlay needs labels"):
        viz.data.panoptic_overlay(g)
    plt.close("all")


def test_tour_scan_out_of_range(tmp_path):
    root = generate_sequence(tmp_path / "data", "kitti", 1, seed=1, azimuth_steps=128, image_scale=0.25)
    p = argparse.ArgumentParser()
    tour_cmd.add_arguments(p)
    with pytest.raises(IndexError, match=r"scan index 99 out of range; the sequence has 1 scans"):
        tour_cmd.run(p.parse_args(["--data", str(root), "--scan", "99", "--out", str(tmp_path / "fig")]))

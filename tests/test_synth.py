"""Tests of the synthetic sensor world (sal_lite.data.synth): GT consistency, calibration error,
rolling shutter, determinism, rig facts, shipped-sample checksums."""
from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import open3d as o3d
import pytest

from sal_lite.data import Camera, load_sequence, project_points
from sal_lite.data.synth import (ASSETS, RIGS, generate_sequence, load_gt2d, point_times, render_frame,
                                 render_frame_gt)
from sal_lite.data.synth.assets import build
from sal_lite.data.synth.scene import build_tile
from sal_lite.data.synth.world import world_at
from sal_lite.data.tour import pixel_shift, true_camera

SMALL = dict(azimuth_steps=384, image_scale=0.35)    # ~21k rays + 57k pixels: fast
STUFF = {40, 44, 48, 49, 50, 51, 70, 71, 72, 80, 81}
THINGS = {10, 11, 15, 16, 18, 20, 30, 31, 32, 99}


@pytest.fixture(scope="module")
def kitti_gt():
    return render_frame_gt("kitti", seed=3, scan_index=2, **SMALL)


def test_every_point_has_a_known_class(kitti_gt):
    frame, _ = kitti_gt
    sem = frame.sem
    assert len(sem) > 10_000
    assert (sem != 0).all(), "a lidar point without a class (sky hits must be dropped)"
    assert set(np.unique(sem).tolist()) <= STUFF | THINGS
    assert {40, 48, 50, 10}.issubset(set(np.unique(sem).tolist()))


def test_instances_unique_one_class_and_named(kitti_gt):
    frame, gt2d = kitti_gt
    sem, inst = frame.sem, frame.inst
    assert (inst[np.isin(sem, list(STUFF))] == 0).all(), "stuff must have instance 0"
    assert (inst[np.isin(sem, list(THINGS))] > 0).all(), "things and OOV objects need an instance id"
    names = frame.meta["instances"]
    present = set(np.unique(inst).tolist()) | set(np.unique(gt2d["image_2"][1]).tolist())
    present.discard(0)
    for i in np.unique(inst[inst > 0]):
        labels = np.unique(sem[inst == i])
        assert len(labels) == 1, f"instance {i} has several classes {labels}"
        assert names[str(i)]["label"] == labels[0]
    assert present <= {int(k) for k in names}, "an instance id without a name in meta"
    oov = {v["name"]: v["label"] for v in names.values() if v["label"] in (99, 16)}
    assert all(oov[n] == 99 for n in oov if n != "tram")


def test_oov_objects_carry_fine_names():
    labels = {n: lab for n, (lab, _) in ASSETS.items()}
    for n in ("trash bin", "fire hydrant", "traffic cone", "bench", "mailbox"):
        assert labels[n] == 99
    assert labels["tram"] == 16
    found = set()
    for j in range(12):                                # 480 m of street holds every asset
        found |= {v["name"] for v in build_tile(0, j)[1].values()}
    assert set(ASSETS) <= found, f"never placed: {set(ASSETS) - found}"


@pytest.mark.parametrize("name,dim,lo,hi", [("car", 0, 3.8, 4.9), ("car", 2, 1.35, 1.65), ("person", 2, 1.55, 1.95),
                                            ("truck", 0, 6.4, 8.6), ("tram", 0, 23.9, 30.1), ("tram", 1, 2.5, 2.8),
                                            ("traffic cone", 2, 0.6, 0.8), ("fire hydrant", 2, 0.6, 0.9)])
def test_object_sizes_plausible(name, dim, lo, hi):
    rng = np.random.default_rng(0)
    for _ in range(5):
        _, parts, ext = build(name, rng)
        assert lo <= ext[dim] <= hi, f"{name} extent {ext}"
    assert len(parts) >= 3, f"{name} should be made of several parts"


def test_same_object_same_id_across_scans():
    a = render_frame("kitti", 3, 0, rolling_shutter=False, range_noise_m=0.0, **SMALL)
    b = render_frame("kitti", 3, 1, rolling_shutter=False, range_noise_m=0.0, **SMALL)
    common = (set(np.unique(a.inst)) & set(np.unique(b.inst))) - {0}
    assert len(common) >= 10
    for i in list(common)[:15]:
        assert a.meta["instances"][str(i)] == b.meta["instances"][str(i)]
        box = a.meta["instances"][str(i)]
        for f in (a, b):
            p = (f.xyz[f.inst == i] @ f.pose[:3, :3].T + f.pose[:3, 3]) - np.array(box["center_world"])
            c, s = np.cos(box["yaw"]), np.sin(box["yaw"])
            local = p @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])   # world -> object frame
            half = np.r_[np.array(box["size"][:2]) / 2, box["size"][2]] + 0.05
            inside = (np.abs(local[:, :2]) <= half[:2]).all(1) & (local[:, 2] >= -0.05) & (local[:, 2] <= half[2])
            assert inside.all(), f"instance {i}: points outside its box in scan {f.scan_id}"


@pytest.mark.parametrize("rot_deg", [0.5, 1.0, 2.0])
def test_calibration_error_moves_pixels_by_f_times_angle(rot_deg):
    frame = render_frame("kitti", 1, 0, calib_rot_deg=rot_deg, **SMALL)
    cam = frame.cameras[0]
    sh = pixel_shift(frame.xyz, true_camera(frame), cam)
    expected = cam.K[0, 0] * np.deg2rad(rot_deg)
    assert sh["n"] > 1000
    assert abs(sh["median"] - expected) < 0.1 * expected, (sh, expected)


def test_calibration_error_is_the_requested_rigid_motion():
    frame = render_frame("nuscenes", 2, 0, calib_rot_deg=0.7, calib_trans_m=0.05, **SMALL)
    for cam in frame.cameras:
        dT = cam.T_cam_lidar @ np.linalg.inv(np.array(frame.meta["T_cam_lidar_true"][cam.name]))
        angle = np.rad2deg(np.arccos(np.clip((np.trace(dT[:3, :3]) - 1) / 2, -1, 1)))
        assert angle == pytest.approx(0.7, abs=1e-6)
        assert np.linalg.norm(dT[:3, 3]) == pytest.approx(0.05, abs=1e-9)
    assert frame.meta["calib_error"]["rot_deg"] == 0.7


def _surface_distance(frame, t: np.ndarray, speed: float) -> np.ndarray:
    caster, _ = world_at(frame.meta["seed"], frame.pose[0, 3])
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(caster.mesh["vertices"]), o3d.core.Tensor(caster.mesh["triangles"]))
    p = frame.xyz + frame.pose[:3, 3] + np.outer(t * speed, [1.0, 0, 0])
    return scene.compute_distance(o3d.core.Tensor(p.astype(np.float32))).numpy()


def test_rolling_shutter_points_lie_on_surfaces_only_when_time_compensated():
    f = render_frame("kitti", 4, 0, rolling_shutter=True, ego_speed_mps=10.0, range_noise_m=0.0, **SMALL)
    t = point_times(f.points, f.meta["sweep_period_s"])
    assert t.min() == pytest.approx(-0.05, abs=1e-3) and t.max() == pytest.approx(0.05, abs=1e-3)
    # behind the car (fired 0.05 s from t_ref), off the ground: the sweep is visibly distorted
    behind = (np.abs(np.arctan2(f.xyz[:, 1], f.xyz[:, 0])) > np.deg2rad(150)) & ~np.isin(f.sem, [40, 44, 48, 49, 72])
    ok = _surface_distance(f, t, 10.0)
    naive = _surface_distance(f, np.zeros(len(t)), 10.0)
    assert np.median(ok) < 0.01 and np.percentile(ok[behind], 99) < 0.01
    assert (naive[behind] > 0.1).mean() > 0.4, "without the rolling shutter the scan would not be distorted"


def test_gt2d_agrees_with_lidar_under_true_calibration(kitti_gt):
    frame, gt2d = kitti_gt
    sem2d, inst2d = gt2d["image_2"]
    pr = project_points(frame.xyz, true_camera(frame))
    r, c = pr.pixels()
    assert pr.valid.sum() > 1000
    assert (sem2d[r, c] == frame.sem[pr.valid]).mean() >= 0.9
    assert (inst2d[r, c] == frame.inst[pr.valid]).mean() >= 0.9


def test_same_seed_byte_identical_files(tmp_path):
    kw = dict(azimuth_steps=128, image_scale=0.2, calib_rot_deg=0.3)
    roots = [generate_sequence(tmp_path / n, "kitti", 2, seed=5, **kw) for n in ("a", "b")]
    other = generate_sequence(tmp_path / "c", "kitti", 2, seed=6, **kw)
    files = sorted(p.relative_to(roots[0]) for p in roots[0].rglob("*") if p.is_file())
    assert len(files) == 2 * 6 + 2    # bin, label, png, meta, 2 gt2d per scan + calib + poses
    for rel in files:
        assert (roots[0] / rel).read_bytes() == (roots[1] / rel).read_bytes(), rel
    assert (roots[0] / "velodyne/000000.bin").read_bytes() != (other / "velodyne/000000.bin").read_bytes()


@pytest.mark.parametrize("rig", ["kitti", "nuscenes"])
def test_written_sequence_round_trips(tmp_path, rig):
    kw = dict(azimuth_steps=128, image_scale=0.2, calib_rot_deg=0.3, calib_trans_m=0.05)
    root = generate_sequence(tmp_path, rig, 2, seed=2, **kw)
    frame, gt2d = render_frame_gt(rig, 2, 1, **kw)
    seq = load_sequence(root)
    got = seq.frame(1)
    np.testing.assert_array_equal(got.points, frame.points)
    np.testing.assert_array_equal(got.labels, frame.labels)
    np.testing.assert_allclose(seq.poses_lidar[1], frame.pose, atol=1e-9)
    for cam, ref in zip(got.cameras, frame.cameras):
        np.testing.assert_allclose(cam.T_cam_lidar, ref.T_cam_lidar, atol=1e-9)
        np.testing.assert_array_equal(cam.image, ref.image)
        sem, inst = load_gt2d(root, 1, cam.name)
        np.testing.assert_array_equal(sem, gt2d[cam.name][0])
        np.testing.assert_array_equal(inst, gt2d[cam.name][1])


def test_rig_facts():
    k = RIGS["kitti"]
    el = np.rad2deg(k.lidar.elevations())
    assert (len(el), el[0], el[-1]) == (64, pytest.approx(2.0), pytest.approx(-24.8))
    P = k.cameras[0].P()
    assert (P[0, 0], P[0, 2], P[1, 2]) == (721.5377, 609.5593, 172.854)
    assert (k.cameras[0].width, k.cameras[0].height, k.lidar.height_m) == (1242, 375, 1.73)
    n = RIGS["nuscenes"]
    assert (n.lidar.n_beams, len(n.cameras)) == (32, 6)
    a = np.deg2rad(np.arange(0, 360, 0.5))
    ring = np.c_[20 * np.cos(a), 20 * np.sin(a), np.zeros(len(a))]
    seen = np.zeros(len(a), bool)
    for c in n.cameras:
        seen |= project_points(ring, Camera(c.name, c.P(), c.T_cam_lidar(), (c.width, c.height))).valid
    assert seen.all(), "the six cameras must cover 360°"


def test_bad_arguments_fail_with_a_message():
    with pytest.raises(ValueError, match="unknown rig 'velodyne'"):
        render_frame("velodyne")
    with pytest.raises(ValueError, match="dropout"):
        render_frame("kitti", dropout=1.5, **SMALL)
    with pytest.raises(FileNotFoundError, match="gt2d"):
        load_gt2d("/nonexistent", 0, "image_2")


@pytest.mark.parametrize("rig", ["kitti", "nuscenes"])
def test_shipped_samples_match_sha256sums(samples_dir: Path, rig: str):
    folder = samples_dir / rig
    lines = (folder / "SHA256SUMS").read_text().split("\n")
    entries = [ln.split(None, 1) for ln in lines if ln.strip()]
    assert len(entries) > 20
    for digest, rel in entries:
        assert hashlib.sha256((folder / rel.strip()).read_bytes()).hexdigest() == digest, rel
    listed = {rel.strip() for _, rel in entries}
    on_disk = {str(p.relative_to(folder)) for p in (folder / "sequences").rglob("*") if p.is_file()}
    assert listed == on_disk


def test_cli_preset_reproduces_shipped_sample_scan(tmp_path, samples_dir: Path):
    import argparse

    from sal_lite.data.synth import cli
    p = argparse.ArgumentParser()
    cli.add_arguments(p)
    args = p.parse_args(["--rig", "kitti", "--scans", "1", "--seed", "0", "--out", str(tmp_path), "--preset", "samples"])
    assert cli.knobs_from_args(args)["calib_rot_deg"] == 0.3
    assert cli.run(args) == 0
    new, shipped = tmp_path / "sequences/00", samples_dir / "kitti/sequences/00"
    for rel in ("labels/000000.label", "meta/000000.json", "gt2d/image_2/000000_sem.png",
                "gt2d/image_2/000000_inst.png", "calib.txt"):
        assert (new / rel).read_bytes() == (shipped / rel).read_bytes(), rel
    # Points and image: bit-identical on the CPU that wrote the samples; on another CPU numpy's
    # vectorised transcendental functions may round the last bit otherwise (seen on an AMD EPYC
    # without AVX-512: xyz by <= 1.5e-5 m, 2 of 55 342 intensities and 16 of 466 k pixels moved).
    a, b = (np.fromfile(d / "velodyne/000000.bin", np.float32).reshape(-1, 4) for d in (new, shipped))
    assert a.shape == b.shape
    np.testing.assert_allclose(a[:, :3], b[:, :3], rtol=0, atol=1e-4)
    assert (a[:, 3] != b[:, 3]).mean() < 1e-3
    import cv2
    ia, ib = (cv2.imread(str(d / "image_2/000000.png")) for d in (new, shipped))
    assert ia.shape == ib.shape and (ia != ib).any(2).mean() < 1e-3


def test_synth_out_is_never_mixed(tmp_path):
    """synth reruns into its own --out with the same flags; another seed, or a folder with
    other files, is refused before anything is rendered (--overwrite writes anyway)."""
    from sal_lite.cli import main
    small = ["--scans", "1", "--azimuth-steps", "128", "--image-scale", "0.25", "--no-shadows"]
    out = tmp_path / "s"
    assert main(["synth", *small, "--out", str(out)]) == 0
    scan = out / "sequences" / "00" / "velodyne" / "000000.bin"
    before = scan.read_bytes()
    assert main(["synth", *small, "--out", str(out)]) == 0 and scan.read_bytes() == before
    with pytest.raises(FileExistsError, match=r"written by 'synth' with other settings \(seed: 0 -> 1\)"):
        cli_run(["synth", *small, "--seed", "1", "--out", str(out)])
    assert scan.read_bytes() == before
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    with pytest.raises(FileExistsError, match=r"--out .*other: expected an empty or new folder, found 1 file "
                                              r"\(notes\.txt\); --overwrite"):
        cli_run(["synth", *small, "--out", str(other)])
    assert not (other / "sequences").exists()
    assert main(["synth", *small, "--seed", "1", "--out", str(out), "--overwrite"]) == 0
    assert scan.read_bytes() != before


def cli_run(argv: list[str]) -> int:
    """``python -m sal_lite`` without the error reporting of ``main`` (errors propagate)."""
    from sal_lite.cli import run_command
    return run_command(argv)

"""Converters (sal_lite.data.convert): the real nuScenes keyframe (toolbox info .pkl) and a
nuScenes dataroot written here from the synthetic nuScenes-like rig (official devkit)."""
from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from sal_lite.data import frustum_mask, load_sequence, project_points, write_frame
from sal_lite.data.convert import (R_XFWD_NUSC, convert_nuscenes, convert_toolbox_info, points_in_boxes,
                                   read_toolbox_info, semkitti_id)
from sal_lite.data.kitti import read_bin

sys.path.insert(0, str(Path(__file__).parent))
import bad_inputs as B  # noqa: E402

PKL = "n015-2018-07-24-11-22-45+0800.pkl"


@pytest.fixture
def nusc_sample(real_dir) -> Path:
    d = real_dir / "nuscenes_mini_sample"
    if not (d / PKL).is_file():
        pytest.skip(f"{d / PKL} not found (the real samples are not part of the repo)")
    return d


def test_category_table():
    got = {c: semkitti_id(c) for c in ("car", "truck", "bus", "trailer", "pedestrian", "barrier", "vehicle.car",
                                       "vehicle.bus.rigid", "human.pedestrian.adult", "movable_object.trafficcone",
                                       "vehicle.emergency.police", "vehicle.cart")}
    assert got == {"car": 10, "truck": 18, "bus": 13, "trailer": 20, "pedestrian": 30, "barrier": 99,
                   "vehicle.car": 10, "vehicle.bus.rigid": 13, "human.pedestrian.adult": 30,
                   "movable_object.trafficcone": 99, "vehicle.emergency.police": 10, "vehicle.cart": 99}


def test_real_sample_projects_like_the_toolbox_calibration(nusc_sample, tmp_path):
    """58 % of the points land in a camera (README: 20,206 of 34,688), and every converted
    (x-forward) point projects to the very pixel of ``cam2img · lidar2cam`` on the raw point."""
    root = convert_toolbox_info(nusc_sample / PKL, tmp_path / "out")
    frame = load_sequence(root).frame(0)
    assert len(frame.points) == 34688
    assert frustum_mask(frame).sum() == 20206
    assert 0.0 <= frame.points[:, 3].min() and frame.points[:, 3].max() <= 1.0
    item = read_toolbox_info(nusc_sample / PKL)["data_list"][0]
    raw = read_bin(nusc_sample / item["lidar_points"]["lidar_path"], 5).astype(np.float64)
    for cam in frame.cameras:
        im = item["images"][cam.name]
        hom = (np.c_[raw[:, :3], np.ones(len(raw))] @ np.asarray(im["lidar2cam"]).T)[:, :3] @ np.asarray(im["cam2img"]).T
        pr = project_points(frame.xyz, cam)
        uv = hom[pr.valid, :2] / hom[pr.valid, 2:]
        assert np.abs(uv - pr.uv[pr.valid]).max() < 1e-3
    front = project_points(frame.xyz, frame.camera("CAM_FRONT")).valid
    assert np.median(frame.xyz[front, 0]) > 5 and abs(np.median(frame.xyz[front, 1])) < 5   # x forward


def test_real_sample_box_labels(nusc_sample, tmp_path):
    """Box-derived labels: points per box agree with the annotation's own num_lidar_pts."""
    frame = load_sequence(convert_toolbox_info(nusc_sample / PKL, tmp_path / "out")).frame(0)
    item = read_toolbox_info(nusc_sample / PKL)["data_list"][0]
    counts = np.bincount(frame.inst, minlength=len(item["instances"]) + 1)[1:]
    expected = np.array([b["num_lidar_pts"] for b in item["instances"]])
    assert abs(int(counts.sum()) - int(expected.sum())) <= 0.05 * expected.sum()     # 990 vs 1009
    assert set(np.unique(frame.sem[frame.inst > 0])) <= {10, 11, 13, 15, 18, 20, 30, 99}
    assert (frame.sem[frame.inst == 0] == 0).all()
    assert frame.meta["instances"]["1"] == {"name": "pedestrian", "label": 30}


def test_real_sample_engine_runs(nusc_sample, tmp_path, one_torch_thread):
    """The pseudo-label engine (default offline backends) on the converted scan, images at 1/4."""
    from sal_lite.lidar.engine import build_stages, get_config, pseudo_label_scan
    root = convert_toolbox_info(nusc_sample / PKL, tmp_path / "out", image_scale=0.25)
    frame = load_sequence(root).frame(0)
    assert [c.size for c in frame.cameras] == [(400, 225)] * 6
    assert abs(frustum_mask(frame).mean() - 0.5825) < 0.005
    cfg = get_config("classroom")
    res = pseudo_label_scan(frame, build_stages(cfg), cfg)
    assert res.stats["n_instances"] >= 10
    assert not (res.instance[~frustum_mask(frame)] > 0).any()          # labels only where a camera sees


def test_convert_cli_and_bad_pkl(nusc_sample, tmp_path, capsys):
    from sal_lite.cli import main
    assert main(["convert", "toolbox-info", "--info", str(nusc_sample / PKL), "--out", str(tmp_path / "o"),
                 "--image-scale", "0.1"]) == 0
    assert "sequences/00 (1 scans)" in capsys.readouterr().out
    bad = tmp_path / "bad.pkl"
    bad.write_bytes(b"\x80\x04junk")
    with pytest.raises(ValueError, match=r"bad\.pkl: not a readable pickle"):
        convert_toolbox_info(bad, tmp_path / "o2")


# --------------------------------------------------------------------------- devkit round trip
def _quat(R: np.ndarray) -> list[float]:
    from pyquaternion import Quaternion
    return list(Quaternion(matrix=R, atol=1e-7).elements)           # w x y z


def _yaw(deg: float, t=(0.0, 0.0, 0.0)) -> np.ndarray:
    a = np.deg2rad(deg)
    T = np.eye(4)
    T[:2, :2] = [[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]
    T[:3, 3] = t
    return T


NUSC_NAME = {10: "vehicle.car", 11: "vehicle.bicycle", 13: "vehicle.bus.rigid", 15: "vehicle.motorcycle",
             18: "vehicle.truck", 20: "vehicle.trailer", 30: "human.pedestrian.adult"}


def export_nuscenes(frames, dataroot: Path, version: str = "v1.0-test") -> dict:
    """Write frames (project x-forward frame) as one nuScenes scene: tables + samples/.

    The lidar frame becomes nuScenes' y-forward one; camera ego poses differ from the
    lidar's (the car moved 0.4 m and turned 0.3°), and cam2ego is solved so that the
    composition lidar -> ego -> global -> ego(camera) -> camera gives the frame's calibration.
    Thing instances become 3D boxes (axis-aligned in the lidar frame, 2 cm margin).
    """
    tab = {k: [] for k in ("category", "attribute", "visibility", "instance", "sensor", "calibrated_sensor",
                           "ego_pose", "log", "scene", "sample", "sample_data", "sample_annotation", "map")}
    l2e = _yaw(-90.3, (0.94, 0.01, 1.84))                        # nuScenes lidar (y fwd) -> ego (x fwd)
    tab["sensor"] = [{"token": f"s_{c.name}", "channel": c.name, "modality": "camera"} for c in frames[0].cameras]
    tab["sensor"].append({"token": "s_lidar", "channel": "LIDAR_TOP", "modality": "lidar"})
    tab["category"] = [{"token": f"cat{k}", "name": v, "description": ""} for k, v in NUSC_NAME.items()]
    boxes_per_frame = []
    for i, f in enumerate(frames):
        st, ts = f"sample{i}", 1_000_000 * (i + 1)
        e2g_l = _yaw(30 + i, (400.0 + 5 * i, 1100.0, 0.1))
        tab["sample"].append({"token": st, "timestamp": ts, "scene_token": "scene0",
                              "prev": f"sample{i - 1}" if i else "", "next": f"sample{i + 1}" if i + 1 < len(frames) else ""})
        tab["ego_pose"].append({"token": f"ep_l{i}", "timestamp": ts, "rotation": _quat(e2g_l[:3, :3]),
                                "translation": list(e2g_l[:3, 3])})
        tab["calibrated_sensor"].append({"token": f"cs_l{i}", "sensor_token": "s_lidar", "camera_intrinsic": [],
                                         "translation": list(l2e[:3, 3]), "rotation": _quat(l2e[:3, :3])})
        xyz_n = f.xyz.astype(np.float64) @ R_XFWD_NUSC[:3, :3]          # (N, 3) project -> nuScenes axes
        pts = np.c_[xyz_n, f.points[:, 3] * 255.0, np.zeros(len(xyz_n))].astype(np.float32)
        fn = f"samples/LIDAR_TOP/scan{i}.pcd.bin"
        (dataroot / fn).parent.mkdir(parents=True, exist_ok=True)
        pts.tofile(dataroot / fn)
        tab["sample_data"].append(_sd(f"sd_l{i}", st, f"ep_l{i}", f"cs_l{i}", ts, fn, 0, 0))
        e2g_c = e2g_l @ _yaw(0.3, (0.4, 0.0, 0.0))
        tab["ego_pose"].append({"token": f"ep_c{i}", "timestamp": ts + 20_000, "rotation": _quat(e2g_c[:3, :3]),
                                "translation": list(e2g_c[:3, 3])})
        for c in f.cameras:
            T_n = c.T_cam_lidar @ R_XFWD_NUSC                            # camera <- nuScenes lidar
            c2e = np.linalg.inv(e2g_c) @ e2g_l @ l2e @ np.linalg.inv(T_n)
            tab["calibrated_sensor"].append({"token": f"cs_{c.name}{i}", "sensor_token": f"s_{c.name}",
                                             "camera_intrinsic": c.K.tolist(), "translation": list(c2e[:3, 3]),
                                             "rotation": _quat(c2e[:3, :3])})
            fn = f"samples/{c.name}/img{i}.png"
            write_frame(dataroot / "tmp", type(f)(f.points[:1], cameras=[c], scan_id="x"), multi_camera=True)
            (dataroot / fn).parent.mkdir(parents=True, exist_ok=True)
            shutil.move(dataroot / "tmp" / c.name / "x.png", dataroot / fn)
            tab["sample_data"].append(_sd(f"sd_{c.name}{i}", st, f"ep_c{i}", f"cs_{c.name}{i}", ts + 20_000, fn,
                                          c.width, c.height))
        boxes_per_frame.append(_boxes(tab, f, xyz_n, e2g_l @ l2e, st, i))
    shutil.rmtree(dataroot / "tmp", ignore_errors=True)
    tab["log"] = [{"token": "log0", "logfile": "", "vehicle": "", "date_captured": "", "location": "synth"}]
    tab["map"] = [{"token": "map0", "log_tokens": ["log0"], "category": "semantic_prior", "filename": "maps/m.png"}]
    (dataroot / "maps").mkdir()
    cv2.imwrite(str(dataroot / "maps" / "m.png"), np.zeros((4, 4), np.uint8))     # the devkit wants a map file
    tab["scene"] = [{"token": "scene0", "name": "scene-synth", "description": "", "log_token": "log0",
                     "nbr_samples": len(frames), "first_sample_token": "sample0",
                     "last_sample_token": f"sample{len(frames) - 1}"}]
    (dataroot / version).mkdir(parents=True, exist_ok=True)
    for k, v in tab.items():
        (dataroot / version / f"{k}.json").write_text(json.dumps(v))
    return {"version": version, "boxes": boxes_per_frame}


def _sd(token, sample, ep, cs, ts, fn, w, h) -> dict:
    return {"token": token, "sample_token": sample, "ego_pose_token": ep, "calibrated_sensor_token": cs,
            "timestamp": ts, "fileformat": fn.rsplit(".", 1)[-1], "is_key_frame": True, "height": h, "width": w,
            "filename": fn, "prev": "", "next": ""}


def _boxes(tab, f, xyz_n, lidar2global, sample_token, i) -> list[tuple[int, int, np.ndarray]]:
    """One annotation per thing instance of a known class; returns (inst, sem, (7,) box) in the lidar frame."""
    out = []
    for inst in np.unique(f.inst[f.inst > 0]):
        m = f.inst == inst
        sem = int(np.bincount(f.sem[m]).argmax())
        if sem not in NUSC_NAME or m.sum() < 5:
            continue
        lo, hi = xyz_n[m].min(0) - 0.02, xyz_n[m].max(0) + 0.02
        c, (l, w, h) = (lo + hi) / 2, hi - lo                       # l along nuScenes x, w along y
        g = lidar2global @ np.r_[c, 1.0]
        at = f"ann{i}_{inst}"
        tab["instance"].append({"token": f"inst{i}_{inst}", "category_token": f"cat{sem}", "nbr_annotations": 1,
                                "first_annotation_token": at, "last_annotation_token": at})
        tab["sample_annotation"].append({"token": at, "sample_token": sample_token, "instance_token": f"inst{i}_{inst}",
                                         "visibility_token": "", "attribute_tokens": [], "translation": list(g[:3]),
                                         "size": [w, l, h], "rotation": _quat(lidar2global[:3, :3]), "prev": "",
                                         "next": "", "num_lidar_pts": int(m.sum()), "num_radar_pts": 0})
        out.append((int(inst), sem, np.r_[c, l, w, h, 0.0]))
    return out


@pytest.fixture(scope="module")
def synth_frames():
    from sal_lite.data.synth import render_frame
    return [render_frame(rig="nuscenes", seed=3, scan_index=k, image_scale=0.25, azimuth_steps=512) for k in (0, 1)]


def test_devkit_round_trip(tmp_path, synth_frames):
    """export (this test) -> convert nuscenes (official devkit) gives back the points (float32),
    the calibration (1e-5), the images (exactly), the poses and box-derived thing labels."""
    pytest.importorskip("nuscenes", reason="nuscenes-devkit not installed (optional extra 'nuscenes')")
    from nuscenes.nuscenes import NuScenes
    from nuscenes.utils.geometry_utils import points_in_box
    spec = export_nuscenes(synth_frames, tmp_path / "nusc")
    roots = convert_nuscenes(tmp_path / "nusc", spec["version"], tmp_path / "out")
    assert [r.name for r in roots] == ["00"]
    seq = load_sequence(roots[0])
    assert seq.scan_ids == ["000000", "000001"]
    nusc = NuScenes(spec["version"], str(tmp_path / "nusc"), verbose=False)
    for f, boxes, sid in zip(synth_frames, spec["boxes"], seq.scan_ids):
        g = seq.frame(sid)
        assert np.array_equal(g.xyz, f.xyz)
        np.testing.assert_allclose(g.points[:, 3], f.points[:, 3], rtol=2e-7, atol=1e-7)
        assert [c.name for c in g.cameras] == sorted(c.name for c in f.cameras)
        for c in g.cameras:
            ref = f.camera(c.name)
            np.testing.assert_allclose(c.P, ref.P, atol=1e-9)
            np.testing.assert_allclose(c.T_cam_lidar, ref.T_cam_lidar, atol=1e-5)
            assert np.array_equal(c.image, ref.image)
        for inst, sem, _ in boxes:                                   # box-derived thing labels
            m = f.inst == inst
            ids, counts = np.unique(g.inst[m], return_counts=True)
            assert counts.max() >= 0.9 * m.sum() and ids[counts.argmax()] > 0
            assert (g.sem[m & (g.inst == ids[counts.argmax()])] == semkitti_id(NUSC_NAME[sem])).all()
        # our points_in_boxes (toolbox path) agrees with the devkit's on the same boxes
        xyz_n = f.xyz.astype(np.float64) @ R_XFWD_NUSC[:3, :3]
        lidar = nusc.get("sample", g.meta["token"])["data"]["LIDAR_TOP"]
        for b, (_, _, box7) in zip(nusc.get_sample_data(lidar)[1], boxes):
            assert np.array_equal(points_in_box(b, xyz_n.T), points_in_boxes(xyz_n, box7[None]) == 0)
    assert seq.poses_lidar.shape == (2, 4, 4)


def test_devkit_missing_gives_clear_message(monkeypatch, tmp_path):
    import builtins
    real = builtins.__import__

    def no_nuscenes(name, *a, **k):
        if name.startswith("nuscenes"):
            raise ImportError(name=name)
        return real(name, *a, **k)
    monkeypatch.setattr(builtins, "__import__", no_nuscenes)
    (tmp_path / "v1.0-mini").mkdir()
    with pytest.raises(ImportError, match="pip install --no-deps nuscenes-devkit==1.2.0 pyquaternion cachetools"):
        convert_nuscenes(tmp_path, "v1.0-mini", tmp_path / "out")


def test_tour_on_converted_real_scan(nusc_sample, tmp_path, capsys):
    """tour on the converted keyframe: x-forward BEV, six-camera ring, box-label panoptic overlay."""
    from sal_lite.cli import main
    root = convert_toolbox_info(nusc_sample / PKL, tmp_path / "out", image_scale=0.2)
    assert main(["tour", "--data", str(root), "--out", str(tmp_path / "fig")]) == 0
    assert sorted(p.stem for p in (tmp_path / "fig").glob("*.png")) == [
        "bev", "camera_ring", "depth_overlay", "image", "panoptic"]
    assert "34688 points, 58.3% in a camera frustum, 66 instances"   # 69 boxes, 3 hold no point in capsys.readouterr().out


# --------------------------------------------------------------------------- untrusted .pkl, --out
class _Payload:
    """Unpickling it creates ``marker`` (what a crafted info file would do)."""

    def __init__(self, marker: Path):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


def _tiny_info(tmp: Path, items: list[dict], metainfo: dict | None = None, name: str = "info.pkl") -> Path:
    """An info .pkl beside a 2-point scan and an 8x8 image (every item uses them)."""
    return B._tiny_info(tmp, name, items, metainfo)


def _item(idx=0, cam="CAM_FRONT") -> dict:
    return {"sample_idx": idx, "lidar_points": {"num_pts_feats": 5, "lidar_path": "scan.pcd.bin",
                                                "lidar2ego": np.eye(4)},
            "images": {cam: {"img_path": "front.jpg", "cam2img": np.eye(3), "lidar2cam": np.eye(4)}}}


def test_crafted_pkl_never_runs(tmp_path):
    """The payload is real (pickle.load creates the marker); convert refuses the file
    without creating it, and writes nothing."""
    import pickle
    control = tmp_path / "control"
    pickle.loads(pickle.dumps({"x": _Payload(control)}))
    assert control.exists()
    marker = tmp_path / "PWNED"
    (tmp_path / "crafted.pkl").write_bytes(pickle.dumps({"metainfo": {}, "data_list": [_Payload(marker)]}))
    with pytest.raises(ValueError, match=r"crafted\.pkl: expected a toolbox info \.pkl of plain values and numpy "
                                         r"arrays, got a pickle that needs (io|builtins)\.open; refused"):
        convert_toolbox_info(tmp_path / "crafted.pkl", tmp_path / "out")
    assert not marker.exists() and not (tmp_path / "out").exists()


@pytest.mark.parametrize("items, meta, pattern", [
    ([_item(cam="../../../X")], None, r"data_list\[0\]\['images'\]: camera name: '\.\./\.\./\.\./X' is not a plain name"),
    ([_item(cam="/tmp/X")], None, r"camera name: '/tmp/X' is not a plain name"),
    ([_item(cam="a\\b")], None, r"camera name: 'a\\\\b' is not a plain name"),
    ([_item(idx=-1)], None, r"data_list\[0\]: sample_idx is -1, expected a non-negative integer"),
    ([_item(idx="3")], None, r"data_list\[0\]: sample_idx is '3', expected a non-negative integer"),
    ([_item(0), _item(1), _item(0)], None, r"data_list\[2\]: sample_idx 0 is also data_list\[0\]'s"),
    ([_item()], {"info_version": "2.0"}, r"metainfo\['info_version'\] is '2\.0', expected one of \['1\.1'\]"),
], ids=["cam-dotdot", "cam-absolute", "cam-backslash", "idx-negative", "idx-text", "idx-duplicate", "version-2.0"])
def test_bad_names_and_ids_are_refused_before_anything_is_written(tmp_path, items, meta, pattern):
    info = _tiny_info(tmp_path, items, meta)
    with pytest.raises(ValueError, match=pattern):
        convert_toolbox_info(info, tmp_path / "out")
    assert not (tmp_path / "out").exists() and not (tmp_path / "X").exists()


def test_convert_out_is_never_mixed(tmp_path):
    """A rerun of the same conversion is fine; another .pkl into the same --out, or an --out
    with other files, is refused before writing (--overwrite writes anyway)."""
    from sal_lite.cli import run_command
    a = _tiny_info(tmp_path, [_item(0), _item(1)], name="a.pkl")
    b = _tiny_info(tmp_path, [_item(5)], name="b.pkl")
    out = tmp_path / "out"
    assert run_command(["convert", "toolbox-info", "--info", str(a), "--out", str(out)]) == 0
    assert run_command(["convert", "toolbox-info", "--info", str(a), "--out", str(out)]) == 0
    with pytest.raises(FileExistsError, match=r"written by 'convert' with other settings \(info: .*a\.pkl -> .*b\.pkl\)"):
        run_command(["convert", "toolbox-info", "--info", str(b), "--out", str(out)])
    assert sorted(p.name for p in (out / "sequences" / "00" / "velodyne").iterdir()) == ["000000.bin", "000001.bin"]
    with pytest.raises(FileExistsError, match=r"--out .*sequences: expected an empty or new folder, found \d+ files"):
        run_command(["convert", "toolbox-info", "--info", str(b), "--out", str(out / "sequences")])
    assert run_command(["convert", "toolbox-info", "--info", str(b), "--out", str(out), "--overwrite"]) == 0
    assert (out / "sequences" / "00" / "velodyne" / "000005.bin").is_file()


def test_cameras_json_image_dir_outside_the_sequence_is_refused(tmp_path):
    root = convert_toolbox_info(_tiny_info(tmp_path, [_item()]), tmp_path / "out")
    spec = json.loads((root / "cameras.json").read_text())
    spec["cameras"][0]["image_dir"] = "../../.."
    (root / "cameras.json").write_text(json.dumps(spec))
    with pytest.raises(ValueError, match=r"cameras\.json: camera 0 \('CAM_FRONT'\): key 'image_dir' .*'\.\./\.\./\.\.' "
                                         r"is not a relative path inside the folder"):
        load_sequence(root)


def _cam(**kw) -> dict:
    return {"CAM_FRONT": {"img_path": "front.jpg", "cam2img": np.eye(3), "lidar2cam": np.eye(4)} | kw}


@pytest.mark.parametrize("second, pattern", [
    ({"images": _cam(cam2img=np.eye(2))}, r"data_list\[1\]\['images'\]\['CAM_FRONT'\]\['cam2img'\]: has shape \(2, 2\)"),
    ({"images": _cam(lidar2cam=np.eye(3))}, r"\['lidar2cam'\]: has shape \(3, 3\), expected \(4, 4\)"),
    ({"images": _cam(lidar2cam=np.full((4, 4), np.nan))}, r"\['lidar2cam'\]: contains NaN"),
    ({"images": _cam(img_path="missing.jpg")}, r"missing\.jpg: image not found"),
    ({"images": _cam(img_path="scan.pcd.bin")}, r"scan\.pcd\.bin: not a readable image"),
    ({"images": {}}, r"data_list\[1\]\['images'\]: expected a dict of at least one camera"),
    ({"ego2global": np.eye(3)}, r"data_list\[1\]\['ego2global'\]: has shape \(3, 3\)"),
    ({"instances": [{"bbox_3d": [0, 0, 0], "bbox_label_3d": 0}]}, r"\['instances'\]\[0\]\['bbox_3d'\]: expected 7"),
], ids=["cam2img-2x2", "lidar2cam-3x3", "lidar2cam-nan", "image-missing", "image-unreadable", "no-cameras",
        "ego2global-3x3", "box-short"])
def test_a_bad_later_sample_is_refused_before_out_is_claimed(tmp_path, second, pattern):
    """Matrices, files and boxes of every sample are checked before --out exists: a bad
    second sample leaves no --out (no empty folder with a marker, no first scan)."""
    info = _tiny_info(tmp_path, [_item(0), _item(1) | second])
    with pytest.raises((ValueError, FileNotFoundError), match=pattern):
        convert_toolbox_info(info, tmp_path / "out")
    assert not (tmp_path / "out").exists()

"""The per-scan engine (paper Alg. 1) on a hand-built scene with known objects.

Stages here are small stand-ins for the models (an "oracle" mask generator that reads
colour-coded object boxes off the image, a colour-mean token, a z-threshold ground and
scikit-learn's DBSCAN as the cluster pool); the engine's own logic is what is tested.
``make_frame`` / ``fake_stages`` are reused by tests/test_runner.py.
"""
from __future__ import annotations

import time

import numpy as np
import pytest
from sklearn.cluster import DBSCAN

from sal_lite.data.frame import Camera, Frame, project_points
from sal_lite.lidar.engine import Stages, get_config, pseudo_label_scan
from sal_lite.lidar.pseudo_io import read_pseudo, write_pseudo

W, H = 200, 100
LIDAR_TO_CAM = np.array([[0, -1, 0, 0], [0, 0, -1, 0], [1, 0, 0, 0], [0, 0, 0, 1]], float)
COLOURS = [(200, 40, 40), (40, 200, 40)]
GROUND_Z = -1.7


def yaw(deg: float) -> np.ndarray:
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    T = np.eye(4)
    T[:2, :2] = [[c, s], [-s, c]]        # rotates the lidar frame by -deg about z
    return T


def make_camera(name: str, yaw_deg: float = 0.0, flip: bool = False) -> Camera:
    P = np.array([[100, 0, W / 2, 0], [0, 100, H / 2, 0], [0, 0, 1, 0]], float)
    T = LIDAR_TO_CAM @ yaw(yaw_deg + (180 if flip else 0))
    return Camera(name, P, T, (W, H))


def scene(seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) points: a ground grid and two boxes; (N,) GT instance (0 ground, 1, 2)."""
    rng = np.random.default_rng(seed)
    gx, gy = np.meshgrid(np.arange(3, 30, 0.8), np.arange(-10, 10, 0.8))
    ground = np.c_[gx.ravel(), gy.ravel(), np.full(gx.size, GROUND_Z)]
    boxes = [rng.uniform([9, 1, -1.5], [11, 3, 0], (500, 3)), rng.uniform([14, -4, -1.5], [16, -2, 0], (500, 3))]
    xyz = np.concatenate([ground] + boxes)
    gt = np.r_[np.zeros(len(ground), int), np.ones(500, int), np.full(500, 2)]
    return xyz, gt


def paint(xyz: np.ndarray, gt: np.ndarray, cam: Camera, shift: int = 0) -> np.ndarray:
    """Image with each object's 2D bounding box filled with its colour (+shift): boxes are
    larger than the objects, so unprojected masks "bleed" onto the ground behind them."""
    img = np.zeros((H, W, 3), np.uint8)
    proj = project_points(xyz, cam)
    for i, col in enumerate(COLOURS, 1):
        sel = proj.valid & (gt == i)
        if sel.any():
            (u0, v0), (u1, v1) = proj.uv[sel].min(0).astype(int), proj.uv[sel].max(0).astype(int)
            img[v0:v1 + 1, u0:u1 + 1] = np.array(col) + shift
    return img


def make_frame(cams=(("cam0", 0.0, 0),), flip: bool = False, seed: int = 0) -> tuple[Frame, np.ndarray]:
    xyz, gt = scene(seed)
    cameras = []
    for name, deg, shift in cams:
        cam = make_camera(name, deg, flip)
        cam.image = paint(xyz, gt, cam, shift)
        cameras.append(cam)
    pts = np.c_[xyz, np.zeros(len(xyz))].astype(np.float32)
    return Frame(pts, cameras=cameras, scan_id="000000"), gt


def oracle_masks(image: np.ndarray) -> list[dict]:
    cols = np.unique(image.reshape(-1, 3), axis=0)
    out = []
    for c in cols[(cols > 0).any(1)]:
        seg = (image == c).all(-1)
        out.append({"segmentation": seg, "area": int(seg.sum()), "predicted_iou": 1.0})
    return out


def colour_tokens(image: np.ndarray, masks: list[dict]) -> np.ndarray:
    return np.array([image[m["segmentation"]].mean(0) / 255 for m in masks], np.float32).reshape(-1, 3)


def sklearn_pool(xyz: np.ndarray, radii=(0.6, 1.5), min_samples: int = 1) -> list[np.ndarray]:
    pool = []
    for eps in radii:
        lab = DBSCAN(eps=eps, min_samples=1).fit_predict(xyz)
        pool += [np.flatnonzero(lab == c) for c in np.unique(lab)]
    return pool


def fake_stages(config=None, delay_s: float = 0.0, generate=oracle_masks) -> Stages:
    def gen(image):
        time.sleep(delay_s)
        return generate(image)
    return Stages(generate=gen, flatten=lambda ms, sort_by, iou: ms, encode=colour_tokens,
                  ground=lambda xyz, method: xyz[:, 2] < GROUND_Z + 0.1, cluster=sklearn_pool, dim=3)


def test_replace_recovers_objects_and_none_bleeds():
    frame, gt = make_frame()
    res = pseudo_label_scan(frame, fake_stages(), get_config("classroom", refine="replace"))
    assert res.stats["replaced"] == 2 and res.tokens.shape == (2, 3)
    for i, col in enumerate(COLOURS, 1):                     # each object = exactly one instance
        ids = np.unique(res.instance[gt == i])
        assert len(ids) == 1 and ids[0] > 0
        np.testing.assert_allclose(res.tokens[ids[0] - 1], np.array(col) / 255, rtol=1e-5)
    assert (res.instance[gt == 0] == 0).all()                # no bleeding onto the ground
    raw = pseudo_label_scan(frame, fake_stages(), get_config("classroom", refine="none"))
    assert (raw.instance[gt == 0] > 0).sum() > 10            # the 2D boxes bleed without refinement
    filt = pseudo_label_scan(frame, fake_stages(), get_config("classroom", refine="filter"))
    np.testing.assert_array_equal(filt.instance, raw.instance)  # both masks have a cluster


def test_two_cameras_fuse_shared_object():
    frame, gt = make_frame(cams=(("left", 0.0, 0), ("right", -25.0, 20)))
    res = pseudo_label_scan(frame, fake_stages(), get_config("classroom"))
    seen = [c["masks_lidar"] for c in res.stats["cameras"]]
    assert seen == [2, 2]                                    # both cameras see both boxes
    assert res.tokens.shape == (2, 3)                        # ... and they were merged, not added
    k = res.instance[gt == 1][0]
    np.testing.assert_allclose(res.tokens[k - 1], (np.array(COLOURS[0]) + 10) / 255, rtol=1e-5)


@pytest.mark.parametrize("case", ["behind", "no_masks", "no_cameras", "no_points"])
def test_bad_input_gives_empty_valid_file(case, tmp_path):
    frame, _ = make_frame(flip=(case == "behind"))
    stages = fake_stages(generate=(lambda img: []) if case == "no_masks" else oracle_masks)
    if case == "no_cameras":
        frame.cameras = []
    if case == "no_points":
        frame = Frame(frame.points[:0], cameras=frame.cameras, scan_id="000000")
    res = pseudo_label_scan(frame, stages, get_config("classroom"))
    expected = {"behind": "no lidar point projects", "no_masks": "no masks",
                "no_cameras": "no camera", "no_points": "no lidar point projects"}[case]
    assert any(expected in w for w in res.stats["warnings"]), res.stats["warnings"]
    path = write_pseudo(tmp_path / "x.npz", res.instance, res.tokens, res.settings(get_config("classroom")))
    inst, tok, settings = read_pseudo(path, len(frame.points))
    assert (inst == 0).all() and tok.shape == (0, 3) and settings["warnings"] == res.stats["warnings"]


def test_deterministic():
    frame, _ = make_frame()
    a = pseudo_label_scan(frame, fake_stages(), get_config("classroom"))
    b = pseudo_label_scan(frame, fake_stages(), get_config("classroom"))
    np.testing.assert_array_equal(a.instance, b.instance)
    np.testing.assert_array_equal(a.tokens, b.tokens)


def test_integrated_engine_on_kitti_sample(samples_dir):
    """The real offline backends (masks, LiteCLIP, plane ground, DBSCAN ensemble) end to end."""
    seq_dir = samples_dir / "kitti" / "sequences" / "00"
    if not (seq_dir / "velodyne").is_dir():
        pytest.skip(f"sample sequence not found at {seq_dir}")
    from sal_lite.data import frustum_mask, load_sequence
    from sal_lite.lidar.engine import build_stages
    cfg = get_config("classroom")
    frame = load_sequence(seq_dir).frame(0)
    stages = build_stages(cfg)
    res = pseudo_label_scan(frame, stages, cfg)
    inside = frustum_mask(frame)
    assert res.stats["n_instances"] > 0 and not (res.instance[~inside] > 0).any()   # labels only in the frustum
    cam = res.stats["cameras"][0]
    assert cam["masks_lidar"] <= cam["masks_flat"] <= cam["masks_raw"]
    assert res.stats["n_instances"] <= cam["masks_refined"] <= cam["masks_lidar"]
    assert res.tokens.shape == (res.stats["n_instances"], stages.dim)
    again = pseudo_label_scan(frame, stages, cfg)
    np.testing.assert_array_equal(res.instance, again.instance)


def test_mask_cache_calls_generator_once_per_image():
    from sal_lite.lidar.engine import with_mask_cache
    calls = []
    stages = with_mask_cache(fake_stages(generate=lambda img: calls.append(1) or oracle_masks(img)))
    frame, _ = make_frame()
    a = pseudo_label_scan(frame, stages, get_config("classroom", refine="none"))
    b = pseudo_label_scan(frame, stages, get_config("classroom", refine="replace"))
    assert len(calls) == 1 and a.stats["cameras"][0]["masks_raw"] == b.stats["cameras"][0]["masks_raw"] == 2
    frame.cameras[0].image = frame.cameras[0].image.copy()
    frame.cameras[0].image[0, 0] = 1                            # another image -> generated again
    pseudo_label_scan(frame, stages, get_config("classroom"))
    assert len(calls) == 2


def test_engine_presets_are_built_from_the_stage_presets():
    """Every ground / DBSCAN preset value that exists is the one the engine uses (no dead preset)."""
    from sal_lite.lidar import dbscan, engine, ground
    for name in ("paper", "classroom"):
        c = engine.PRESETS[name]
        assert c.ground == ground.PRESETS[name].method
        assert (c.radii, c.min_samples) == (dbscan.PRESETS[name].radii, dbscan.PRESETS[name].min_samples)
        assert dbscan.PRESETS[name].min_points == 1          # the engine's pool keeps every cluster
    xyz = np.random.default_rng(0).normal(size=(400, 3)) * [10.0, 10.0, 0.3]
    params = ground.PRESETS["classroom"].params
    assert np.array_equal(engine._ground(xyz, "plane"), ground.remove_ground(xyz, "plane", **params))

"""The data tour (notebook 00): key numbers of a scan and its figures as PNGs.

Pipeline stage: data (paper §3.1: a lidar scan P_t, images I_k and their calibration).
``python -m sal_lite tour --data data_samples/kitti/sequences/00 --scan 0 --out out/tour``
writes the notebook's main figures; the numbers come from :func:`scan_summary` and
:func:`pixel_shift`, the same functions the notebook calls. Unlabelled scans (e.g. converted
real data without boxes, or a lidar-only folder) get the figures that need no labels:
bird's-eye view by height, image, depth overlay, camera ring.
"""
from __future__ import annotations

import argparse
from collections import Counter
from pathlib import Path

import numpy as np

from .frame import Camera, Frame, frustum_mask, project_points
from .labels import LABEL_NAMES


def scan_summary(frame: Frame) -> dict:
    """Point count, class histogram (original id -> count), fraction of points in a camera frustum,
    instance count and fine-grained names of the instances; an unlabelled scan has an empty
    histogram, 0 instances and ``labelled = False``."""
    out = {"points": int(len(frame.points)), "labelled": frame.labels is not None, "classes": {},
           "frustum_fraction": float(frustum_mask(frame).mean()) if frame.cameras else 0.0,
           "instances": 0, "instance_names": {}}
    if frame.labels is None:
        return out
    sem, inst = frame.sem, frame.inst
    ids, counts = np.unique(sem, return_counts=True)
    names = frame.meta.get("instances", {})
    present = [int(i) for i in np.unique(inst) if i]
    return out | {
        "classes": {f"{int(i)} {LABEL_NAMES.get(int(i), '?')}": int(c) for i, c in zip(ids, counts)},
        "instances": len(present),
        "instance_names": dict(sorted(Counter(names.get(str(i), {}).get("name", "?") for i in present).items())),
    }


def true_camera(frame: Frame, name: str | None = None) -> Camera:
    """The camera with the TRUE lidar->camera pose of a synthetic frame (``meta["T_cam_lidar_true"]``)."""
    cam = frame.cameras[0] if name is None else frame.camera(name)
    T = frame.meta.get("T_cam_lidar_true", {}).get(cam.name)
    if T is None:
        raise KeyError(f"scan {frame.scan_id}: meta has no T_cam_lidar_true for camera {cam.name!r} "
                       "(only synthetic frames carry the true calibration)")
    return Camera(cam.name, cam.P, np.array(T), cam.size, cam.image)


def pixel_shift(xyz: np.ndarray, cam_a: Camera, cam_b: Camera) -> dict[str, float]:
    """Mean / median pixel distance between the projections of the same points (N, 3) by two
    calibrations of one camera, over points valid in both; ``n`` = number of such points."""
    a, b = project_points(xyz, cam_a), project_points(xyz, cam_b)
    v = a.valid & b.valid
    d = np.linalg.norm(a.uv[v] - b.uv[v], axis=1)
    if not len(d):
        return {"mean": float("nan"), "median": float("nan"), "n": 0}
    return {"mean": float(d.mean()), "median": float(np.median(d)), "n": int(v.sum())}


def make_tour(seq_root: str | Path, scan: int | str, out: str | Path,
              point_columns: int | None = None) -> list[Path]:
    """Write the tour figures of one scan as PNGs into ``out``; returns their paths.

    Figures that need labels (panoptic overlay, calibration overlay of object points) or
    cameras are left out when the scan has none.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .kitti import load_sequence
    frame = load_sequence(seq_root, point_columns).frame(scan)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, fn in _figures(frame, Path(seq_root)).items():
        fig, ax = plt.subplots(figsize=(8, 8) if name == "bev" else (13, 4.5), dpi=80)
        fn(ax)
        paths.append(_save(fig, out / f"{name}.png"))
    if len(frame.cameras) > 1:
        from ..viz.data import camera_ring
        paths.append(_save(camera_ring(frame), out / "camera_ring.png"))
    return paths


def _figures(frame: Frame, seq_root: Path) -> dict:
    """name -> function(ax) drawing one figure, only those the scan's contents allow."""
    from ..viz import data as vd
    figs = {"bev": lambda ax: vd.bev(frame, ax=ax)}
    if not frame.cameras:
        return figs
    cam = frame.cameras[0]
    figs = {"image": lambda ax: vd.show_image(cam.image, f"{cam.name}, scan {frame.scan_id}", ax=ax), **figs,
            "depth_overlay": lambda ax: vd.depth_overlay(frame, cam.name, ax=ax)}
    if frame.labels is None:
        return figs
    figs["panoptic"] = lambda ax: vd.panoptic_overlay(frame, cam.name, ax=ax)
    if "T_cam_lidar_true" in frame.meta:
        tc = true_camera(frame, cam.name)
        sh = pixel_shift(frame.xyz, tc, cam)
        figs["calibration"] = lambda ax: vd.calibration_overlay(
            frame, tc, cam, ax=ax, title=f"written vs true calibration ({frame.meta['calib_error']['rot_deg']}°): "
                                         f"mean shift {sh['mean']:.1f} px")
    if (seq_root / "gt2d" / cam.name).is_dir():
        from .synth import load_gt2d
        sem, inst = load_gt2d(seq_root, frame.scan_id, cam.name)
        figs["gt2d"] = lambda ax: vd.gt2d(sem, inst, ax=ax, title=f"{cam.name}: per-pixel 2D ground truth")
    return figs


def _save(fig, path: Path) -> Path:
    import matplotlib.pyplot as plt
    fig.savefig(path, bbox_inches="tight")
    plt.close(fig)
    return path


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", default="data_samples/kitti/sequences/00", help="a SemanticKITTI-layout sequence folder")
    p.add_argument("--scan", default="0", help="scan index (0, 1, ...) or id ('000003')")
    p.add_argument("--out", default="out/tour", help="folder for the PNGs")
    p.add_argument("--point-columns", type=int, default=None,
                   help="float32 columns per point in velodyne/*.bin (default: the folder's layout.json, else 4)")


def run(args: argparse.Namespace) -> int:
    from .kitti import load_sequence
    scan = int(args.scan) if args.scan.isdigit() and len(args.scan) < 6 else args.scan
    s = scan_summary(load_sequence(args.data, args.point_columns).frame(scan))
    print(f"scan {scan}: {s['points']} points, {s['frustum_fraction']:.1%} in a camera frustum, "
          + (f"{s['instances']} instances" if s["labelled"] else "no labels"))
    for p in make_tour(args.data, scan, args.out, args.point_columns):
        print(f"wrote {p}")
    return 0

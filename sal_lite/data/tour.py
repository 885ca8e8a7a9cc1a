"""The data tour (notebook 00): key numbers of a scan and its figures as PNGs.

Pipeline stage: data (paper §3.1: a lidar scan P_t, images I_k and their calibration).
``python -m sal_lite tour --data data_samples/kitti/sequences/00 --scan 0 --out out/tour``
(:mod:`sal_lite.commands.tour`) writes the notebook's main figures (:mod:`sal_lite.viz.tour`);
the numbers come from :func:`scan_summary` and :func:`pixel_shift`, the same functions the
notebook calls. Unlabelled scans (e.g. converted
real data without boxes, or a lidar-only folder) get the figures that need no labels:
bird's-eye view by height, image, depth overlay, camera ring.
"""
from __future__ import annotations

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

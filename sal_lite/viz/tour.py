"""The data-tour figures of one scan as PNGs (notebook 00; paper §3.1).

Figures that need labels or cameras are left out when the scan has none. The command is
``python -m sal_lite tour`` (:mod:`sal_lite.commands.tour`).
"""
from __future__ import annotations

from pathlib import Path

from ..data.frame import Frame
from ..data.tour import pixel_shift, true_camera
from ..utils import make_dirs


def make_tour(seq_root: str | Path, scan: int | str, out: str | Path,
              point_columns: int | None = None) -> list[Path]:
    """Write the tour figures of one scan as PNGs into ``out``; returns their paths.

    Figures that need labels (panoptic overlay, calibration overlay of object points) or
    cameras are left out when the scan has none.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..data.kitti import load_sequence
    frame = load_sequence(seq_root, point_columns).frame(scan)
    out = Path(out)
    make_dirs(out)
    paths = []
    for name, fn in _figures(frame, Path(seq_root)).items():
        fig, ax = plt.subplots(figsize=(8, 8) if name == "bev" else (13, 4.5), dpi=80)
        fn(ax)
        paths.append(_save(fig, out / f"{name}.png"))
    if len(frame.cameras) > 1:
        from .data import camera_ring
        paths.append(_save(camera_ring(frame), out / "camera_ring.png"))
    return paths


def _figures(frame: Frame, seq_root: Path) -> dict:
    """name -> function(ax) drawing one figure, only those the scan's contents allow."""
    from . import data as vd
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
        from ..data.synth import load_gt2d
        sem, inst = load_gt2d(seq_root, frame.scan_id, cam.name)
        figs["gt2d"] = lambda ax: vd.gt2d(sem, inst, ax=ax, title=f"{cam.name}: per-pixel 2D ground truth")
    return figs


def _save(fig, path: Path) -> Path:
    import matplotlib.pyplot as plt
    fig.savefig(path, bbox_inches="tight")
    plt.close(fig)
    return path

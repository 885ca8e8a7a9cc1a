"""Write synthetic scans as a SemanticKITTI-layout sequence, and read their 2D ground truth.

Pipeline stage: data (docs/design.md §4-5). Layout written under ``<out>/sequences/00/``::

    velodyne/NNNNNN.bin, labels/NNNNNN.label     (sal_lite.data.kitti writers)
    calib.txt + image_2/NNNNNN.png               KITTI rig (P2 = [K | 0], Tr = written T_cam_lidar)
    cameras.json + <CAMERA>/NNNNNN.png           multi-camera rig
    poses.txt                                    one pose per scan (KITTI camera convention if calib.txt)
    meta/NNNNNN.json                             instances, true calibration, realism knobs
    gt2d/<camera>/NNNNNN_sem.png                 uint16: original label id per pixel, 0 = sky
    gt2d/<camera>/NNNNNN_inst.png                uint16: instance id per pixel, 0 = stuff / sky

Same arguments -> byte-identical files.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np

from ...utils import atomic_write
from ..kitti import write_frame, write_lidar_poses, write_rig
from .render import render_frame_gt
from .rigs import get_rig


def write_gt2d(root: str | Path, scan_id: str, camera: str, sem: np.ndarray, inst: np.ndarray) -> None:
    """Write one camera's 2D ground truth as two uint16 PNGs."""
    for kind, arr in (("sem", sem), ("inst", inst)):
        arr = np.asarray(arr)
        if arr.dtype != np.uint16 or arr.ndim != 2:
            raise ValueError(f"gt2d {camera}/{scan_id}_{kind}: expected (H, W) uint16, got {arr.shape} {arr.dtype}")
        ok, buf = cv2.imencode(".png", arr)
        if not ok:  # pragma: no cover
            raise RuntimeError(f"PNG encoding failed for gt2d {camera}/{scan_id}_{kind}")
        atomic_write(Path(root) / "gt2d" / camera / f"{scan_id}_{kind}.png", buf.tobytes())


def load_gt2d(seq_root: str | Path, scan_id: int | str, camera: str) -> tuple[np.ndarray, np.ndarray]:
    """2D ground truth of one camera: (sem (H, W) uint16 original label ids, inst (H, W) uint16).

    seq_root: the ``sequences/XX`` folder; scan_id: 3 or ``"000003"``; camera: e.g. ``"image_2"``.
    """
    sid = f"{scan_id:06d}" if isinstance(scan_id, (int, np.integer)) else str(scan_id)
    out = []
    for kind in ("sem", "inst"):
        path = Path(seq_root) / "gt2d" / camera / f"{sid}_{kind}.png"
        if not path.is_file():
            have = sorted(p.name for p in (Path(seq_root) / "gt2d").glob("*")) if (Path(seq_root) / "gt2d").is_dir() else []
            raise FileNotFoundError(f"{path}: 2D ground truth not found (cameras with gt2d: {have})")
        arr = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if arr is None or arr.dtype != np.uint16 or arr.ndim != 2:
            got = None if arr is None else (arr.shape, arr.dtype)
            raise ValueError(f"{path}: expected a single-channel uint16 PNG, got {got}")
        out.append(arr)
    return out[0], out[1]


def generate_sequence(out: str | Path, rig: str = "kitti", n_scans: int = 16, seed: int = 0,
                      progress: bool = False, **knobs: Any) -> Path:
    """Render ``n_scans`` consecutive scans and write them; returns ``<out>/sequences/00``.

    ``knobs`` are those of :func:`~.render.render_frame_gt` (calib_rot_deg, calib_trans_m,
    rolling_shutter, ego_speed_mps, range_noise_m, dropout, azimuth_steps, scan_interval_s,
    image_scale, shadows).
    """
    if int(n_scans) != n_scans or n_scans < 1:
        raise ValueError(f"n_scans must be a positive integer, got {n_scans!r}")
    R = get_rig(rig)
    root = Path(out) / "sequences" / "00"
    poses, cams = [], None
    it = range(int(n_scans))
    if progress:
        from tqdm import tqdm
        it = tqdm(it, desc=f"synth {R.name}", unit="scan")
    for k in it:
        frame, gt2d = render_frame_gt(R.name, seed, k, **knobs)
        write_frame(root, frame, multi_camera=R.multi_camera)
        for name, (sem, inst) in gt2d.items():
            write_gt2d(root, frame.scan_id, name, sem, inst)
        poses.append(frame.pose)
        cams = frame.cameras
    write_rig(root, cams, multi_camera=R.multi_camera)
    write_lidar_poses(root, np.stack(poses), None if R.multi_camera else cams[0].T_cam_lidar)
    return root

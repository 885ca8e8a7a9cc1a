"""Motion compensation of a spinning lidar's sweep before unprojection (ours, not in the paper; #40).

A spinning lidar fires its columns over one sweep (0.1 s at 10 Hz) while the car moves; the camera
takes its picture at one instant, when the lidar faces forward (the KITTI setup: Geiger et al.,
*Vision meets Robotics: The KITTI Dataset*, IJRR 2013, §2). Points fired before or after that instant
are measured from another place: at 10 m/s a point at 45° azimuth is 12 cm off, enough to move a pole
off its image mask (:mod:`sal_lite.lidar.attribution` on rendered streets). :func:`deskew` moves each
point to where it would be seen from the camera instant, from the ego velocity and the point's firing
time; the labels stay per point, so only the projection changes.

Our assumptions (the paper is silent): the sensor spins clockwise seen from above (as the
HDL-64E), the camera instant is azimuth 0, so a point's firing time is
``t = -atan2(y, x) / (2 pi) * period``; the ego motion over one sweep is a constant velocity (no
rotation), from the sequence's poses and timestamps (central differences): ``times.txt`` (KITTI
odometry) or each scan's ``meta`` ``t_ref_s`` (the rendered sequences). Without poses or times
nothing is moved.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

SWEEP_PERIOD_S = 0.1        # a 10 Hz spinning lidar (KITTI's HDL-64E); a scan's meta may say otherwise


def firing_times(xyz: np.ndarray, period_s: float = SWEEP_PERIOD_S) -> np.ndarray:
    """(N,) seconds of each point's firing relative to the camera instant (module docstring)."""
    xyz = np.asarray(xyz)
    return -np.arctan2(xyz[:, 1], xyz[:, 0]) / (2 * np.pi) * period_s


def scan_times(seq) -> np.ndarray | None:
    """(S,) timestamps of the sequence's scans in seconds: ``times.txt`` or every scan's meta
    ``t_ref_s``; None when neither is complete."""
    from ..data.kitti import _read_meta
    path = seq.root / "times.txt"
    if path.is_file():
        t = np.loadtxt(path, ndmin=1, dtype=np.float64)
        if len(t) >= len(seq.scan_ids):
            return t[:len(seq.scan_ids)]
    metas = [_read_meta(seq.root / "meta" / f"{sid}.json").get("t_ref_s") for sid in seq.scan_ids]
    return None if any(m is None for m in metas) else np.asarray(metas, np.float64)


def ego_velocity(seq, sid: str, times: np.ndarray | None = None) -> np.ndarray | None:
    """(3,) velocity of the lidar in its own frame at scan ``sid`` (m/s), from the sequence's lidar
    poses and ``times`` (:func:`scan_times` by default); None without poses, times or a neighbour scan."""
    poses = seq.poses_lidar
    times = scan_times(seq) if times is None else times
    if poses is None or times is None or len(seq.scan_ids) < 2 or len(poses) < len(seq.scan_ids):
        return None
    i = seq.scan_ids.index(sid)
    a, b = max(i - 1, 0), min(i + 1, len(seq.scan_ids) - 1)
    dt = times[b] - times[a]
    if dt <= 0:
        return None
    v_world = (poses[b][:3, 3] - poses[a][:3, 3]) / dt
    return poses[i][:3, :3].T @ v_world


def deskew(frame, velocity: np.ndarray | None, period_s: float | None = None):
    """The frame with each point moved to the camera instant: ``p + v * t(p)``; unchanged without a
    velocity. ``period_s``: the sweep period (default: the scan's meta ``sweep_period_s``, else 0.1 s)."""
    if velocity is None:
        return frame
    period = period_s or float((frame.meta or {}).get("sweep_period_s", SWEEP_PERIOD_S))
    pts = np.array(frame.points, np.float32, copy=True)
    t = firing_times(pts[:, :3].astype(np.float64), period)
    pts[:, :3] = (pts[:, :3].astype(np.float64) + t[:, None] * np.asarray(velocity, np.float64)[None]).astype(np.float32)
    return replace(frame, points=pts)

"""Sensor rigs of the synthetic world: a KITTI-like and a nuScenes-like car.

Pipeline stage: data (docs/design.md §5; paper §3.1 uses calibrated lidar + cameras).
Frames: lidar x forward, y left, z up (KITTI velodyne); camera x right, y down,
z forward. Facts used (with sources):

* KITTI (Geiger et al., IJRR 2013): Velodyne HDL-64E, 64 beams, vertical field
  of view +2° .. -24.8° in two laser blocks (HDL-64E datasheet: upper block to
  -8.33° at ≈1/3° spacing, lower block from -8.83° at ≈1/2°), mounted 1.73 m above the ground; colour camera 2 is
  0.27 m ahead of, 0.08 m below and 0.06 m left of the lidar; P2 intrinsics of
  the KITTI object benchmark fx = fy = 721.5377, cx = 609.5593, cy = 172.854,
  image 1242 × 375. Here P2 = [K | 0] and the whole camera offset is in T_cam_lidar.
* nuScenes (Caesar et al., CVPR 2020): Velodyne HDL-32E (32 beams, +10.67° ..
  -30.67°) at ≈1.84 m, six 1600 × 900 cameras at ≈1.5 m covering 360°
  (front/back f ≈ 1266 / 809 px). Images are scaled by ``NUSC_SCALE`` = 0.4
  (640 × 360) to keep the shipped samples small.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: lidar axes -> camera axes: cam x = -lidar y, cam y = -lidar z, cam z = lidar x
R_CAM_LIDAR0 = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
NUSC_SCALE = 0.4  # 1600x900 -> 640x360


@dataclass(frozen=True)
class LidarSpec:
    """A spinning lidar: beams equally spaced in elevation, one revolution per ``period_s``."""

    n_beams: int
    elev_max_deg: float
    elev_min_deg: float
    height_m: float          # above the road surface
    max_range_m: float
    period_s: float = 0.1    # 10 Hz
    split_deg: tuple[float, float] | None = None   # two laser blocks: upper ends / lower starts here

    def elevations(self) -> np.ndarray:
        """(n_beams,) float64 beam elevations in radians, top beam first.

        One block: equally spaced. Two blocks (HDL-64E): half the beams from ``elev_max_deg``
        to ``split_deg[0]``, half from ``split_deg[1]`` to ``elev_min_deg`` (denser at the top).
        """
        if self.split_deg is None:
            return np.deg2rad(np.linspace(self.elev_max_deg, self.elev_min_deg, self.n_beams))
        h = self.n_beams // 2
        up = np.linspace(self.elev_max_deg, self.split_deg[0], h)
        low = np.linspace(self.split_deg[1], self.elev_min_deg, self.n_beams - h)
        return np.deg2rad(np.r_[up, low])


@dataclass(frozen=True)
class CameraSpec:
    """A pinhole camera mounted at ``offset_m`` (lidar frame) looking along lidar yaw ``yaw_deg``."""

    name: str
    fx: float
    cx: float
    cy: float
    width: int
    height: int
    offset_m: tuple[float, float, float]
    yaw_deg: float = 0.0

    def P(self) -> np.ndarray:
        """(3, 4) float64 projection matrix [K | 0]."""
        return np.array([[self.fx, 0, self.cx, 0], [0, self.fx, self.cy, 0], [0, 0, 1, 0]], float)

    def T_cam_lidar(self) -> np.ndarray:
        """(4, 4) float64 true transform lidar -> camera."""
        a = np.deg2rad(self.yaw_deg)
        Rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
        R = R_CAM_LIDAR0 @ Rz.T
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = -R @ np.asarray(self.offset_m, float)
        return T


@dataclass(frozen=True)
class Rig:
    name: str
    lidar: LidarSpec
    cameras: tuple[CameraSpec, ...]
    multi_camera: bool = field(default=False)


KITTI = Rig("kitti", LidarSpec(64, 2.0, -24.8, 1.73, 120.0, split_deg=(-8.33, -8.83)),
            (CameraSpec("image_2", 721.5377, 609.5593, 172.854, 1242, 375, (0.27, 0.06, -0.08)),))


def _nusc_cam(name: str, yaw: float, f: float, cx: float, cy: float) -> CameraSpec:
    s = NUSC_SCALE
    a = np.deg2rad(yaw)
    return CameraSpec(name, f * s, cx * s, cy * s, int(1600 * s), int(900 * s),
                      (round(0.5 * np.cos(a), 6), round(0.5 * np.sin(a), 6), -0.33), yaw)


NUSCENES = Rig("nuscenes", LidarSpec(32, 10.67, -30.67, 1.84, 100.0), (
    _nusc_cam("CAM_FRONT", 0.0, 1266.4, 816.3, 491.5),
    _nusc_cam("CAM_FRONT_RIGHT", -55.0, 1260.5, 807.9, 495.3),
    _nusc_cam("CAM_BACK_RIGHT", -110.0, 1259.5, 807.3, 501.2),
    _nusc_cam("CAM_BACK", 180.0, 809.2, 829.2, 481.8),
    _nusc_cam("CAM_BACK_LEFT", 110.0, 1256.7, 792.1, 492.8),
    _nusc_cam("CAM_FRONT_LEFT", 55.0, 1272.6, 826.6, 479.8),
), multi_camera=True)

RIGS: dict[str, Rig] = {"kitti": KITTI, "nuscenes": NUSCENES}


def get_rig(name: str) -> Rig:
    if name not in RIGS:
        raise ValueError(f"unknown rig {name!r}; expected one of {sorted(RIGS)}")
    return RIGS[name]

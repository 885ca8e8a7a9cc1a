"""The data model: a lidar scan with its cameras, and projection into them.

Pipeline stage: data (paper §3.1: a lidar scan P_t and camera images I_k with
known calibration). Every later stage projects points through
:func:`project_points`, the one implementation of

    pixel ~ P · T_cam_lidar · [x y z 1]^T

(SemanticKITTI: ``P = P2``, ``T_cam_lidar = Tr``; KITTI object benchmark:
``T_cam_lidar = R0_rect · Tr_velo_to_cam``). :func:`check_projection` and :func:`check_rigid`
are the checks every calibration and pose reader applies to these matrices (the plausibility
checks built on them are in :mod:`sal_lite.data.checks`).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np


RIGID_TOL = 1e-3           # |R^T R - I| and |det R - 1| allowed in a rigid transform (KITTI Tr: 1e-7)


def check_projection(P: np.ndarray, where: str) -> None:
    """Raise ValueError naming ``where`` unless ``P`` (3, 4) is finite with an invertible left
    3x3 block (``K · R``: an all-zero or rank-deficient ``P`` projects nothing)."""
    P = np.asarray(P, np.float64)
    if not np.isfinite(P).all():
        raise ValueError(f"{where}: expected a finite 3x4 projection matrix, got NaN or inf")
    det = float(np.linalg.det(P[:, :3]))
    if not abs(det) > 1e-9 * max(1.0, float(np.abs(P[:, :3]).max()) ** 3):
        raise ValueError(f"{where}: expected a projection matrix K·[R|t] (invertible left 3x3 block), got a "
                         f"singular one (det {det:.3g}" + (", all zeros)" if not P.any() else ")"))


def check_rigid(T: np.ndarray, where: str) -> None:
    """Raise ValueError naming ``where`` unless ``T`` (4, 4) (or its top 3x4) is a finite rigid
    transform: a rotation (orthonormal, det +1) and a translation."""
    T = np.asarray(T, np.float64)
    if not np.isfinite(T).all():
        raise ValueError(f"{where}: expected a finite rigid transform, got NaN or inf")
    R = T[:3, :3]
    err = max(float(np.abs(R.T @ R - np.eye(3)).max()), abs(float(np.linalg.det(R)) - 1.0))
    if err > RIGID_TOL:
        kind = "all zeros" if not R.any() else f"rotation error {err:.3g}"
        raise ValueError(f"{where}: expected a rigid transform (a rotation and a translation), got "
                         f"a 3x3 block that is not a rotation ({kind})")
    if T.shape[0] == 4 and not np.allclose(T[3], [0, 0, 0, 1]):
        raise ValueError(f"{where}: expected a rigid transform, got a last row {T[3].tolist()} (expected [0, 0, 0, 1])")


@dataclass
class Camera:
    """One calibrated camera.

    name:        e.g. ``"image_2"`` (KITTI) or ``"CAM_FRONT"`` (nuScenes-like rig).
    image:       (H, W, 3) uint8 RGB, or None when only geometry is needed.
    P:           (3, 4) float64 projection matrix of the (rectified) camera.
    T_cam_lidar: (4, 4) float64 rigid transform lidar frame -> camera frame, metres.
    size:        (width, height) in pixels.
    """

    name: str
    P: np.ndarray
    T_cam_lidar: np.ndarray
    size: tuple[int, int]
    image: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.P = np.asarray(self.P, np.float64).reshape(3, 4)
        self.T_cam_lidar = np.asarray(self.T_cam_lidar, np.float64).reshape(4, 4)
        self.size = (int(self.size[0]), int(self.size[1]))
        if self.image is not None:
            h, w = self.image.shape[:2]
            if (w, h) != self.size or self.image.ndim != 3 or self.image.shape[2] != 3:
                raise ValueError(
                    f"camera {self.name}: image has shape {self.image.shape}, "
                    f"expected ({self.size[1]}, {self.size[0]}, 3)")

    @property
    def K(self) -> np.ndarray:
        """(3, 3) intrinsics (left block of P)."""
        return self.P[:, :3]

    @property
    def width(self) -> int:
        return self.size[0]

    @property
    def height(self) -> int:
        return self.size[1]


@dataclass
class Frame:
    """One lidar scan with optional labels and cameras.

    points:  (N, 4) float32, lidar frame, metres: x, y, z, remission.
    labels:  (N,) uint32 SemanticKITTI encoding ``(inst << 16) | sem`` (original ids), or None.
    cameras: calibrated cameras (possibly empty).
    pose:    (4, 4) float64 lidar -> world of this scan, or None.
    scan_id: e.g. ``"000012"``.
    meta:    free-form metadata (e.g. synthetic ground truth: instance names, true calibration).
    """

    points: np.ndarray
    labels: np.ndarray | None = None
    cameras: list[Camera] = field(default_factory=list)
    pose: np.ndarray | None = None
    scan_id: str = ""
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        pts = np.asarray(self.points)
        if pts.ndim != 2 or pts.shape[1] != 4:
            raise ValueError(f"scan {self.scan_id!r}: points must be (N, 4), got {pts.shape}")
        self.points = pts.astype(np.float32, copy=False)
        if self.labels is not None:
            lab = np.asarray(self.labels)
            if lab.shape != (len(pts),):
                raise ValueError(
                    f"scan {self.scan_id!r}: labels have shape {lab.shape}, expected ({len(pts)},)")
            self.labels = lab.astype(np.uint32, copy=False)

    @property
    def xyz(self) -> np.ndarray:
        """(N, 3) float32 lidar-frame coordinates, metres."""
        return self.points[:, :3]

    @property
    def sem(self) -> np.ndarray:
        """(N,) uint32 original semantic ids (requires labels)."""
        if self.labels is None:
            raise ValueError(f"scan {self.scan_id!r} has no labels")
        return self.labels & 0xFFFF

    @property
    def inst(self) -> np.ndarray:
        """(N,) uint32 instance ids (requires labels)."""
        if self.labels is None:
            raise ValueError(f"scan {self.scan_id!r} has no labels")
        return self.labels >> 16

    def camera(self, name: str) -> Camera:
        for cam in self.cameras:
            if cam.name == name:
                return cam
        raise KeyError(f"scan {self.scan_id!r} has no camera {name!r}; has {[c.name for c in self.cameras]}")


@dataclass
class Projection:
    """Result of projecting N points into one camera.

    uv:       (N, 2) float64 pixel coordinates (u = column, v = row); meaningless where not ``valid``.
    depth:    (N,) float64 depth along the camera's optical axis, metres.
    valid:    (N,) bool: in front of the camera (depth > min_depth) and inside the image.
    """

    uv: np.ndarray
    depth: np.ndarray
    valid: np.ndarray

    def pixels(self) -> tuple[np.ndarray, np.ndarray]:
        """Integer (row, col) of the valid points, each (M,) int64."""
        uv = self.uv[self.valid]
        return np.floor(uv[:, 1]).astype(np.int64), np.floor(uv[:, 0]).astype(np.int64)


def project_points(xyz: np.ndarray, camera: Camera, min_depth: float = 0.1) -> Projection:
    """Project lidar points into a camera: ``pixel ~ P · T_cam_lidar · [x y z 1]``.

    xyz: (N, 3) lidar frame, metres. Points with depth <= ``min_depth`` (behind or at
    the camera) or falling outside ``[0, W) x [0, H)`` are not ``valid``.
    """
    xyz = np.asarray(xyz, np.float64)
    if xyz.ndim != 2 or xyz.shape[1] < 3:
        raise ValueError(f"xyz must be (N, 3), got {xyz.shape}")
    xyz = xyz[:, :3]
    cam = xyz @ camera.T_cam_lidar[:3, :3].T + camera.T_cam_lidar[:3, 3]   # (N, 3) camera frame
    hom = cam @ camera.P[:, :3].T + camera.P[:, 3]                         # (N, 3)
    z = hom[:, 2]
    depth = cam[:, 2]
    front = (depth > min_depth) & (z > 1e-9)
    uv = np.full((len(xyz), 2), -1.0)
    uv[front] = hom[front, :2] / z[front, None]
    w, h = camera.size
    inside = front & (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
    return Projection(uv=uv, depth=depth, valid=inside)


def frustum_mask(frame: Frame, min_depth: float = 0.1) -> np.ndarray:
    """(N,) bool: points that project into at least one camera of the frame."""
    mask = np.zeros(len(frame.points), bool)
    for cam in frame.cameras:
        mask |= project_points(frame.xyz, cam, min_depth).valid
    return mask

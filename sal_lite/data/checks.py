"""Sanity checks of input data that would otherwise give silently wrong results.

Pipeline stage: data (paper §3.1: a lidar scan with calibrated cameras). The readers in
:mod:`sal_lite.data.kitti` check file *formats*; these functions check *plausibility*,
and every loader of the pseudo-label engine, ``predict`` and ``train`` calls them (via
:func:`check_sequence` once per sequence and :func:`load_frame` per scan):

* points: finite, within :data:`MAX_RANGE_M` of the sensor, remission in [0, 1] (KITTI
  convention; raw 0-255 intensities change the model's input and the ground filter
  silently, so they are refused with a hint to rescale the files);
* calibration: ``P`` a projection (its left 3x3 block invertible, not all zeros), each
  lidar->camera transform and pose rigid (a rotation and a translation, finite) —
  :func:`~sal_lite.data.frame.check_projection`, :func:`~sal_lite.data.frame.check_rigid`, which
  the readers apply (re-exported here);
* camera geometry: the principal point near the image centre (images at another size
  than the one ``P`` was made for, e.g. 80 % or half size: ``cx``, ``cy`` move off centre
  together);
* cameras present where a command needs them (``calib.txt`` and ``image_2/``, or
  ``cameras.json`` and its image folders);
* the lidar->camera transform: not its inverse (camera->lidar given by mistake) — the
  inverse both maps the lidar's up axis (+z) to image-up and projects more points.

Each check raises ``ValueError`` naming the file, the expectation and what it found.
Valid inputs (the shipped samples) pass silently.
"""
from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from .frame import RIGID_TOL, Camera, Frame, check_projection, check_rigid, project_points  # noqa: F401 (re-exported)

MAX_RANGE_M = 1000.0       # metres; no automotive lidar measures beyond ~300 m
REMISSION_RANGE = (0.0, 1.0)  # KITTI / SemanticKITTI remission convention
PRINCIPAL_TOL = 0.2        # |cx / W - 0.5| and |cy / H - 0.5| allowed (KITTI P2: 0.01, 0.04; nuScenes <= 0.06)
SCALE_TOL = 0.1            # |sqrt(2cx / W · 2cy / H) - 1| allowed (KITTI 0.05, nuScenes <= 0.07; 80 % images: 0.19)
NEAR_M = 80.0              # points nearer than this decide the transform check
MIN_POINTS = 100           # fewer points: the transform check is skipped


def check_points(points: np.ndarray, where: str) -> None:
    """Raise ValueError naming ``where`` unless ``points`` (N, 4) (x y z metres, remission)
    are finite, within :data:`MAX_RANGE_M` and have remission in [0, 1]."""
    pts = np.asarray(points)
    finite = np.isfinite(pts).all(1)
    if not finite.all():
        raise ValueError(f"{where}: expected finite points, got {int((~finite).sum())} of "
                         f"{len(pts)} with NaN or inf")
    far = (np.abs(pts[:, :3]) > MAX_RANGE_M).any(1)
    if far.any():
        raise ValueError(f"{where}: expected points within {MAX_RANGE_M:.0f} m of the sensor, got "
                         f"{int(far.sum())} of {len(pts)} beyond (max |coordinate| "
                         f"{float(np.abs(pts[:, :3]).max()):.3g} m)")
    lo, hi = REMISSION_RANGE
    if len(pts) and (pts[:, 3].min() < lo or pts[:, 3].max() > hi):
        rmax = float(pts[:, 3].max())
        hint = (f"; raw 0-255 intensities? divide column 4 by {255 if rmax <= 255 else rmax:.0f}"
                if rmax > hi else "")
        raise ValueError(f"{where}: expected remission (column 4) in [{lo:g}, {hi:g}] (KITTI), "
                         f"got {float(pts[:, 3].min()):.3g} .. {rmax:.3g}{hint}")


def check_camera_geometry(camera: Camera, where: str) -> None:
    """Raise ValueError naming ``where`` (the image folder) if the principal point of
    ``camera.P`` does not fit ``camera.size``: far from the centre on one axis, or off centre on
    both by the same factor (images resized after calibration, e.g. to 80 %)."""
    w, h = camera.size
    cx, cy = camera.P[0, 2] / camera.P[2, 2], camera.P[1, 2] / camera.P[2, 2]
    scale = np.sqrt(max(2 * cx / w * 2 * cy / h, 0.0))
    if abs(cx / w - 0.5) > PRINCIPAL_TOL or abs(cy / h - 0.5) > PRINCIPAL_TOL or abs(scale - 1) > SCALE_TOL:
        raise ValueError(f"{where}: expected images of about {2 * cx:.0f}x{2 * cy:.0f} px for the "
                         f"calibration's principal point (cx {cx:.1f}, cy {cy:.1f}) of camera "
                         f"{camera.name}, got {w}x{h}; the images were resized after calibration "
                         f"(scale P's first two rows with them)")


def projected_fraction(xyz: np.ndarray, cameras: list[Camera]) -> float:
    """Fraction of points (M, 3) that project into at least one camera (engine projection)."""
    hit = np.zeros(len(xyz), bool)
    for cam in cameras:
        hit |= project_points(xyz, cam).valid
    return float(hit.mean()) if len(xyz) else 0.0


def _up_in_image(cameras: list[Camera], inverse: bool) -> float:
    """Mean camera-y of the lidar's +z axis over the cameras (-1: lidar up is image up)."""
    rots = [np.linalg.inv(c.T_cam_lidar)[:3, :3] if inverse else c.T_cam_lidar[:3, :3] for c in cameras]
    return float(np.mean([r[1, 2] for r in rots]))


def check_transform(points: np.ndarray, cameras: list[Camera], where: str) -> None:
    """Raise ValueError naming ``where`` (the calibration file) if the lidar->camera
    transforms look inverted (camera->lidar given): the inverse maps lidar +z to image-up
    and projects more of the points within :data:`NEAR_M` m into the cameras. Warns when no
    point projects at all."""
    xyz = np.asarray(points)[:, :3]
    xyz = xyz[np.linalg.norm(xyz, axis=1) < NEAR_M]
    if not cameras or len(xyz) < MIN_POINTS:
        return
    given = projected_fraction(xyz, cameras)
    inv = [Camera(c.name, c.P, np.linalg.inv(c.T_cam_lidar), c.size) for c in cameras]
    inverse = projected_fraction(xyz, inv)
    if given < inverse and _up_in_image(cameras, False) > -0.5 and _up_in_image(cameras, True) < -0.5:
        raise ValueError(f"{where}: expected lidar->camera transforms, got what looks like "
                         f"camera->lidar: {given:.1%} of the points within {NEAR_M:.0f} m project "
                         f"into the cameras, {inverse:.1%} with the inverse transform, which also "
                         f"maps the lidar's up axis to image-up; give the inverse")
    if given == 0.0:
        warnings.warn(f"{where}: none of {len(xyz)} points within {NEAR_M:.0f} m projects into "
                      f"any camera; check the calibration", stacklevel=2)


def calibration_file(root: Path) -> Path:
    """The rig calibration file of a sequence folder (``cameras.json`` or ``calib.txt``)."""
    return root / "cameras.json" if (root / "cameras.json").is_file() else root / "calib.txt"


def check_sequence(seq, cameras: bool = True) -> None:
    """Check a sequence (a :class:`~sal_lite.data.kitti.Sequence` or its folder) before any
    computation: its first scan's points and, with ``cameras``, each camera's geometry and
    the transforms (on the first scan). Raises ValueError naming the file."""
    from .kitti import load_sequence
    seq = load_sequence(seq) if isinstance(seq, (str, Path)) else seq
    if not seq.scan_ids:
        return
    frame = load_frame(seq, seq.scan_ids[0], images=False, labels=False)
    if not cameras:
        return
    require_cameras(seq)
    for cam in seq.cameras:
        check_camera_geometry(cam, str(seq.root / seq.image_dirs.get(cam.name, cam.name)))
    check_transform(frame.points, seq.cameras, str(calibration_file(seq.root)))


def require_cameras(seq, why: str = "the command projects the scans into its cameras") -> None:
    """Raise FileNotFoundError naming what is missing unless ``seq`` has a calibrated camera
    (``calib.txt`` with images in ``image_2/``, or ``cameras.json``)."""
    if seq.cameras:
        return
    from .kitti import KITTI_CAMERA
    root, calib, images = seq.root, seq.root / "calib.txt", seq.root / KITTI_CAMERA
    if not calib.is_file():
        missing = f"{calib} (and no cameras.json)"
    else:
        missing = f"images in {images}/" + ("" if images.is_dir() else " (no such folder)")
    raise FileNotFoundError(f"{root}: expected calibrated cameras ({why}): calib.txt with images in "
                            f"{KITTI_CAMERA}/, or cameras.json; missing {missing}")


def load_frame(seq, sid: str, images: bool = True, labels: bool = True) -> Frame:
    """``seq.frame(sid, images, labels)`` with :func:`check_points` on its scan file."""
    frame = seq.frame(sid, images=images, labels=labels)
    check_points(frame.points, str(seq.root / "velodyne" / f"{sid}.bin"))
    return frame

"""Readers and writers for SemanticKITTI-format sequences (and KITTI object frames).

Pipeline stage: data (docs/design.md §4). Layout of one sequence folder::

    sequences/XX/
      velodyne/NNNNNN.bin     float32 (N, C): x y z remission [extra columns...], lidar frame
                              (x forward, y left, z up), metres; C = point_columns (default 4)
      labels/NNNNNN.label     uint32 (N,): (inst << 16) | sem, original label ids (optional)
      image_2/NNNNNN.png      front camera (KITTI rig); .png, .jpg or .jpeg
      calib.txt               P0..P3 and Tr (3x4 each); pixel = P2 · Tr · [x y z 1]
      poses.txt               optional: one 3x4 pose per scan (KITTI convention: camera-0 poses)
      cameras.json            multi-camera rig only, see :func:`sal_lite.data.rig.read_cameras_json`;
                              images then live in <image_dir>/NNNNNN.{png,jpg,jpeg}
      layout.json             optional: {"point_columns": C} for scans with C != 4 columns
                              (:func:`sal_lite.data.rig.read_layout`)
      meta/NNNNNN.json        optional per-scan metadata (synthetic ground truth)

Every reader checks its input and raises ``ValueError`` (``FileNotFoundError`` for a missing
file) naming the file and what was expected. Optional files the engine does not need
(``poses.txt``, ``meta/*.json``) that are malformed give one :class:`DataWarning` naming the
file and are ignored. Every writer writes atomically (:func:`sal_lite.utils.atomic_write`).
"""
from __future__ import annotations

import json
import warnings
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ..errors import ScanIndexError
from ..utils import atomic_write, read_text
from .frame import Camera, Frame, check_projection, check_rigid
from .rig import LAYOUT_FILE, POINT_COLUMNS, read_cameras_json, read_layout, write_layout  # noqa: F401 (re-exported)

KITTI_CAMERA = "image_2"
IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg")


class DataWarning(UserWarning):
    """An optional input file is malformed and is ignored (the message names it)."""


# --------------------------------------------------------------------------- scans
def read_bin(path: str | Path, columns: int = POINT_COLUMNS) -> np.ndarray:
    """Read a ``.bin`` scan: (N, columns) float32 (x y z remission first, lidar frame, metres).

    The column count comes from the dataset (``layout.json`` / ``--point-columns``), never from
    the file size. Errors on a size that is not a multiple of ``4 · columns`` bytes, or on
    non-finite values.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: scan file not found")
    if int(columns) < 4:
        raise ValueError(f"{path}: point_columns is {columns}, expected >= 4 (x y z remission ...)")
    size, row = path.stat().st_size, 4 * int(columns)
    if size == 0:
        raise ValueError(f"{path}: empty scan file (0 bytes), expected points of {columns} float32 columns")
    if size % row:
        raise ValueError(f"{path}: size {size} bytes is not a multiple of {row} "
                         f"({columns} float32 columns per point, x y z remission first); the file is "
                         f"truncated or has another column count (set point_columns in {LAYOUT_FILE} "
                         f"or --point-columns)")
    pts = np.fromfile(path, np.float32).reshape(-1, int(columns))
    if not np.isfinite(pts).all():
        bad = int((~np.isfinite(pts).all(1)).sum())
        raise ValueError(f"{path}: {bad} of {len(pts)} points contain NaN or inf")
    return pts


def write_bin(path: str | Path, points: np.ndarray) -> Path:
    pts = np.ascontiguousarray(points, np.float32)
    if pts.ndim != 2 or pts.shape[1] != 4:
        raise ValueError(f"{path}: points must be (N, 4), got {pts.shape}")
    return atomic_write(path, pts.tobytes())


def read_label(path: str | Path, n_points: int | None = None) -> np.ndarray:
    """Read a ``.label`` file: (N,) uint32. Checks the count against ``n_points``."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: label file not found")
    size = path.stat().st_size
    if size % 4:
        raise ValueError(f"{path}: size {size} bytes is not a multiple of 4 (uint32 per point)")
    lab = np.fromfile(path, np.uint32)
    if n_points is not None and len(lab) != n_points:
        raise ValueError(f"{path}: {len(lab)} labels, expected {n_points} (one per point of the scan)")
    return lab


def write_label(path: str | Path, labels: np.ndarray) -> Path:
    lab = np.ascontiguousarray(labels, np.uint32)
    if lab.ndim != 1:
        raise ValueError(f"{path}: labels must be (N,), got {lab.shape}")
    return atomic_write(path, lab.tobytes())


# --------------------------------------------------------------------------- images
def read_image(path: str | Path, expected_size: tuple[int, int] | None = None) -> np.ndarray:
    """Read a PNG or JPEG image as (H, W, 3) uint8 RGB; check (width, height) against ``expected_size``."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: image not found")
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise ValueError(f"{path}: not a readable image ({path.stat().st_size} bytes; "
                         f"expected PNG or JPEG)")
    img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    if expected_size is not None and (img.shape[1], img.shape[0]) != tuple(expected_size):
        raise ValueError(f"{path}: image is {img.shape[1]}x{img.shape[0]}, "
                         f"expected {expected_size[0]}x{expected_size[1]} (width x height)")
    return img


def image_path(folder: str | Path, scan_id: str) -> Path:
    """The image of ``scan_id`` in ``folder``: the first of ``NNNNNN.png / .jpg / .jpeg`` that exists."""
    folder = Path(folder)
    for ext in IMAGE_EXTENSIONS:
        p = folder / f"{scan_id}{ext}"
        if p.is_file():
            return p
    raise FileNotFoundError(f"{folder / scan_id}{IMAGE_EXTENSIONS[0]}: image not found "
                            f"(also tried {', '.join(IMAGE_EXTENSIONS[1:])})")


def write_image(path: str | Path, image: np.ndarray) -> Path:
    img = np.asarray(image)
    if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(f"{path}: image must be (H, W, 3) uint8 RGB, got {img.shape} {img.dtype}")
    ok, buf = cv2.imencode(".png", cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
    if not ok:  # pragma: no cover
        raise RuntimeError(f"{path}: PNG encoding failed")
    return atomic_write(path, buf.tobytes())


# --------------------------------------------------------------------------- calibration
def read_calib(path: str | Path) -> dict[str, np.ndarray]:
    """Parse a KITTI ``calib.txt`` (``key: v1 v2 ...`` lines) into flat float64 arrays."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: calibration file not found")
    out: dict[str, np.ndarray] = {}
    for n, line in enumerate(read_text(path, "a KITTI calib.txt ('KEY: values' lines)").splitlines(), 1):
        if not line.strip():
            continue
        if ":" not in line:
            raise ValueError(f"{path}:{n}: expected 'KEY: values', got {line[:40]!r}")
        key, vals = line.split(":", 1)
        try:
            out[key.strip()] = np.array([float(v) for v in vals.split()], np.float64)
        except ValueError as e:
            raise ValueError(f"{path}:{n}: non-numeric value in {key.strip()}") from e
        if not np.isfinite(out[key.strip()]).all():
            raise ValueError(f"{path}:{n}: {key.strip()} contains NaN or inf, expected finite numbers")
    return out


def _mat(calib: dict[str, np.ndarray], key: str, shape: tuple[int, int], path: Path) -> np.ndarray:
    if key not in calib:
        raise ValueError(f"{path}: calibration key {key!r} is missing (has {sorted(calib)})")
    v = calib[key]
    if v.size != shape[0] * shape[1]:
        raise ValueError(f"{path}: {key} has {v.size} values, expected {shape[0] * shape[1]} ({shape[0]}x{shape[1]})")
    return v.reshape(shape)


def _hom(m34: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :4] = m34
    return T


def calib_to_camera(calib: dict[str, np.ndarray], path: str | Path, size: tuple[int, int],
                    name: str = KITTI_CAMERA) -> Camera:
    """Camera from either calibration flavour.

    SemanticKITTI / odometry: ``P2`` and ``Tr`` -> T_cam_lidar = Tr.
    KITTI object benchmark: ``P2``, ``R0_rect``, ``Tr_velo_to_cam`` -> T = R0_rect · Tr_velo_to_cam.
    """
    path = Path(path)
    P2 = _mat(calib, "P2", (3, 4), path)
    if "Tr" in calib:
        T = _hom(_mat(calib, "Tr", (3, 4), path))
    elif "Tr_velo_to_cam" in calib:
        R0 = np.eye(4)
        R0[:3, :3] = _mat(calib, "R0_rect", (3, 3), path)
        T = R0 @ _hom(_mat(calib, "Tr_velo_to_cam", (3, 4), path))
    else:
        raise ValueError(f"{path}: calibration key 'Tr' (or 'Tr_velo_to_cam' + 'R0_rect') is missing "
                         f"(has {sorted(calib)})")
    check_projection(P2, f"{path}: P2")
    check_rigid(T, f"{path}: the lidar->camera transform ({'Tr' if 'Tr' in calib else 'R0_rect · Tr_velo_to_cam'})")
    return Camera(name=name, P=P2, T_cam_lidar=T, size=size)


def write_calib(path: str | Path, P2: np.ndarray, Tr: np.ndarray) -> Path:
    """Write a SemanticKITTI calib.txt. P0..P3 are all written (P0, P1, P3 = P2 for a mono rig)."""
    P2 = np.asarray(P2, np.float64).reshape(3, 4)
    Tr = np.asarray(Tr, np.float64)[:3, :4]
    fmt = lambda m: " ".join(f"{v:.12e}" for v in m.ravel())  # noqa: E731
    lines = [f"P{i}: {fmt(P2)}" for i in range(4)] + [f"Tr: {fmt(Tr)}"]
    return atomic_write(path, ("\n".join(lines) + "\n").encode())


def read_poses(path: str | Path) -> np.ndarray:
    """(S, 4, 4) float64 poses from a KITTI poses.txt (12 values a line)."""
    path = Path(path)
    text = read_text(path, "a KITTI poses.txt (12 numbers a line)")
    rows = [(n, l.split()) for n, l in enumerate(text.splitlines(), 1) if l.strip()]
    out = np.tile(np.eye(4), (len(rows), 1, 1))
    for i, (n, r) in enumerate(rows):
        if len(r) != 12:
            raise ValueError(f"{path}:{n}: {len(r)} values, expected 12 (a 3x4 pose)")
        try:
            out[i, :3, :4] = np.array(r, np.float64).reshape(3, 4)
        except ValueError:
            raise ValueError(f"{path}:{n}: non-numeric value in a pose line") from None
        check_rigid(out[i], f"{path}:{n}")
    return out


def write_poses(path: str | Path, poses: np.ndarray) -> Path:
    poses = np.asarray(poses, np.float64).reshape(-1, 4, 4)
    text = "".join(" ".join(f"{v:.12e}" for v in p[:3].ravel()) + "\n" for p in poses)
    return atomic_write(path, text.encode())


# --------------------------------------------------------------------------- sequences
@dataclass
class Sequence:
    """A SemanticKITTI-layout sequence folder; :meth:`frame` loads one scan.

    root: the ``sequences/XX`` folder. ``scan_ids`` are the stems of ``velodyne/*.bin``.
    point_columns: float32 columns per point in the ``.bin`` files (frames keep the first 4).
    """

    root: Path
    scan_ids: list[str]
    cameras: list[Camera]          # geometry only (image=None)
    image_dirs: dict[str, str]     # camera name -> image folder name
    poses_lidar: np.ndarray | None  # (S, 4, 4) lidar -> world, or None
    point_columns: int = POINT_COLUMNS

    def __len__(self) -> int:
        return len(self.scan_ids)

    def scan_id(self, index_or_id: int | str) -> str:
        """The scan id of an index (0..len-1) or an id; errors name the folder and the range."""
        if isinstance(index_or_id, str):
            if index_or_id not in self.scan_ids:
                raise FileNotFoundError(f"{self.root}: no scan {index_or_id!r} in velodyne/ "
                               f"(has {len(self)} scans: {_id_range(self.scan_ids)})")
            return index_or_id
        if not -len(self) <= int(index_or_id) < len(self):
            raise ScanIndexError(f"{self.root}: scan index {index_or_id} out of range; the sequence has "
                             f"{len(self)} scans (indices 0..{len(self) - 1}, ids {_id_range(self.scan_ids)})")
        return self.scan_ids[int(index_or_id)]

    def frame(self, index_or_id: int | str, images: bool = True, labels: bool = True) -> Frame:
        sid = self.scan_id(index_or_id)
        pts = read_bin(self.root / "velodyne" / f"{sid}.bin", self.point_columns)
        pts = np.ascontiguousarray(pts[:, :4])                        # (N, 4) x y z remission
        lab_path = self.root / "labels" / f"{sid}.label"
        lab = read_label(lab_path, len(pts)) if labels and lab_path.is_file() else None
        cams = []
        for c in self.cameras:
            img = read_image(image_path(self.root / self.image_dirs[c.name], sid), c.size) if images else None
            cams.append(Camera(c.name, c.P, c.T_cam_lidar, c.size, img))
        pose = None
        if self.poses_lidar is not None:
            i = self.scan_ids.index(sid)
            if i < len(self.poses_lidar):
                pose = self.poses_lidar[i]
        return Frame(points=pts, labels=lab, cameras=cams, pose=pose, scan_id=sid,
                     meta=_read_meta(self.root / "meta" / f"{sid}.json"))

    def __iter__(self):
        for sid in self.scan_ids:
            yield self.frame(sid)


def _id_range(ids: list[str]) -> str:
    return f"{ids[0]}..{ids[-1]}" if ids else "none"


def _read_meta(path: Path) -> dict:
    """Optional per-scan metadata; a malformed file warns (naming it) and is ignored."""
    if not path.is_file():
        return {}
    try:
        meta = json.loads(read_text(path, "a JSON object"))
    except json.JSONDecodeError as e:
        warnings.warn(f"{path}: not valid JSON ({e.msg} at line {e.lineno}); optional metadata ignored",
                      DataWarning, stacklevel=3)
        return {}
    except ValueError as e:                                      # a binary file
        warnings.warn(f"{e}; optional metadata ignored", DataWarning, stacklevel=3)
        return {}
    if not isinstance(meta, dict):
        warnings.warn(f"{path}: expected a JSON object, got {type(meta).__name__}; optional metadata ignored",
                      DataWarning, stacklevel=3)
        return {}
    return meta


def _image_size(folder: Path) -> tuple[int, int] | None:
    files = sorted(p for ext in IMAGE_EXTENSIONS for p in folder.glob(f"*{ext}"))
    if not files:
        return None
    img = read_image(files[0])
    return img.shape[1], img.shape[0]


def _read_optional_poses(path: Path, n_scans: int) -> np.ndarray | None:
    """poses.txt is optional for the engine: a malformed one warns (naming it) and is ignored."""
    if not path.is_file():
        return None
    try:
        poses = read_poses(path)
    except ValueError as e:
        warnings.warn(f"{e}; optional poses.txt ignored", DataWarning, stacklevel=3)
        return None
    if len(poses) != n_scans:
        warnings.warn(f"{path}: {len(poses)} poses for {n_scans} scans in velodyne/; scans beyond "
                      f"the poses have no pose", DataWarning, stacklevel=3)
    return poses


def load_sequence(root: str | Path, point_columns: int | None = None) -> Sequence:
    """Open a sequence folder (``.../sequences/XX``) in KITTI or multi-camera layout.

    point_columns: float32 columns per point of the ``.bin`` files; None = the folder's
    ``layout.json`` (:func:`read_layout`), else 4.
    """
    root = Path(root)
    if not (root / "velodyne").is_dir():
        raise FileNotFoundError(f"{root}: no velodyne/ folder; expected a SemanticKITTI sequence folder")
    cols = read_layout(root)["point_columns"] if point_columns is None else int(point_columns)
    scan_ids = sorted(p.stem for p in (root / "velodyne").glob("*.bin"))
    cameras: list[Camera] = []
    image_dirs: dict[str, str] = {}
    Tr = None
    if (root / "cameras.json").is_file():
        for cam, folder in read_cameras_json(root / "cameras.json"):
            cameras.append(cam)
            image_dirs[cam.name] = folder
    elif (root / "calib.txt").is_file():
        calib = read_calib(root / "calib.txt")
        Tr = _hom(_mat(calib, "Tr", (3, 4), root / "calib.txt")) if "Tr" in calib else None
        if Tr is not None:
            check_rigid(Tr, f"{root / 'calib.txt'}: the lidar->camera transform (Tr)")
        size = _image_size(root / KITTI_CAMERA)
        if size is not None:
            cameras.append(calib_to_camera(calib, root / "calib.txt", size))
            image_dirs[KITTI_CAMERA] = KITTI_CAMERA
    poses = _read_optional_poses(root / "poses.txt", len(scan_ids))
    if poses is not None and Tr is not None:  # KITTI poses are camera-0 poses: lidar = Tr^-1 · pose · Tr
        poses = np.linalg.inv(Tr) @ poses @ Tr
    return Sequence(root, scan_ids, cameras, image_dirs, poses, cols)


def write_frame(root: str | Path, frame: Frame, multi_camera: bool | None = None) -> None:
    """Write one frame into a sequence folder (scan, labels, images, meta).

    Calibration (``calib.txt`` or ``cameras.json``) is written by :func:`write_rig`.
    """
    root = Path(root)
    sid = frame.scan_id or "000000"
    write_bin(root / "velodyne" / f"{sid}.bin", frame.points)
    if frame.labels is not None:
        write_label(root / "labels" / f"{sid}.label", frame.labels)
    multi = (len(frame.cameras) > 1) if multi_camera is None else multi_camera
    for cam in frame.cameras:
        if cam.image is not None:
            folder = cam.name if multi else KITTI_CAMERA
            write_image(root / folder / f"{sid}.png", cam.image)
    if frame.meta:
        atomic_write(root / "meta" / f"{sid}.json", json.dumps(frame.meta, indent=1, sort_keys=True).encode())


def write_rig(root: str | Path, cameras: list[Camera], multi_camera: bool | None = None) -> None:
    """Write the calibration of a rig: ``calib.txt`` (one camera) or ``cameras.json`` (several)."""
    root = Path(root)
    multi = (len(cameras) > 1) if multi_camera is None else multi_camera
    if not multi:
        write_calib(root / "calib.txt", cameras[0].P, cameras[0].T_cam_lidar)
        return
    spec = {"cameras": [{"name": c.name, "image_dir": c.name, "P": c.P.tolist(),
                         "T_cam_lidar": c.T_cam_lidar.tolist(), "size": list(c.size)} for c in cameras]}
    atomic_write(root / "cameras.json", json.dumps(spec, indent=1).encode())


def write_lidar_poses(root: str | Path, poses_lidar: np.ndarray, Tr: np.ndarray | None) -> Path:
    """Write lidar->world poses to poses.txt, converting to KITTI camera-0 poses when ``Tr`` is given."""
    poses = np.asarray(poses_lidar, np.float64).reshape(-1, 4, 4)
    if Tr is not None:
        Tr = np.asarray(Tr, np.float64)
        poses = Tr @ poses @ np.linalg.inv(Tr)
    return write_poses(Path(root) / "poses.txt", poses)


# --------------------------------------------------------------------------- KITTI object frame
@dataclass
class KittiObject:
    """One line of a KITTI object ``label_2.txt`` (camera frame, metres)."""

    type: str
    box2d: np.ndarray      # (4,) x1 y1 x2 y2 pixels
    dims: np.ndarray       # (3,) h w l
    location: np.ndarray   # (3,) x y z, bottom centre, rectified camera frame
    rotation_y: float

    def corners_cam(self) -> np.ndarray:
        """(8, 3) box corners in the rectified camera frame."""
        h, w, l = self.dims
        x = np.array([1, 1, -1, -1, 1, 1, -1, -1]) * l / 2
        y = np.array([0, 0, 0, 0, -1, -1, -1, -1]) * h
        z = np.array([1, -1, -1, 1, 1, -1, -1, 1]) * w / 2
        c, s = np.cos(self.rotation_y), np.sin(self.rotation_y)
        R = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
        return (R @ np.stack([x, y, z])).T + self.location

    def contains(self, xyz_cam: np.ndarray) -> np.ndarray:
        """(N,) bool: the points (rectified camera frame, metres) inside the 3D box."""
        h, w, l = self.dims
        c, s = np.cos(self.rotation_y), np.sin(self.rotation_y)
        d = np.asarray(xyz_cam, np.float64) - self.location
        u, v = c * d[:, 0] - s * d[:, 2], s * d[:, 0] + c * d[:, 2]      # along the length / the width
        return (np.abs(u) <= l / 2) & (np.abs(v) <= w / 2) & (d[:, 1] <= 0) & (d[:, 1] >= -h)


def read_kitti_objects(path: str | Path) -> list[KittiObject]:
    path = Path(path)
    out = []
    for n, line in enumerate(read_text(path, "a KITTI label_2.txt").splitlines(), 1):
        f = line.split()
        if not f:
            continue
        if len(f) < 15:
            raise ValueError(f"{path}:{n}: {len(f)} columns, expected 15")
        v = np.array(f[1:15], np.float64)
        out.append(KittiObject(f[0], v[3:7], v[7:10], v[10:13], float(v[13])))
    return out


def load_kitti_object_frame(folder: str | Path) -> tuple[Frame, list[KittiObject]]:
    """Load a KITTI 3D-object frame folder (velodyne.bin, image_2.png, calib.txt, label_2.txt)."""
    folder = Path(folder)
    pts = read_bin(folder / "velodyne.bin")
    img = read_image(folder / "image_2.png")
    cam = calib_to_camera(read_calib(folder / "calib.txt"), folder / "calib.txt",
                          (img.shape[1], img.shape[0]))
    cam.image = img
    objs = read_kitti_objects(folder / "label_2.txt") if (folder / "label_2.txt").is_file() else []
    return Frame(points=pts, cameras=[cam], scan_id=folder.name), objs

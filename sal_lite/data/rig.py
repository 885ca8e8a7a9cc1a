"""Rig and layout files of a sequence folder: ``cameras.json`` (multi-camera calibration) and
``layout.json`` (float32 columns per point).

Pipeline stage: data (paper §3.1: calibrated cameras around a lidar). Read by
:func:`sal_lite.data.kitti.load_sequence`; every error names the file, the camera, the key,
the expected and the actual shape.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..utils import atomic_write, read_text, relative_name
from .frame import Camera, check_projection, check_rigid

POINT_COLUMNS = 4                          # SemanticKITTI: x y z remission
LAYOUT_FILE = "layout.json"


def read_cameras_json(path: str | Path) -> list[tuple[Camera, str]]:
    """Read a multi-camera rig: a list of (camera geometry, image folder name).

    Accepted forms: ``{"cameras": [CAM, ...]}`` (what :func:`write_rig` writes) or a bare
    ``[CAM, ...]``. Each CAM is ``{"name": str, "P": 3x4 | "K": 3x3, "T_cam_lidar": 4x4,
    "size": [W, H], "image_dir": str (optional, default name)}``; ``K`` stands for
    ``P = K · [I | 0]``. P/K in pixels, T_cam_lidar lidar -> camera frame, metres.
    ``image_dir`` (or the name) must be a relative path inside the sequence folder (no
    ``..``, not absolute): a ValueError naming the file otherwise.
    """
    path = Path(path)
    try:
        spec = json.loads(read_text(path, 'a JSON rig description {"cameras": [...]}'))
    except json.JSONDecodeError as e:
        raise ValueError(f"{path}: not valid JSON ({e.msg} at line {e.lineno}, column {e.colno}); "
                         f'expected {{"cameras": [...]}} or a list of cameras') from None
    cams = spec.get("cameras") if isinstance(spec, dict) else spec
    if not isinstance(cams, list) or not cams:
        raise ValueError(f'{path}: expected {{"cameras": [...]}} or a non-empty list of cameras, '
                         f"got {type(spec).__name__}" + (f" with keys {sorted(spec)}" if isinstance(spec, dict) else ""))
    return [_camera_entry(c, i, path) for i, c in enumerate(cams)]


def _camera_entry(c, i: int, path: Path) -> tuple[Camera, str]:
    """One camera of cameras.json, each key checked (name, P or K, T_cam_lidar, size)."""
    if not isinstance(c, dict):
        raise ValueError(f"{path}: camera {i} is a {type(c).__name__}, expected an object with "
                         f"name, P (or K), T_cam_lidar, size")
    where = f"{path}: camera {i} ({c.get('name', '?')!r})"
    for key in ("name", "T_cam_lidar", "size"):
        if key not in c:
            raise ValueError(f"{where}: key {key!r} is missing (has {sorted(c)})")
    if "P" in c:
        P = _json_matrix(c["P"], (3, 4), f"{where}: key 'P'")
    elif "K" in c:
        P = np.c_[_json_matrix(c["K"], (3, 3), f"{where}: key 'K'"), np.zeros(3)]
    else:
        raise ValueError(f"{where}: key 'P' (3x4) or 'K' (3x3) is missing (has {sorted(c)})")
    check_projection(P, f"{where}: key " + ("'P'" if "P" in c else "'K'"))
    T = _json_matrix(c["T_cam_lidar"], (4, 4), f"{where}: key 'T_cam_lidar'")
    check_rigid(T, f"{where}: key 'T_cam_lidar'")
    size = c["size"]
    if (not isinstance(size, list) or len(size) != 2 or not all(isinstance(v, int) and v > 0 for v in size)):
        raise ValueError(f"{where}: key 'size' is {size!r}, expected [width, height] (two positive integers, pixels)")
    image_dir = relative_name(c.get("image_dir", c["name"]), f"{where}: key 'image_dir' (the image folder, "
                              f"relative to the sequence folder)")
    return Camera(str(c["name"]), P, T, tuple(size)), image_dir


def _json_matrix(value, shape: tuple[int, int], where: str) -> np.ndarray:
    """A nested JSON list -> float64 array of ``shape``, or ValueError naming ``where``."""
    try:
        m = np.array(value, np.float64)
    except (ValueError, TypeError):
        raise ValueError(f"{where}: not a numeric {shape[0]}x{shape[1]} matrix (ragged or non-numeric rows)") from None
    if m.shape != shape:
        raise ValueError(f"{where}: has shape {m.shape}, expected {shape}")
    if not np.isfinite(m).all():
        raise ValueError(f"{where}: contains NaN or inf")
    return m


def read_layout(root: str | Path) -> dict:
    """The optional ``layout.json`` of a sequence folder: ``{"point_columns": C}`` (C >= 4).

    Absent -> ``{"point_columns": 4}`` (SemanticKITTI).
    """
    path = Path(root) / LAYOUT_FILE
    if not path.is_file():
        return {"point_columns": POINT_COLUMNS}
    try:
        spec = json.loads(read_text(path, 'a JSON object {"point_columns": C}'))
    except json.JSONDecodeError as e:
        raise ValueError(f"{path}: not valid JSON ({e.msg} at line {e.lineno}); "
                         f'expected {{"point_columns": C}}') from None
    cols = spec.get("point_columns", POINT_COLUMNS) if isinstance(spec, dict) else None
    if not isinstance(cols, int) or isinstance(cols, bool) or cols < 4:
        raise ValueError(f"{path}: point_columns is {cols!r}, expected an integer >= 4 "
                         f"(x y z remission, then any extra columns)")
    return {"point_columns": cols}


def write_layout(root: str | Path, point_columns: int) -> Path:
    """Write ``layout.json`` (only needed when the scans do not have 4 columns)."""
    return atomic_write(Path(root) / LAYOUT_FILE, json.dumps({"point_columns": int(point_columns)}).encode())

"""The synthetic sensor world: render one scan in memory, or write a SemanticKITTI-layout sequence.

Pipeline stage: data (docs/design.md §5; paper §3.1 input: lidar scan P_t + calibrated images I_k).
The ego car drives along world +x in the right lane (y = -1.75 m) at
``ego_speed_mps``; scan k is the sweep centred on ``t_ref = k · scan_interval_s``
(the instant its cameras fire, when the lidar faces forward). Realism knobs, all
seeded and recorded in ``frame.meta``:

* calibration error: the calibration handed out (``Camera.T_cam_lidar``, written to
  ``calib.txt`` / ``cameras.json``) is ``ΔT · T_true`` with ΔT a rotation of
  ``calib_rot_deg`` about a random axis perpendicular to the optical axis (so image
  points move by ≈ f · angle pixels) and a translation of ``calib_trans_m`` in a random
  direction; the true pose is in ``meta["T_cam_lidar_true"]``;
* rolling shutter with ego motion (see :mod:`.lidar`), range noise (Gaussian, metres),
  dropouts (fraction of rays lost).
"""
from __future__ import annotations

import dataclasses
import os
from functools import lru_cache

import numpy as np

# Open3D 0.20 switches to its WebRTC window system (and prints three lines) when imported in
# Jupyter unless this is "true"; we only ray-cast, never open a window.
os.environ.setdefault("OPEN3D_DISABLE_WEB_VISUALIZER", "true")
import open3d as o3d  # noqa: E402

from .rigs import CameraSpec, Rig
from .scene import build_street

EGO_Y = -1.75          # right lane centre, metres
VIEW_M = 130.0         # street built within ±VIEW_M of the ego (lidar range 120 m)
DEFAULT_AZIMUTH = {"kitti": 1024, "nuscenes": 1024}


class _Caster:
    """An Open3D RaycastingScene over one stretch of street, with numpy in/out."""

    def __init__(self, mesh: dict) -> None:
        self.mesh = mesh
        self.scene = o3d.t.geometry.RaycastingScene()
        self.scene.add_triangles(o3d.core.Tensor(mesh["vertices"]), o3d.core.Tensor(mesh["triangles"]))

    @staticmethod
    def _rays(o: np.ndarray, d: np.ndarray) -> o3d.core.Tensor:
        return o3d.core.Tensor(np.ascontiguousarray(np.c_[o, d], np.float32))

    def cast(self, o: np.ndarray, d: np.ndarray) -> dict[str, np.ndarray]:
        r = self.scene.cast_rays(self._rays(o, d))
        t = r["t_hit"].numpy().astype(np.float64)
        prim = r["primitive_ids"].numpy().astype(np.int64)
        prim[~np.isfinite(t)] = 0
        return {"t_hit": t, "prim": prim, "normal": r["primitive_normals"].numpy()}

    def cast_tp(self, o: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        h = self.cast(o, d)
        return h["t_hit"], h["prim"]

    def occluded(self, o: np.ndarray, d: np.ndarray) -> np.ndarray:
        if len(o) == 0:
            return np.zeros(0, bool)
        return self.scene.test_occlusions(self._rays(o, d), tnear=0.0, tfar=500.0).numpy().astype(bool)


@lru_cache(maxsize=4)
def _caster(seed: int, j0: int, j1: int) -> tuple[_Caster, dict]:
    mesh, inst = build_street(seed, j0 * 40.0, j1 * 40.0)
    return _Caster(mesh), inst


def world_at(seed: int, x: float) -> tuple[_Caster, dict]:
    """Ray caster and instance table of the street around world x (cached)."""
    return _caster(int(seed), int(np.floor((x - VIEW_M) / 40.0)), int(np.floor((x + VIEW_M) / 40.0)))


def sun_direction(seed: int) -> np.ndarray:
    """(3,) unit world vector towards the sun: azimuth uniform, elevation 25°..55° (seeded)."""
    rng = np.random.default_rng([int(seed), 7])
    az, el = rng.uniform(-np.pi, np.pi), np.deg2rad(rng.uniform(25, 55))
    return np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    a = axis / np.linalg.norm(axis)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def calib_error(seed: int, k: int, rot_deg: float, trans_m: float) -> tuple[np.ndarray, dict]:
    """ΔT (4, 4) for camera k (fixed per seed: a miscalibrated rig stays miscalibrated)."""
    rng = np.random.default_rng([int(seed), 5, k])
    phi = rng.uniform(0, 2 * np.pi)
    axis = np.array([np.cos(phi), np.sin(phi), 0.0])            # ⟂ optical axis (camera z)
    tdir = rng.normal(size=3)
    tdir /= np.linalg.norm(tdir)
    dT = np.eye(4)
    dT[:3, :3] = _rotation(axis, np.deg2rad(rot_deg))
    dT[:3, 3] = tdir * trans_m
    return dT, {"axis_cam": axis.round(6).tolist(), "trans_dir_cam": tdir.round(6).tolist()}


def ego_pose(rig: Rig, t: np.ndarray | float, speed: float) -> np.ndarray:
    """(M, 3) world positions of the lidar at times t (s); the lidar axes equal the world axes."""
    t = np.atleast_1d(np.asarray(t, float))
    return np.c_[speed * t, np.full(len(t), EGO_Y), np.full(len(t), rig.lidar.height_m)]


def scaled(cam: CameraSpec, s: float) -> CameraSpec:
    """The camera with its image (and intrinsics) scaled by s (for fast tests)."""
    if s == 1.0:
        return cam
    if not 0.01 <= s <= 4:
        raise ValueError(f"image_scale must be in [0.01, 4], got {s}")
    return dataclasses.replace(cam, fx=cam.fx * s, cx=cam.cx * s, cy=cam.cy * s,
                               width=max(int(round(cam.width * s)), 8), height=max(int(round(cam.height * s)), 8))

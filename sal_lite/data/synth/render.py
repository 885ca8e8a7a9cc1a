"""Render one synthetic scan in memory: lidar sweep + camera images + 2D ground truth.

Pipeline stage: data (docs/design.md §5; paper §3.1). :func:`render_frame` is the
public entry point the notebooks call (e.g. to sweep the calibration error);
:func:`render_frame_gt` also returns the per-pixel 2D ground truth. Both are
deterministic functions of their arguments. The expensive part (ray casting,
shading) does not depend on the calibration error and is cached for the last
four scans, so sweeping ``calib_rot_deg`` / ``calib_trans_m`` costs milliseconds.
"""
from __future__ import annotations

import copy
from functools import lru_cache

import numpy as np

from ..frame import Camera, Frame
from ..labels import encode_labels
from . import camera as C
from . import materials as M
from .lidar import cast_sweep
from .rigs import get_rig
from .world import DEFAULT_AZIMUTH, calib_error, ego_pose, scaled, sun_direction, world_at

GENERATOR_VERSION = "synth-1"

#: named realism settings (keyword arguments of :func:`render_frame_gt`)
PRESETS: dict[str, dict] = {
    "samples": {                      # the shipped data_samples/ (modest realism, see their READMEs)
        "calib_rot_deg": 0.3,         # a good but imperfect extrinsic calibration
        "calib_trans_m": 0.02,        # 2 cm translation error
        "rolling_shutter": True,      # points time-stamped across the 0.1 s sweep
        "ego_speed_mps": 10.0,        # 36 km/h urban driving
        "range_noise_m": 0.02,        # HDL-64E datasheet accuracy class (< 2 cm)
        "dropout": 0.05,              # 5 % of rays lost at random
    },
    "ideal": {                        # a perfect sensor: isolates one effect at a time
        "calib_rot_deg": 0.0, "calib_trans_m": 0.0, "rolling_shutter": False,
        "ego_speed_mps": 10.0, "range_noise_m": 0.0, "dropout": 0.0,
    },
}


def _T_world(rig, x_lidar: np.ndarray, T_cam_lidar: np.ndarray | None = None) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = x_lidar
    return T if T_cam_lidar is None else T @ np.linalg.inv(T_cam_lidar)


def _lidar(caster, rig, t_ref, speed, azimuth_steps, rolling_shutter, rng, range_noise_m, dropout):
    """Sweep -> points (N, 4) float32 lidar frame, sem (N,), inst (N,)."""
    def sensor_at(t):
        return ego_pose(rig, t_ref + t, speed), np.eye(3)

    mesh = caster.mesh
    sw = cast_sweep(caster.cast_tp, rig.lidar, sensor_at, azimuth_steps, rolling_shutter, rng,
                    range_noise_m, dropout, keep_prob=lambda prim: M.RETURN_PROB[mesh["mat"][prim]])
    origins = ego_pose(rig, t_ref + sw["t"], speed)
    p_world = origins + sw["xyz"]               # lidar axes = world axes
    rem = M.remission(mesh["mat"][sw["prim"]], p_world, rng)
    pts = np.c_[sw["xyz"], rem].astype(np.float32)
    return pts, mesh["sem"][sw["prim"]], mesh["inst"][sw["prim"]], sw["t"]


def render_frame_gt(rig: str = "kitti", seed: int = 0, scan_index: int = 0, calib_rot_deg: float = 0.0,
                    calib_trans_m: float = 0.0, rolling_shutter: bool = True, ego_speed_mps: float = 10.0,
                    range_noise_m: float = 0.02, dropout: float = 0.05, azimuth_steps: int | None = None,
                    scan_interval_s: float = 0.5, image_scale: float = 1.0, shadows: bool = True,
                    ) -> tuple[Frame, dict[str, tuple[np.ndarray, np.ndarray]]]:
    """Render scan ``scan_index`` of the street of ``seed`` seen by ``rig``.

    Returns ``(frame, gt2d)``:

    * ``frame.points`` (N, 4) float32 lidar frame (x fwd, y left, z up), metres + remission;
      ``frame.labels`` (N,) uint32 ``inst << 16 | sem`` (original SemanticKITTI ids; things and
      out-of-vocabulary objects carry an instance id > 0, stuff 0); ``frame.cameras`` with images
      and the *written* (possibly erroneous) calibration; ``frame.pose`` (4, 4) lidar -> world at
      the camera instant; ``frame.meta`` JSON-safe metadata (instances, true calibration, knobs).
    * ``gt2d[camera_name] = (sem (H, W) uint16, inst (H, W) uint16)``, 0 = sky / stuff.

    Knobs (module :mod:`.world`): calibration error ``calib_rot_deg`` (°) / ``calib_trans_m`` (m),
    ``rolling_shutter``, ``ego_speed_mps``, ``range_noise_m`` (σ, m), ``dropout`` (fraction),
    ``azimuth_steps`` (lidar columns, default 1024), ``scan_interval_s`` (time between scans),
    ``image_scale`` (smaller images for fast tests), ``shadows``. ``PRESETS["samples"]`` holds
    the settings of the shipped samples: ``render_frame_gt("kitti", 0, 3, **PRESETS["samples"])``
    reproduces scan 3 of ``data_samples/kitti`` exactly.
    """
    R = get_rig(rig)
    _check(seed, scan_index, ego_speed_mps, range_noise_m, scan_interval_s)
    az = int(azimuth_steps or DEFAULT_AZIMUTH[R.name])
    core = _render_scan(R.name, int(seed), int(scan_index), bool(rolling_shutter), float(ego_speed_mps),
                        float(range_noise_m), float(dropout), az, float(scan_interval_s), float(image_scale),
                        bool(shadows))
    cams, T_true, err = [], {}, {}
    for k, (spec, Tt) in enumerate(zip(core["specs"], core["T_true"])):
        dT, err[spec.name] = calib_error(seed, k, calib_rot_deg, calib_trans_m)
        cams.append(Camera(spec.name, spec.P(), dT @ Tt, (spec.width, spec.height), core["images"][k].copy()))
        T_true[spec.name] = Tt.tolist()
    meta = {
        "generator": GENERATOR_VERSION, "rig": R.name, "seed": int(seed), "scan_index": int(scan_index),
        "t_ref_s": core["t_ref"], "sweep_period_s": R.lidar.period_s, "rolling_shutter": bool(rolling_shutter),
        "ego_speed_mps": float(ego_speed_mps), "range_noise_m": float(range_noise_m), "dropout": float(dropout),
        "azimuth_steps": az, "n_beams": R.lidar.n_beams, "image_scale": float(image_scale),
        "calib_error": {"rot_deg": float(calib_rot_deg), "trans_m": float(calib_trans_m), "per_camera": err},
        "T_cam_lidar_true": T_true, "sun_dir_world": sun_direction(seed).round(6).tolist(), "shadows": bool(shadows),
        "instances": copy.deepcopy(core["instances"]),
        "point_time": "t = t_ref - atan2(y, x) / (2 pi) * sweep_period_s (0 for every point if no rolling shutter)",
    }
    frame = Frame(points=core["points"].copy(), labels=core["labels"].copy(), cameras=cams,
                  pose=core["pose"].copy(), scan_id=f"{scan_index:06d}", meta=meta)
    return frame, {name: (s.copy(), i.copy()) for name, (s, i) in core["gt2d"].items()}


@lru_cache(maxsize=4)
def _render_scan(rig: str, seed: int, scan_index: int, rolling_shutter: bool, speed: float, noise: float,
                 dropout: float, az: int, interval: float, image_scale: float, shadows: bool) -> dict:
    """Everything that does not depend on the calibration error (cached: error sweeps are cheap)."""
    R = get_rig(rig)
    t_ref = scan_index * interval
    x_lidar = ego_pose(R, t_ref, speed)[0]
    caster, instances = world_at(seed, x_lidar[0])
    rng = np.random.default_rng([seed, scan_index, 11])
    pts, sem, inst, _ = _lidar(caster, R, t_ref, speed, az, rolling_shutter, rng, noise, dropout)
    sun = sun_direction(seed)
    specs, T_true, images, gt2d = [], [], [], {}
    for spec in R.cameras:
        spec = scaled(spec, image_scale)
        Tt = spec.T_cam_lidar()
        out = C.render(caster.cast, caster.occluded, caster.mesh, spec, _T_world(R, x_lidar, Tt), sun, shadows,
                       salt=seed)
        specs.append(spec)
        T_true.append(Tt)
        images.append(out["image"])
        gt2d[spec.name] = (out["sem"], out["inst"])
    seen = set(np.unique(inst).tolist()) | {int(i) for _, i2 in gt2d.values() for i in np.unique(i2)}
    return {"points": pts, "labels": encode_labels(sem, inst), "pose": _T_world(R, x_lidar), "t_ref": float(t_ref),
            "specs": specs, "T_true": T_true, "images": images, "gt2d": gt2d,
            "instances": {str(i): instances[i] for i in sorted(seen - {0})}}


def render_frame(rig: str = "kitti", seed: int = 0, scan_index: int = 0, calib_rot_deg: float = 0.0,
                 calib_trans_m: float = 0.0, rolling_shutter: bool = True, **knobs) -> Frame:
    """:func:`render_frame_gt` without the 2D ground truth (same arguments)."""
    return render_frame_gt(rig, seed, scan_index, calib_rot_deg, calib_trans_m, rolling_shutter, **knobs)[0]


def _check(seed, scan_index, speed, noise, interval) -> None:
    for name, v in (("seed", seed), ("scan_index", scan_index)):
        if int(v) != v or v < 0:
            raise ValueError(f"{name} must be a non-negative integer, got {v!r}")
    for name, v in (("ego_speed_mps", speed), ("range_noise_m", noise), ("scan_interval_s", interval)):
        if not np.isfinite(v) or v < 0:
            raise ValueError(f"{name} must be finite and >= 0, got {v!r}")


def render_camera_views(rig: str = "kitti", seed: int = 0, scan_index: int = 0, image_scale: float = 1.0,
                        shadows: bool = True, ego_speed_mps: float = 10.0,
                        scan_interval_s: float = 0.5) -> list[dict[str, np.ndarray]]:
    """The camera images of one scan and their per-pixel 2D ground truth, without the lidar sweep.

    For image-only uses (training LiteSAM, :mod:`sal_lite.masks.litesam_data`): the same
    images :func:`render_frame_gt` renders for these arguments (pixel-identical), at a
    fraction of the cost. Returns one dict per camera of the rig: ``name``, ``image``
    (H, W, 3) uint8 RGB, ``sem`` / ``inst`` (H, W) uint16 (original label id, instance id;
    0 = sky / stuff), ``part`` / ``group`` (H, W) uint32 (mesh primitive and structure ids,
    see :mod:`.mesh`; 0 = sky), ``depth`` (H, W) float32 metres (0 = sky).
    """
    R = get_rig(rig)
    _check(seed, scan_index, ego_speed_mps, 0.0, scan_interval_s)
    t_ref = scan_index * scan_interval_s
    x_lidar = ego_pose(R, t_ref, ego_speed_mps)[0]
    caster, _ = world_at(int(seed), x_lidar[0])
    sun = sun_direction(int(seed))
    views = []
    for spec in R.cameras:
        spec = scaled(spec, image_scale)
        out = C.render(caster.cast, caster.occluded, caster.mesh, spec, _T_world(R, x_lidar, spec.T_cam_lidar()),
                       sun, shadows, salt=int(seed))
        views.append({"name": spec.name, **out})
    return views

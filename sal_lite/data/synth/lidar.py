"""Spinning-lidar simulation: beams, rolling shutter with ego motion, range noise, dropouts.

Pipeline stage: data (docs/design.md §5; the rolling shutter is the cause of the
"bleeding edges" that SAL's DBSCAN refinement fixes, paper §3.2).

Sweep timing: the head turns clockwise seen from above, azimuth
``az = atan2(y, x)`` (lidar frame) goes from +π (behind) through 0 (forward,
the instant ``t_ref`` the camera fires) to -π, so a point's firing time is

    t = t_ref - az / (2π) · period_s          (seconds)

and can be recovered from any written point with :func:`point_times`.
With the rolling shutter on, each azimuth column is cast from where the
sensor is at its firing time and written in that moving sensor frame (no
motion compensation, like raw KITTI / nuScenes sweeps). The remission is a
per-material reflectivity (``materials.remission``; road paint is bright).
"""
from __future__ import annotations

import numpy as np

from .rigs import LidarSpec


def ray_directions(spec: LidarSpec, azimuth_steps: int) -> tuple[np.ndarray, np.ndarray]:
    """Unit ray directions in the lidar frame, column (azimuth) major.

    Returns dirs (A·B, 3) float64 and az (A·B,) float64 radians, azimuth going from
    just below +π to -π (firing order), B = ``spec.n_beams``.
    """
    if azimuth_steps < 8:
        raise ValueError(f"azimuth_steps must be >= 8, got {azimuth_steps}")
    az = np.pi - (np.arange(azimuth_steps) + 0.5) * (2 * np.pi / azimuth_steps)   # (A,)
    el = spec.elevations()                                                          # (B,)
    a, e = np.meshgrid(az, el, indexing="ij")                                       # (A, B)
    d = np.stack([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)], -1)
    return d.reshape(-1, 3), a.ravel()


def point_times(points: np.ndarray, period_s: float = 0.1) -> np.ndarray:
    """(N,) float64 firing time of each point relative to the camera instant, seconds."""
    az = np.arctan2(points[:, 1], points[:, 0])
    return -az / (2 * np.pi) * period_s


def cast_sweep(cast, spec: LidarSpec, sensor_at, azimuth_steps: int, rolling_shutter: bool,
               rng: np.random.Generator, range_noise_m: float, dropout: float,
               keep_prob=None) -> dict[str, np.ndarray]:
    """Cast one sweep and return the measured points with the ids of the triangles they hit.

    cast:      ``cast(origins (M,3), dirs (M,3)) -> (t_hit (M,), prim_id (M,))`` in world frame.
    sensor_at: ``sensor_at(t (M,)) -> (origins (M,3), R_world_lidar (3,3))`` sensor pose at time t.
    Returns ``xyz`` (N,3) float64 lidar frame (moving frame if rolling shutter), ``prim`` (N,)
    int64, ``t`` (N,) float64 seconds relative to t_ref. Rays that hit nothing within
    ``spec.max_range_m`` and randomly dropped rays (fraction ``dropout``, plus
    ``1 - keep_prob(prim)`` for surfaces that return weakly, e.g. glass) are removed.
    """
    if not 0.0 <= dropout < 1.0:
        raise ValueError(f"dropout must be in [0, 1), got {dropout}")
    dirs, az = ray_directions(spec, azimuth_steps)
    t = -az / (2 * np.pi) * spec.period_s if rolling_shutter else np.zeros(len(az))
    origins, R = sensor_at(t)
    t_hit, prim = cast(origins, dirs @ R.T)
    keep = np.isfinite(t_hit) & (t_hit <= spec.max_range_m) & (t_hit > 0.5)
    u = rng.random(len(t_hit))
    keep &= u >= dropout
    if keep_prob is not None:
        keep &= u < dropout + (1 - dropout) * keep_prob(prim)
    r = t_hit[keep] + rng.normal(0.0, range_noise_m, int(keep.sum())) if range_noise_m > 0 else t_hit[keep]
    return {"xyz": dirs[keep] * r[:, None], "prim": prim[keep].astype(np.int64), "t": t[keep]}

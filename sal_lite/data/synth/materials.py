"""Surface appearance of the synthetic world: texture noise, painted patterns, reflectivity.

Pipeline stage: data (docs/design.md §5). Textures are procedural and live in world
coordinates (a hashed value-noise lattice), so a surface looks the same from
every camera and every scan. Patterns: dashed centre line and solid edge lines
on the road, parking-bay lines, paving-tile joints, floor bands on facades.
"""
from __future__ import annotations

import numpy as np

from . import assets as A

#: material id -> (noise amplitude, noise cell size in metres, specular strength)
_LOOK = np.array([[0.10, 0.3, 0.0]] * 32)
for _m, _v in {A.ASPHALT: (0.18, 0.08, 0.0), A.PARKING: (0.18, 0.08, 0.0), A.PAVING: (0.10, 0.2, 0.0),
               A.CURB: (0.08, 0.3, 0.0), A.GRASS: (0.35, 0.12, 0.0), A.PLAZA: (0.12, 0.25, 0.0),
               A.FACADE: (0.10, 0.6, 0.0), A.GLASS: (0.06, 1.0, 0.6), A.FOLIAGE: (0.45, 0.15, 0.0),
               A.BARK: (0.30, 0.05, 0.0), A.PAINT: (0.03, 0.5, 0.5), A.CARGLASS: (0.03, 0.5, 0.8),
               A.RUBBER: (0.1, 0.1, 0.05), A.SIGN: (0.03, 0.5, 0.2), A.LAMP: (0.02, 0.5, 0.3),
               A.ROADPAINT: (0.08, 0.1, 0.0)}.items():
    _LOOK[_m] = _v

#: material id -> mean lidar remission in [0, 1]
REMISSION = np.full(32, 0.3)
for _m, _r in {A.ASPHALT: 0.12, A.PARKING: 0.14, A.PAVING: 0.3, A.CURB: 0.35, A.GRASS: 0.45,
               A.PLAZA: 0.3, A.FACADE: 0.35, A.GLASS: 0.05, A.DOOR: 0.25, A.METAL: 0.4,
               A.FOLIAGE: 0.5, A.BARK: 0.3, A.POLE: 0.45, A.SIGN: 0.9, A.PAINT: 0.35,
               A.RUBBER: 0.05, A.CARGLASS: 0.08, A.SKIN: 0.3, A.CLOTH: 0.25, A.PLASTIC: 0.3,
               A.WOOD: 0.3, A.LAMP: 0.7, A.ROOF: 0.2, A.ROADPAINT: 0.75}.items():
    REMISSION[_m] = _r

#: material id -> probability that a lidar return is received (glass mostly lets the beam through)
RETURN_PROB = np.ones(32)
RETURN_PROB[[A.GLASS, A.CARGLASS]] = 0.4

PAINT_RGB = np.array([0.88, 0.88, 0.84])
RAIL_Y = (1.75 - 0.7175, 1.75 + 0.7175)   # tram rails in the left lane (standard gauge 1.435 m)


def _hash(ix: np.ndarray, iy: np.ndarray, iz: np.ndarray, salt: int) -> np.ndarray:
    """Uniform [0, 1) float32 pseudo-random value per integer lattice point (deterministic)."""
    with np.errstate(over="ignore"):
        h = (ix.astype(np.uint32) * np.uint32(73856093)) ^ (iy.astype(np.uint32) * np.uint32(19349663)) \
            ^ (iz.astype(np.uint32) * np.uint32(83492791)) ^ np.uint32(salt * 2654435761 % 2**32)
        h ^= h >> np.uint32(13)
        h *= np.uint32(0x5BD1E995)
        h ^= h >> np.uint32(15)
    return (h & np.uint32(0xFFFF)).astype(np.float32) * np.float32(1 / 65536)


def value_noise(p: np.ndarray, cell: np.ndarray | float, salt: int = 0) -> np.ndarray:
    """Smooth value noise in [-1, 1] (float32) at world points p (N, 3) metres, lattice ``cell``."""
    cell = np.asarray(cell, np.float32)
    q = np.asarray(p, np.float32) / (cell[:, None] if cell.ndim else cell)
    i = np.floor(q)
    f = q - i
    f = f * f * (3 - 2 * f)
    i = i.astype(np.int64)
    w = [(1 - f[:, a], f[:, a]) for a in range(3)]
    out = np.zeros(len(p), np.float32)
    for dx in (0, 1):
        for dy in (0, 1):
            wxy = w[0][dx] * w[1][dy]
            for dz in (0, 1):
                out += wxy * w[2][dz] * _hash(i[:, 0] + dx, i[:, 1] + dy, i[:, 2] + dz, salt)
    return 2 * out - 1


def lane_paint(mat: np.ndarray, p: np.ndarray) -> np.ndarray:
    """(N,) bool: white road paint (dashed centre, solid edges, parking bays) at world points p."""
    x, y = p[:, 0], p[:, 1]
    road = mat == A.ASPHALT
    centre = (np.abs(y) < 0.07) & (np.mod(x, 9.0) < 3.0)
    edge = np.abs(np.abs(y) - 3.4) < 0.06
    bays = (mat == A.PARKING) & (np.mod(x, 6.0) < 0.12) & (np.abs(y) > 3.6) & (np.abs(y) < 5.9)
    return (road & (centre | edge)) | bays


def albedo(mat: np.ndarray, color: np.ndarray, p: np.ndarray) -> np.ndarray:
    """(N, 3) RGB albedo in [0, 1]: base colour × (1 + texture noise) with painted patterns."""
    amp, cell = _LOOK[mat, 0], _LOOK[mat, 1]
    n = 0.65 * value_noise(p, cell, 1) + 0.35 * value_noise(p, cell * 0.25, 2)
    shade = 1 + amp * n
    tiles = (mat == A.PAVING) & ((np.mod(p[:, 0], 0.5) < 0.03) | (np.mod(p[:, 1], 0.5) < 0.03))
    bands = (mat == A.FACADE) & (np.mod(p[:, 2] - 0.15, 3.0) < 0.18)
    shade = np.where(tiles | bands, shade * 0.78, shade)
    rgb = color * shade[:, None]
    hue = value_noise(p, cell * 4, 3)[:, None] * 0.06 * np.array([1.0, -0.5, -0.5])   # tint drift
    rgb = rgb * (1 + hue * (amp[:, None] > 0.2))
    rgb = np.where(lane_paint(mat, p)[:, None], PAINT_RGB * (1 + 0.05 * n[:, None]), rgb)
    rail = (mat == A.ASPHALT) & ((np.abs(p[:, 1] - RAIL_Y[0]) < 0.04) | (np.abs(p[:, 1] - RAIL_Y[1]) < 0.04))
    rgb = np.where(rail[:, None], np.array([0.5, 0.48, 0.46]) * (1 + 0.1 * n[:, None]), rgb)
    return np.clip(rgb, 0.0, 1.0)


def specular(mat: np.ndarray) -> np.ndarray:
    """(N,) specular strength of each material."""
    return _LOOK[mat, 2]


def remission(mat: np.ndarray, p: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """(N,) float32 lidar remission in [0, 1] at world points p (road paint is bright)."""
    r = REMISSION[mat] + rng.normal(0.0, 0.04, len(mat))
    r = np.where(lane_paint(mat, p), 0.75, r)
    return np.clip(r, 0.0, 1.0).astype(np.float32)

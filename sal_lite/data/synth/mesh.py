"""Triangle-mesh primitives and the labelled mesh builder of the synthetic world.

Pipeline stage: data (docs/design.md §5, the synthetic sensor world). Every primitive
returns ``(V, F)``: V (n, 3) float64 vertices in metres, F (m, 3) int64 vertex
indices, counter-clockwise seen from outside. :class:`MeshBuilder` concatenates
primitives into one mesh and keeps, per triangle, the SemanticKITTI label, the
instance id, a material id, an RGB albedo, a *part* id (one per primitive added:
a car's body, cabin, each wheel) and a *group* id (one per object or stuff
structure: a building with its windows, a tree's trunk and canopy; 0 = ground
surfaces, grouped by label), so that a ray hit's ``primitive_id`` gives all
ground truth at once. Part and group ids are what LiteSAM's nested 2D training
masks are made of (:mod:`sal_lite.masks.litesam_data`); they use no random
numbers, so adding them changed no rendered byte.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def box(size, center=(0.0, 0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned box of ``size`` (sx, sy, sz) centred at ``center`` (12 triangles)."""
    s = np.asarray(size, float) / 2
    c = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
    V = c * s + np.asarray(center, float)
    F = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                  [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    return V, F


def tapered_box(bottom_x: tuple[float, float], top_x: tuple[float, float], bottom_w: float,
                top_w: float, z0: float, z1: float) -> tuple[np.ndarray, np.ndarray]:
    """Hexahedron with a bottom rectangle x in ``bottom_x``, width ``bottom_w`` at z0 and a top
    rectangle x in ``top_x``, width ``top_w`` at z1 (a car cabin with sloped windscreens)."""
    V = []
    for ix in (0, 1):
        for iy in (-1, 1):
            for z, xs, w in ((z0, bottom_x, bottom_w), (z1, top_x, top_w)):
                V.append([xs[ix], iy * w / 2, z])
    return np.array(V, float), box((1, 1, 1))[1]


def cylinder(radius: float, height: float, center=(0.0, 0.0, 0.0), n: int = 12,
             axis: str = "z", radius_top: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Capped cylinder (or cone frustum if ``radius_top`` differs) along ``axis``, centred."""
    rt = radius if radius_top is None else radius_top
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    ring = np.stack([np.cos(a), np.sin(a)], 1)
    bot = np.c_[ring * radius, np.full(n, -height / 2)]
    top = np.c_[ring * rt, np.full(n, height / 2)]
    V = np.vstack([bot, top, [[0, 0, -height / 2], [0, 0, height / 2]]])
    i = np.arange(n)
    j = (i + 1) % n
    side = np.r_[np.c_[i, j, j + n], np.c_[i, j + n, i + n]]
    caps = np.r_[np.c_[np.full(n, 2 * n), j, i], np.c_[np.full(n, 2 * n + 1), i + n, j + n]]
    V = _axis(V, axis)
    return V + np.asarray(center, float), np.r_[side, caps]


def _axis(V: np.ndarray, axis: str) -> np.ndarray:
    if axis == "z":
        return V
    if axis == "y":   # z -> y
        return V[:, [0, 2, 1]] * np.array([1, -1, 1])
    if axis == "x":
        return V[:, [2, 1, 0]] * np.array([-1, 1, 1])
    raise ValueError(f"axis must be 'x', 'y' or 'z', got {axis!r}")


def sphere(radius, center=(0.0, 0.0, 0.0), n: int = 10, jitter: float = 0.0,
           rng: np.random.Generator | None = None) -> tuple[np.ndarray, np.ndarray]:
    """UV sphere (``radius`` scalar or (rx, ry, rz) for an ellipsoid); ``jitter`` roughens it."""
    n_rings, n_lon = max(n // 2, 2), n
    th = np.linspace(0, np.pi, n_rings + 2)[1:-1]
    ph = np.linspace(0, 2 * np.pi, n_lon, endpoint=False)
    t, p = np.meshgrid(th, ph, indexing="ij")
    V = np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], -1).reshape(-1, 3)
    V = np.vstack([[0, 0, 1], V, [0, 0, -1]])
    if jitter and rng is not None:
        V = V * (1 + jitter * rng.uniform(-1, 1, (len(V), 1)))
    r, c = np.meshgrid(np.arange(n_rings - 1), np.arange(n_lon), indexing="ij")
    a = 1 + r * n_lon + c
    b = 1 + r * n_lon + (c + 1) % n_lon
    quads = np.r_[np.c_[a.ravel(), (a + n_lon).ravel(), b.ravel()],
                  np.c_[b.ravel(), (a + n_lon).ravel(), (b + n_lon).ravel()]]
    c = np.arange(n_lon)
    last = 1 + (n_rings - 1) * n_lon
    top = np.c_[np.zeros(n_lon, int), 1 + c, 1 + (c + 1) % n_lon]
    bot = np.c_[np.full(n_lon, len(V) - 1), last + (c + 1) % n_lon, last + c]
    return V * np.asarray(radius, float) + np.asarray(center, float), np.r_[quads, top, bot]


def quad(p0, p1, p2, p3) -> tuple[np.ndarray, np.ndarray]:
    """Planar quad (two triangles) with corners in order."""
    return np.array([p0, p1, p2, p3], float), np.array([[0, 1, 2], [0, 2, 3]])


def transform(V: np.ndarray, yaw: float = 0.0, t=(0.0, 0.0, 0.0), pitch: float = 0.0) -> np.ndarray:
    """Rotate vertices by ``pitch`` about y, then ``yaw`` about z (radians), then translate."""
    cp, sp = np.cos(pitch), np.sin(pitch)
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    c, s = np.cos(yaw), np.sin(yaw)
    Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    return V @ (Rz @ Ry).T + np.asarray(t, float)


@dataclass
class Part:
    """One primitive of an object, in the object's local frame (x forward, z up, metres)."""

    V: np.ndarray
    F: np.ndarray
    sem: int          # original SemanticKITTI label id
    mat: int          # material id (see camera.MATERIALS)
    color: tuple      # RGB albedo in [0, 1]


class MeshBuilder:
    """Accumulates labelled triangles; :meth:`arrays` returns the merged mesh."""

    def __init__(self) -> None:
        self._V, self._F, self._attr = [], [], []
        self._n = 0
        self._n_groups = 0
        self._group = 0        # group of the primitives being added (0 = none: grouped by label)

    def begin_group(self) -> int:
        """Start a new group (one object or stuff structure); primitives added until
        :meth:`end_group` belong to it. Returns its id (>= 1, unique in this builder)."""
        self._n_groups += 1
        self._group = self._n_groups
        return self._group

    def end_group(self) -> None:
        """Primitives added from now on belong to no group (0) again."""
        self._group = 0

    def add(self, V, F, sem: int, inst: int, mat: int, color) -> None:
        V = np.asarray(V, float)
        F = np.asarray(F, np.int64)
        self._V.append(V)
        self._F.append(F + self._n)
        self._n += len(V)
        part = len(self._F)    # 1-based primitive index: the part id
        self._attr.append(np.tile(np.r_[sem, inst, mat, np.asarray(color, float), part, self._group], (len(F), 1)))

    def add_parts(self, parts: list[Part], inst: int, yaw: float, t, sem: int | None = None) -> None:
        """Place an object's parts as one group (optionally forcing one label ``sem`` for all)."""
        self.begin_group()
        for p in parts:
            self.add(transform(p.V, yaw, t), p.F, p.sem if sem is None else sem, inst, p.mat, p.color)
        self.end_group()

    def arrays(self) -> dict[str, np.ndarray]:
        """Merged mesh: vertices (n,3) f32, triangles (m,3) u32, per-triangle sem/inst/mat/color and
        ``part`` / ``group`` (uint32, ids local to this builder, group 0 = none)."""
        if not self._F:
            raise ValueError("MeshBuilder is empty: the scene has no triangles")
        A = np.vstack(self._attr)
        return {"vertices": np.vstack(self._V).astype(np.float32),
                "triangles": np.vstack(self._F).astype(np.uint32),
                "sem": A[:, 0].astype(np.uint16), "inst": A[:, 1].astype(np.uint16),
                "mat": A[:, 2].astype(np.uint8), "color": A[:, 3:6].astype(np.float32),
                "part": A[:, 6].astype(np.uint32), "group": A[:, 7].astype(np.uint32)}

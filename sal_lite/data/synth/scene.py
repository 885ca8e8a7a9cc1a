"""Procedural street of the synthetic world, generated tile by tile from a seed.

Pipeline stage: data (docs/design.md §5). The street runs along world +x; world z is
up, the road surface is z = 0. It is cut into tiles of :data:`TILE_M` metres;
tile ``j`` covers ``x in [j·TILE_M, (j+1)·TILE_M)`` and is generated only from
``(seed, j)``, so any stretch of street (and therefore any scan) can be rebuilt
on its own and objects keep their instance id across scans.

Cross-section (y left of the driving direction, metres)::

    |y| < 3.5   road (40), two lanes; the ego drives in the right lane (y = -1.75)
    3.5..6      parking strip (44) or road shoulder (40), parked vehicles
    6..9        sidewalk (48) raised 0.15 m, the curb face is sidewalk too
    9..12       terrain (72, grass) or other-ground (49, paved plaza) with trees
    > 12        buildings (50) with windows and doors, fences (51), far terrain

Instance ids: ``1 + (j + 200) · 64 + k`` for the k-th object of tile j, unique
over a street of ±8 km; stuff has instance 0 (SemanticKITTI convention).
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np

from . import assets as A
from .mesh import MeshBuilder, box, cylinder, quad, sphere

TILE_M = 40.0          # tile length along x, metres
CURB_H = 0.15          # sidewalk height above the road, metres (a typical curb)
_MAX_PER_TILE = 63


def _rng(seed: int, j: int, stream: int) -> np.random.Generator:
    return np.random.default_rng([int(seed), j + 100_000, stream])


def _inst_id(j: int, k: int) -> int:
    if not -200 <= j < 823 or k >= _MAX_PER_TILE:
        raise ValueError(f"tile {j} / object {k} outside the instance-id range (|x| must stay < 8 km)")
    return 1 + (j + 200) * 64 + k


def _ground(mb: MeshBuilder, rng: np.random.Generator, x0: float, x1: float) -> dict:
    """Road, parking/shoulder, curb + sidewalk, strip and far terrain; returns the layout."""
    lay = {"parking": {s: bool(rng.random() < 0.75) for s in (1, -1)},
           "strip": {s: ("terrain" if rng.random() < 0.65 else "plaza") for s in (1, -1)}}
    mb.add(*quad((x0, -3.5, 0), (x1, -3.5, 0), (x1, 3.5, 0), (x0, 3.5, 0)), 40, 0, A.ASPHALT, (0.23, 0.23, 0.24))
    for s in (1, -1):
        park = lay["parking"][s]
        mb.add(*quad((x0, 3.5 * s, 0), (x1, 3.5 * s, 0), (x1, 6 * s, 0), (x0, 6 * s, 0)),
               44 if park else 40, 0, A.PARKING if park else A.ASPHALT,
               (0.27, 0.27, 0.28) if park else (0.23, 0.23, 0.24))
        mb.add(*quad((x0, 6 * s, 0), (x1, 6 * s, 0), (x1, 6 * s, CURB_H), (x0, 6 * s, CURB_H)),
               48, 0, A.CURB, (0.6, 0.6, 0.58))
        mb.add(*quad((x0, 6 * s, CURB_H), (x1, 6 * s, CURB_H), (x1, 9 * s, CURB_H), (x0, 9 * s, CURB_H)),
               48, 0, A.PAVING, (0.55, 0.53, 0.5))
        grass = lay["strip"][s] == "terrain"
        mb.add(*quad((x0, 9 * s, CURB_H), (x1, 9 * s, CURB_H), (x1, 12 * s, CURB_H), (x0, 12 * s, CURB_H)),
               72 if grass else 49, 0, A.GRASS if grass else A.PLAZA,
               (0.3, 0.45, 0.15) if grass else (0.62, 0.55, 0.45))
        mb.add(*quad((x0, 12 * s, CURB_H), (x1, 12 * s, CURB_H), (x1, 90 * s, CURB_H), (x0, 90 * s, CURB_H)),
               72, 0, A.GRASS, (0.32, 0.42, 0.17))
    if rng.random() < 0.35:                                  # zebra crossing (road paint, label road)
        xc = rng.uniform(x0 + 4, x1 - 4)
        for y in np.arange(-3.25, 3.3, 1.0):
            mb.add(*quad((xc - 2, y - 0.25, 0.003), (xc + 2, y - 0.25, 0.003), (xc + 2, y + 0.25, 0.003),
                         (xc - 2, y + 0.25, 0.003)), 40, 0, A.ROADPAINT, (0.88, 0.88, 0.84))
    return lay


def _building(mb: MeshBuilder, rng: np.random.Generator, s: int, xa: float, xb: float) -> None:
    """One building between xa and xb on side s: block, roof, windows, door (all label 50)."""
    y_f = s * (12 + rng.uniform(0.0, 2.0))
    depth, floors = rng.uniform(10, 16), int(rng.integers(2, 7))
    H = floors * 3.0 + rng.uniform(0.3, 1.0)
    col = tuple(rng.choice([[0.75, 0.68, 0.55], [0.6, 0.35, 0.28], [0.82, 0.8, 0.75],
                            [0.55, 0.57, 0.6], [0.85, 0.75, 0.5], [0.45, 0.4, 0.38]]) * rng.uniform(0.85, 1.1))
    cx, cy = (xa + xb) / 2, y_f + s * depth / 2
    mb.begin_group()
    mb.add(*box((xb - xa, depth, H), (cx, cy, H / 2)), 50, 0, A.FACADE, col)
    mb.add(*box((xb - xa, depth, 0.05), (cx, cy, H + 0.02)), 50, 0, A.ROOF, (0.3, 0.28, 0.27))
    step = rng.uniform(2.4, 3.2)
    cols = np.arange(xa + step / 2, xb - 0.8, step)
    glass = tuple(np.array([0.16, 0.2, 0.27]) * rng.uniform(0.8, 1.3))
    y_w = y_f - s * 0.03
    for f in range(floors):
        for k, x in enumerate(cols):
            if f == 0 and k == len(cols) // 2:
                mb.add(*box((1.2, 0.1, 2.2), (x, y_w, CURB_H + 1.1)), 50, 0, A.DOOR, (0.35, 0.2, 0.1))
                continue
            w, h, z = (1.8, 2.0, 1.3) if f == 0 else (1.2, 1.5, f * 3.0 + 1.7)
            mb.add(*box((min(w, step - 0.5), 0.1, h), (x, y_w, z)), 50, 0, A.GLASS, glass)
            mb.add(*box((min(w, step - 0.5) + 0.2, 0.16, 0.08), (x, y_w, z - h / 2 - 0.04)), 50, 0, A.FACADE,
                   (0.85, 0.85, 0.82))
    _facade_details(mb, rng, s, xa, xb, y_f, H, floors, cols, col)
    mb.end_group()


def _facade_details(mb: MeshBuilder, rng: np.random.Generator, s: int, xa: float, xb: float, y_f: float,
                    H: float, floors: int, cols: np.ndarray, col) -> None:
    """Cornice, a shop awning on some ground floors, balconies on some upper floors (all label 50)."""
    light = tuple(np.clip(np.array(col) * 1.15, 0, 1))
    mb.add(*box((xb - xa, 0.5, 0.35), ((xa + xb) / 2, y_f - s * 0.1, H - 0.2)), 50, 0, A.FACADE, light)
    mb.add(*box((xb - xa, 0.3, 0.15), ((xa + xb) / 2, y_f - s * 0.05, 3.05)), 50, 0, A.FACADE, light)
    if rng.random() < 0.4:
        awning = tuple(rng.choice([[0.7, 0.1, 0.1], [0.1, 0.4, 0.2], [0.15, 0.25, 0.55], [0.85, 0.6, 0.1]]))
        w = min(xb - xa - 1.0, rng.uniform(4, 9))
        x = rng.uniform(xa + 0.5 + w / 2, max(xb - 0.5 - w / 2, xa + 0.5 + w / 2 + 1e-3))
        mb.add(*box((w, 1.3, 0.08), (x, y_f - s * 0.65, 2.75)), 50, 0, A.CLOTH, awning)
    if floors >= 3 and rng.random() < 0.35:
        for f in range(1, floors):
            for x in cols[::2]:
                mb.add(*box((1.7, 0.9, 0.12), (x, y_f - s * 0.45, f * 3.0 + 0.2)), 50, 0, A.FACADE, light)
                mb.add(*box((1.7, 0.05, 0.9), (x, y_f - s * 0.88, f * 3.0 + 0.7)), 50, 0, A.METAL, (0.15, 0.15, 0.15))


def _tree(mb: MeshBuilder, rng: np.random.Generator, x: float, y: float) -> None:
    """Trunk (71) and a canopy of 2-4 rough ellipsoids (70)."""
    ht, rt = rng.uniform(2.0, 3.5), rng.uniform(0.12, 0.25)
    mb.begin_group()
    mb.add(*cylinder(rt, ht + 0.8, (x, y, CURB_H + (ht + 0.8) / 2), n=10, radius_top=rt * 0.7), 71, 0,
           A.BARK, (0.3, 0.22, 0.15))
    R = rng.uniform(1.4, 2.6)
    green = np.array([0.18, 0.35, 0.1]) * rng.uniform(0.7, 1.3)
    for _ in range(int(rng.integers(2, 5))):
        c = (x + rng.uniform(-0.6, 0.6) * R, y + rng.uniform(-0.6, 0.6) * R, CURB_H + ht + R * rng.uniform(0.5, 1.1))
        r = R * rng.uniform(0.6, 1.0) * np.array([1, 1, rng.uniform(0.7, 1.0)])
        mb.add(*sphere(r, c, n=12, jitter=0.12, rng=rng), 70, 0, A.FOLIAGE, tuple(green * rng.uniform(0.85, 1.15)))
    mb.end_group()


def _fence(mb: MeshBuilder, rng: np.random.Generator, xa: float, xb: float, y: float) -> None:
    """Posts every ~2 m and two rails (51)."""
    h, col = rng.uniform(1.0, 1.8), tuple(rng.choice([[0.2, 0.22, 0.2], [0.5, 0.35, 0.2], [0.6, 0.6, 0.6]]))
    mb.begin_group()
    for x in np.arange(xa, xb + 1e-6, 2.0):
        mb.add(*box((0.08, 0.08, h), (x, y, CURB_H + h / 2)), 51, 0, A.METAL, col)
    for z in (0.35 * h, 0.9 * h):
        mb.add(*box((xb - xa, 0.05, 0.08), ((xa + xb) / 2, y, CURB_H + z)), 51, 0, A.METAL, col)
    if rng.random() < 0.5:   # mesh panel
        mb.add(*box((xb - xa, 0.02, 0.8 * h), ((xa + xb) / 2, y, CURB_H + 0.5 * h)), 51, 0, A.METAL, col)
    mb.end_group()


def _pole_and_sign(mb: MeshBuilder, rng: np.random.Generator, x: float, s: int) -> None:
    """Street light (pole 80 with an arm over the road) or a traffic sign (pole 80 + plate 81)."""
    y = s * 6.4
    mb.begin_group()
    try:
        _pole_or_sign(mb, rng, x, y, s)
    finally:
        mb.end_group()


def _pole_or_sign(mb: MeshBuilder, rng: np.random.Generator, x: float, y: float, s: int) -> None:
    """The primitives of :func:`_pole_and_sign` (one group)."""
    if rng.random() < 0.5:
        h = rng.uniform(6.5, 8.5)
        mb.add(*cylinder(0.09, h, (x, y, CURB_H + h / 2), n=10, radius_top=0.06), 80, 0, A.POLE, (0.4, 0.42, 0.45))
        mb.add(*box((0.08, 1.6, 0.08), (x, y - s * 0.8, CURB_H + h)), 80, 0, A.POLE, (0.4, 0.42, 0.45))
        mb.add(*box((0.35, 0.6, 0.15), (x, y - s * 1.5, CURB_H + h - 0.08)), 80, 0, A.LAMP, (0.9, 0.9, 0.8))
        return
    h = rng.uniform(2.2, 3.0)
    mb.add(*cylinder(0.04, h, (x, y, CURB_H + h / 2), n=8), 80, 0, A.POLE, (0.6, 0.6, 0.62))
    col = tuple(rng.choice([[0.8, 0.05, 0.05], [0.05, 0.25, 0.7], [0.95, 0.95, 0.95], [0.95, 0.8, 0.05]]))
    shape = int(rng.integers(3))
    n = (32, 3, 4)[shape]
    mb.add(*cylinder(0.35, 0.03, (x - 0.05, y, CURB_H + h + 0.25), n=n, axis="x"), 81, 0, A.SIGN, col)


# rows of things: (y of row centre per side s, choices with weights, gap range in metres, yaw rule)
_ROWS = (
    ("parking", 4.75, {"car": 0.75, "caravan": 0.06, "truck": 0.04, "motorcycle": 0.08, "traffic cone": 0.07},
     (0.8, 6.0)),
    ("edge", 2.9, {"bicyclist": 1.0}, (20.0, 60.0)),
    ("curb", 6.45, {"fire hydrant": 0.3, "trash bin": 0.4, "traffic cone": 0.3}, (6.0, 25.0)),
    ("walk", 7.4, {"person": 0.85, "bicycle": 0.15}, (3.0, 14.0)),
    ("back", 8.55, {"bench": 0.3, "mailbox": 0.2, "trash bin": 0.25, "bicycle": 0.25}, (4.0, 18.0)),
)


def _row_yaw(row: str, name: str, s: int, rng: np.random.Generator) -> float:
    heading = 0.0 if s < 0 else np.pi          # traffic on the right side drives +x
    if row in ("parking", "edge"):
        return heading
    if row == "walk" and name == "person":
        return heading + (np.pi if rng.random() < 0.5 else 0.0) + rng.normal(0, 0.3)
    if name == "bench":
        return -s * np.pi / 2                   # seat faces the street
    if name == "bicycle":
        return np.pi / 2 + rng.normal(0, 0.1)
    return rng.uniform(-np.pi, np.pi) if name in ("trash bin", "fire hydrant", "traffic cone") else heading


def _things(mb: MeshBuilder, rng: np.random.Generator, j: int, lay: dict) -> dict:
    """Fill the rows of both sides (and the opposite lane) with objects; return their metadata."""
    x0, x1 = j * TILE_M, (j + 1) * TILE_M
    inst: dict = {}
    for row, y, choices, gap in _ROWS:
        for s in (1, -1):
            if row == "parking" and not lay["parking"][s]:
                continue
            if row == "edge" and s > 0:
                continue
            names, w = list(choices), np.array(list(choices.values()))
            x = x0 + rng.uniform(*gap) * 0.5
            while True:
                name = str(rng.choice(names, p=w / w.sum()))
                label, parts, ext = A.build(name, rng)
                yaw = _row_yaw(row, name, s, rng)
                along = abs(np.cos(yaw)) * ext[0] + abs(np.sin(yaw)) * ext[1]
                if x + along > x1:
                    break
                _place(mb, inst, j, name, label, parts, ext, (x + along / 2, s * y, _z(row)), yaw)
                x += along + rng.uniform(*gap)
    _opposite_lane(mb, rng, j, inst)
    return inst


def _z(row: str) -> float:
    return 0.0 if row in ("parking", "edge") else CURB_H


def _opposite_lane(mb: MeshBuilder, rng: np.random.Generator, j: int, inst: dict) -> None:
    """Oncoming traffic stopped in the left lane: a tram, a car, a truck or a motorcyclist."""
    if rng.random() > 0.7:
        return
    name = str(rng.choice(["tram", "car", "truck", "motorcyclist"], p=[0.3, 0.35, 0.15, 0.2]))
    label, parts, ext = A.build(name, rng)
    x = j * TILE_M + rng.uniform(ext[0] / 2, max(TILE_M - ext[0] / 2, ext[0] / 2 + 0.1))
    _place(mb, inst, j, name, label, parts, ext, (x, 1.75, 0.0), np.pi)


def _place(mb: MeshBuilder, inst: dict, j: int, name: str, label: int, parts, ext, t, yaw: float) -> None:
    iid = _inst_id(j, len(inst))
    mb.add_parts(parts, iid, yaw, t, sem=label)
    inst[iid] = {"name": name, "label": label, "center_world": [round(float(v), 3) for v in t],
                 "yaw": round(float(yaw), 4), "size": [round(float(v), 3) for v in ext]}


def _stuff(mb: MeshBuilder, rng: np.random.Generator, j: int, lay: dict) -> None:
    """Buildings, fences, trees, bushes, poles and signs of one tile."""
    x0, x1 = j * TILE_M, (j + 1) * TILE_M
    for s in (1, -1):
        x = x0
        while x < x1 - 1.0:
            w = min(rng.uniform(8, 22), x1 - x)
            if rng.random() < 0.25 and w > 4:          # a gap between buildings: fence or hedge
                g = min(rng.uniform(3, 7), w)
                if rng.random() < 0.5:
                    _fence(mb, rng, x, x + g, s * 12.2)
                else:
                    mb.add(*box((g, 1.0, rng.uniform(0.8, 1.6)), (x + g / 2, s * 12.6, CURB_H + 0.5)), 70, 0,
                           A.FOLIAGE, (0.15, 0.3, 0.1))
                x += g
                continue
            _building(mb, rng, s, x, x + w)
            x += w
        for xt in np.arange(x0 + rng.uniform(2, 8), x1 - 1, rng.uniform(7, 13)):
            if rng.random() < (0.8 if lay["strip"][s] == "terrain" else 0.4):
                _tree(mb, rng, xt, s * rng.uniform(10.0, 11.0))
            elif lay["strip"][s] == "terrain":
                mb.add(*sphere((0.9, 0.9, 0.6), (xt, s * 10.5, CURB_H + 0.3), n=10, jitter=0.2, rng=rng),
                       70, 0, A.FOLIAGE, (0.2, 0.38, 0.12))
        if lay["strip"][s] == "terrain" and rng.random() < 0.4:
            _fence(mb, rng, x0 + 1, x1 - 1, s * 11.9)
        for xp in np.arange(x0 + rng.uniform(3, 15), x1, rng.uniform(14, 26)):
            _pole_and_sign(mb, rng, xp, s)


@lru_cache(maxsize=64)
def build_tile(seed: int, j: int) -> tuple[dict, dict]:
    """Mesh arrays (see :meth:`MeshBuilder.arrays`) and instance metadata of tile ``j``."""
    mb = MeshBuilder()
    lay = _ground(mb, _rng(seed, j, 0), j * TILE_M, (j + 1) * TILE_M)
    _stuff(mb, _rng(seed, j, 1), j, lay)
    inst = _things(mb, _rng(seed, j, 2), j, lay)
    return mb.arrays(), inst


def build_street(seed: int, x_min: float, x_max: float) -> tuple[dict, dict]:
    """Merge the tiles covering world x in [x_min, x_max]: (mesh arrays, {inst id: metadata})."""
    tiles = [build_tile(int(seed), j) for j in range(int(np.floor(x_min / TILE_M)), int(np.floor(x_max / TILE_M)) + 1)]
    offs = np.cumsum([0] + [len(t[0]["vertices"]) for t in tiles])
    mesh = {k: np.concatenate([t[0][k] for t in tiles]) for k in tiles[0][0] if k != "triangles"}
    mesh["triangles"] = np.concatenate([t[0]["triangles"] + np.uint32(o) for t, o in zip(tiles, offs)])
    for key in ("part", "group"):   # builder-local ids -> unique over the street (group 0 stays 0)
        base = np.cumsum([0] + [int(t[0][key].max()) for t in tiles])
        mesh[key] = np.concatenate([np.where(t[0][key] > 0, t[0][key] + np.uint32(b), 0).astype(np.uint32)
                                    for t, b in zip(tiles, base)])
    inst = {k: v for t in tiles for k, v in t[1].items()}
    return mesh, inst

"""Object meshes of the synthetic world: vehicles, people, riders, street furniture, trees.

Pipeline stage: data (docs/design.md §5). Each builder returns a list of
:class:`~.mesh.Part` in the object's local frame (x forward, y left, z up,
origin on the ground under the object's centre, metres) so that objects look
like what they are from a camera: a car is a body, a glass cabin and four wheels;
a tree is a trunk and a canopy. Sizes follow typical real dimensions (a
compact car ≈ 4.2 × 1.8 × 1.5 m, a person ≈ 1.7 m, a tram ≈ 2.65 m wide).

:data:`ASSETS` maps each fine-grained name to its SemanticKITTI label as the
dataset would annotate it (trash bin, hydrant, cone, bench, mailbox -> 99
other-object; tram -> 16 on-rails) and its builder.
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from .mesh import Part, box, cylinder, sphere, tapered_box, transform

# material ids (appearance in camera.py, remission in lidar.py)
ASPHALT, PARKING, PAVING, CURB, GRASS, PLAZA, FACADE, GLASS, DOOR, METAL, FOLIAGE, BARK, \
    POLE, SIGN, PAINT, RUBBER, CARGLASS, SKIN, CLOTH, PLASTIC, WOOD, LAMP, ROOF, ROADPAINT = range(24)

DARK = (0.05, 0.05, 0.05)
GREY = (0.45, 0.46, 0.48)


def _wheels(length: float, width: float, r: float, axles=(0.32, -0.32), w: float = 0.22) -> list[Part]:
    parts = []
    for ax in axles:
        for side in (1, -1):
            V, F = cylinder(r, w, (ax * length, side * (width / 2 - w / 2 + 0.02), r), n=14, axis="y")
            parts.append(Part(V, F, 0, RUBBER, DARK))
            V, F = cylinder(r * 0.55, w + 0.02, (ax * length, side * (width / 2 - w / 2 + 0.02), r),
                            n=10, axis="y")
            parts.append(Part(V, F, 0, METAL, (0.6, 0.6, 0.62)))
    return parts


def car(rng: np.random.Generator) -> list[Part]:
    """Passenger car: body, glass cabin, 4 wheels, lights (≈4.2 × 1.8 × 1.5 m)."""
    L, W = rng.uniform(3.9, 4.8), rng.uniform(1.7, 1.9)
    H, r = rng.uniform(1.4, 1.6), 0.32
    paint = tuple(rng.choice([[0.7, 0.05, 0.05], [0.1, 0.2, 0.5], [0.85, 0.85, 0.85],
                              [0.08, 0.08, 0.09], [0.5, 0.52, 0.55], [0.15, 0.35, 0.2]]))
    body_h = 0.55 * H - 0.15
    parts = [Part(*box((L, W, body_h), (0, 0, 0.2 + body_h / 2)), 0, PAINT, paint),
             Part(*tapered_box((-0.36 * L, 0.24 * L), (-0.28 * L, 0.05 * L), W * 0.9, W * 0.8,
                               0.2 + body_h, H - 0.04), 0, CARGLASS, (0.12, 0.15, 0.2)),
             Part(*box((0.33 * L, W * 0.82, 0.05), (-0.115 * L, 0, H - 0.02)), 0, PAINT, paint)]
    for side in (1, -1):   # head- and tail-lights
        parts.append(Part(*box((0.04, 0.3, 0.12), (L / 2, side * W * 0.33, 0.2 + body_h * 0.7)), 0, LAMP, (1, 1, 0.9)))
        parts.append(Part(*box((0.04, 0.3, 0.12), (-L / 2, side * W * 0.33, 0.2 + body_h * 0.7)), 0, LAMP, (0.8, 0.05, 0.05)))
    for end in (1, -1):    # licence plates (retro-reflective: bright in the lidar remission)
        parts.append(Part(*box((0.03, 0.52, 0.12), (end * (L / 2 + 0.01), 0, 0.2 + body_h * 0.35)), 0, SIGN, (0.92, 0.92, 0.9)))
    return parts + _wheels(L, W, r)


def truck(rng: np.random.Generator) -> list[Part]:
    """Box truck: cab with windscreen, cargo box, 6 wheels (≈7.5 × 2.45 × 3.3 m)."""
    L, W, H = rng.uniform(6.5, 8.5), 2.45, rng.uniform(3.0, 3.6)
    cab = tuple(rng.choice([[0.9, 0.9, 0.9], [0.1, 0.3, 0.6], [0.8, 0.4, 0.05]]))
    cl = 1.9
    parts = [Part(*box((cl, W, 2.2), (L / 2 - cl / 2, 0, 0.45 + 1.1)), 0, PAINT, cab),
             Part(*box((0.05, W * 0.85, 0.8), (L / 2 + 0.01, 0, 2.05)), 0, CARGLASS, (0.1, 0.13, 0.18)),
             Part(*box((L - cl - 0.15, W, H - 0.5), (-cl / 2 - 0.075, 0, 0.5 + (H - 0.5) / 2)), 0, PAINT,
                  (0.92, 0.92, 0.9)),
             Part(*box((L - 0.4, W * 0.8, 0.25), (0, 0, 0.45)), 0, METAL, (0.2, 0.2, 0.2))]
    return parts + _wheels(L, W, 0.48, axles=(0.36, -0.2, -0.33), w=0.3)


def van(rng: np.random.Generator) -> list[Part]:
    """Camper van / caravan-like 'other-vehicle' (≈5.5 × 2.1 × 2.6 m)."""
    L, W, H = rng.uniform(5.0, 6.0), 2.1, rng.uniform(2.4, 2.8)
    col = tuple(rng.choice([[0.95, 0.95, 0.9], [0.75, 0.8, 0.7]]))
    parts = [Part(*box((L, W, H - 0.35), (0, 0, 0.35 + (H - 0.35) / 2)), 0, PAINT, col),
             Part(*box((0.05, W * 0.85, 0.7), (L / 2 + 0.01, 0, H - 0.75)), 0, CARGLASS, (0.1, 0.13, 0.18))]
    for side in (1, -1):
        parts.append(Part(*box((L * 0.55, 0.04, 0.6), (-0.1 * L, side * (W / 2 + 0.01), H - 0.8)), 0, CARGLASS,
                          (0.1, 0.13, 0.18)))
        parts.append(Part(*box((L * 0.9, 0.03, 0.15), (0, side * (W / 2 + 0.01), 1.0)), 0, PAINT, (0.6, 0.2, 0.1)))
    return parts + _wheels(L, W, 0.36)


def tram(rng: np.random.Generator) -> list[Part]:
    """Tram / streetcar: long body with a window band, roof gear, bogies (≈28 × 2.65 × 3.6 m)."""
    L, W, H = rng.uniform(24, 30), 2.65, 3.4
    col = tuple(rng.choice([[0.9, 0.8, 0.1], [0.85, 0.1, 0.1], [0.2, 0.5, 0.3]]))
    parts = [Part(*box((L, W, H - 0.6), (0, 0, 0.4 + (H - 0.6) / 2)), 0, PAINT, col),
             Part(*box((L * 0.96, W + 0.03, 1.1), (0, 0, 2.1)), 0, CARGLASS, (0.1, 0.13, 0.18)),
             Part(*box((0.05, W * 0.8, 1.2), (L / 2 + 0.01, 0, 2.2)), 0, CARGLASS, (0.1, 0.13, 0.18)),
             Part(*box((3.0, 1.2, 0.4), (0, 0, H - 0.0)), 0, METAL, (0.3, 0.3, 0.32)),
             Part(*box((0.1, 0.1, 1.0), (0, 0, H + 0.6)), 0, METAL, (0.2, 0.2, 0.2))]
    for x in np.linspace(-0.4, 0.4, 3) * L:
        parts.append(Part(*box((2.2, W * 0.8, 0.45), (x, 0, 0.25)), 0, METAL, (0.15, 0.15, 0.15)))
    return parts


def bicycle(rng: np.random.Generator, frame_col=None) -> list[Part]:
    """Bicycle: two thin wheels, frame tubes, saddle, handlebar (≈1.75 × 0.6 × 1.05 m)."""
    col = frame_col or tuple(rng.uniform(0.1, 0.9, 3))
    r = 0.34
    parts = []
    for x in (0.55, -0.55):
        parts.append(Part(*cylinder(r, 0.05, (x, 0, r), n=16, axis="y"), 0, RUBBER, DARK))
    for a, b in [((-0.55, r), (0.0, r)), ((0.0, r), (-0.12, 0.9)), ((-0.12, 0.9), (0.45, 0.9)),
                 ((0.0, r), (0.45, 0.9)), ((0.45, 0.9), (0.55, r)), ((-0.55, r), (-0.12, 0.9))]:
        parts.append(_tube(a, b, 0.025, col))
    parts.append(Part(*box((0.25, 0.12, 0.05), (-0.14, 0, 0.95)), 0, CLOTH, DARK))
    parts.append(Part(*box((0.04, 0.55, 0.04), (0.45, 0, 1.02)), 0, METAL, GREY))
    return parts


def _tube(a, b, radius: float, color) -> Part:
    """A thin cylinder in the x-z plane from point a=(x, z) to b=(x, z)."""
    (x0, z0), (x1, z1) = a, b
    L = np.hypot(x1 - x0, z1 - z0)
    V, F = cylinder(radius, L, n=6)
    V = transform(V, 0.0, ((x0 + x1) / 2, 0, (z0 + z1) / 2), pitch=np.arctan2(x1 - x0, z1 - z0))
    return Part(V, F, 0, PAINT, color)


def motorcycle(rng: np.random.Generator) -> list[Part]:
    """Motorcycle: wheels, engine block, tank, seat, handlebar (≈2.1 × 0.8 × 1.2 m)."""
    col = tuple(rng.choice([[0.1, 0.1, 0.1], [0.7, 0.05, 0.05], [0.1, 0.2, 0.6]]))
    parts = [Part(*cylinder(0.31, 0.14, (x, 0, 0.31), n=14, axis="y"), 0, RUBBER, DARK) for x in (0.72, -0.72)]
    parts += [Part(*box((0.7, 0.35, 0.4), (0.0, 0, 0.5)), 0, METAL, GREY),
              Part(*box((0.55, 0.4, 0.25), (0.2, 0, 0.85)), 0, PAINT, col),
              Part(*box((0.6, 0.32, 0.12), (-0.35, 0, 0.85)), 0, CLOTH, DARK),
              Part(*box((0.08, 0.75, 0.05), (0.55, 0, 1.1)), 0, METAL, GREY),
              _tube((0.72, 0.31), (0.55, 1.05), 0.03, GREY)]
    return parts


def _person_parts(rng: np.random.Generator, height: float, seated: bool) -> list[Part]:
    """Legs, torso, arms, head of a person standing (or seated at saddle height)."""
    shirt = tuple(rng.uniform(0.05, 0.9, 3))
    trousers = tuple(rng.choice([[0.1, 0.12, 0.25], [0.15, 0.15, 0.15], [0.4, 0.35, 0.3]]))
    skin = tuple(np.array([0.85, 0.65, 0.5]) * rng.uniform(0.45, 1.0))
    s = height / 1.75
    leg = 0.85 * s
    parts, upper = [], []
    for side in (1, -1):
        if seated:
            parts.append(Part(*box((0.45, 0.14, 0.14), (0.15, side * 0.11, leg * 0.95)), 0, CLOTH, trousers))
            parts.append(Part(*box((0.13, 0.13, leg * 0.65), (0.35, side * 0.11, leg * 0.6)), 0, CLOTH, trousers))
        else:
            stride = rng.uniform(-0.12, 0.12) * side
            parts.append(Part(*box((0.14, 0.15, leg), (stride, side * 0.1, leg / 2)), 0, CLOTH, trousers))
        upper.append(Part(*box((0.1, 0.1, 0.58 * s), (0.0, side * 0.27 * s, leg + 0.28 * s)), 0, CLOTH, shirt))
    torso_h = 0.58 * s
    upper.append(Part(*box((0.24 * s, 0.42 * s, torso_h), (0, 0, leg + torso_h / 2)), 0, CLOTH, shirt))
    upper.append(Part(*sphere(0.11 * s, (0, 0, leg + torso_h + 0.14 * s), n=10), 0, SKIN, skin))
    if seated:   # riders lean forward from the hip (≈23°)
        hip = np.array([0.0, 0.0, leg])
        upper = [Part(transform(p.V - hip, 0.0, hip, pitch=0.4), p.F, 0, p.mat, p.color) for p in upper]
    return parts + upper


def person(rng: np.random.Generator) -> list[Part]:
    """Pedestrian (≈1.6–1.9 m tall)."""
    return _person_parts(rng, rng.uniform(1.6, 1.9), seated=False)


def bicyclist(rng: np.random.Generator) -> list[Part]:
    """Rider on a bicycle: one instance, labelled 31 bicyclist (SemanticKITTI: rider and bike)."""
    rider = [Part(transform(p.V, 0, (-0.15, 0, 0.1)), p.F, 0, p.mat, p.color)
             for p in _person_parts(rng, 1.75, seated=True)]
    return bicycle(rng) + rider


def motorcyclist(rng: np.random.Generator) -> list[Part]:
    """Rider on a motorcycle: one instance, labelled 32 motorcyclist."""
    rider = [Part(transform(p.V, 0, (-0.3, 0, 0.05)), p.F, 0, p.mat, p.color)
             for p in _person_parts(rng, 1.75, seated=True)]
    rider.append(Part(*sphere(0.15, (-0.3, 0, 1.72), n=10), 0, PAINT, (0.9, 0.9, 0.9)))  # helmet
    return motorcycle(rng) + rider


def trash_bin(rng: np.random.Generator) -> list[Part]:
    """Wheelie bin: tapered body, lid, two wheels (≈0.6 × 0.7 × 1.05 m)."""
    col = tuple(rng.choice([[0.1, 0.35, 0.15], [0.15, 0.15, 0.17], [0.2, 0.3, 0.6], [0.7, 0.55, 0.1]]))
    parts = [Part(*box((0.58, 0.68, 0.9), (0, 0, 0.53)), 0, PLASTIC, col),
             Part(*box((0.66, 0.72, 0.06), (0.03, 0, 1.01)), 0, PLASTIC, tuple(np.array(col) * 0.8))]
    parts += [Part(*cylinder(0.1, 0.06, (-0.3, s * 0.3, 0.1), n=8, axis="y"), 0, RUBBER, DARK) for s in (1, -1)]
    return parts


def fire_hydrant(rng: np.random.Generator) -> list[Part]:
    """Pillar hydrant: body, dome cap, two side nozzles (≈0.35 × 0.45 × 0.75 m)."""
    col = tuple(rng.choice([[0.8, 0.08, 0.05], [0.9, 0.75, 0.1]]))
    return [Part(*cylinder(0.13, 0.6, (0, 0, 0.3), n=12), 0, PAINT, col),
            Part(*cylinder(0.17, 0.06, (0, 0, 0.03), n=12), 0, PAINT, col),
            Part(*sphere(0.14, (0, 0, 0.62), n=10), 0, PAINT, col),
            Part(*cylinder(0.05, 0.4, (0, 0, 0.42), n=8, axis="y"), 0, PAINT, col),
            Part(*cylinder(0.06, 0.12, (0.15, 0, 0.4), n=8, axis="x"), 0, METAL, GREY)]


def traffic_cone(rng: np.random.Generator) -> list[Part]:
    """Traffic cone with a white band and a square base (≈0.4 × 0.4 × 0.7 m)."""
    orange = (0.95, 0.35, 0.05)
    return [Part(*box((0.4, 0.4, 0.04), (0, 0, 0.02)), 0, PLASTIC, orange),
            Part(*cylinder(0.16, 0.3, (0, 0, 0.19), n=14, radius_top=0.11), 0, PLASTIC, orange),
            Part(*cylinder(0.11, 0.12, (0, 0, 0.40), n=14, radius_top=0.085), 0, PLASTIC, (0.95, 0.95, 0.95)),
            Part(*cylinder(0.085, 0.24, (0, 0, 0.58), n=14, radius_top=0.02), 0, PLASTIC, orange)]


def bench(rng: np.random.Generator) -> list[Part]:
    """Park bench: wooden slats seat and back on metal legs (≈1.8 × 0.6 × 0.85 m)."""
    wood = tuple(np.array([0.55, 0.35, 0.18]) * rng.uniform(0.7, 1.1))
    parts = [Part(*box((1.8, 0.09, 0.04), (0, y, 0.45)), 0, WOOD, wood) for y in (-0.2, -0.07, 0.06)]
    parts += [Part(*box((1.8, 0.03, 0.1), (0, 0.2, z)), 0, WOOD, wood) for z in (0.6, 0.75)]
    for x in (-0.75, 0.75):
        parts.append(Part(*box((0.06, 0.5, 0.44), (x, 0, 0.22)), 0, METAL, DARK))
        parts.append(Part(*box((0.06, 0.05, 0.45), (x, 0.22, 0.65)), 0, METAL, DARK))
    return parts


def mailbox(rng: np.random.Generator) -> list[Part]:
    """Post box on a post (≈0.45 × 0.4 × 1.3 m)."""
    col = tuple(rng.choice([[0.95, 0.75, 0.05], [0.1, 0.25, 0.65], [0.75, 0.05, 0.05]]))
    return [Part(*box((0.08, 0.08, 0.8), (0, 0, 0.4)), 0, METAL, GREY),
            Part(*box((0.4, 0.45, 0.5), (0, 0, 1.05)), 0, PAINT, col),
            Part(*cylinder(0.225, 0.4, (0, 0, 1.3), n=12, axis="x"), 0, PAINT, col),
            Part(*box((0.02, 0.25, 0.04), (0.21, 0, 1.15)), 0, METAL, DARK)]


#: fine-grained name -> (SemanticKITTI original label id, builder)
ASSETS: dict[str, tuple[int, Callable[[np.random.Generator], list[Part]]]] = {
    "car": (10, car), "bicycle": (11, bicycle), "motorcycle": (15, motorcycle), "truck": (18, truck),
    "caravan": (20, van), "person": (30, person), "bicyclist": (31, bicyclist),
    "motorcyclist": (32, motorcyclist), "tram": (16, tram), "trash bin": (99, trash_bin),
    "fire hydrant": (99, fire_hydrant), "traffic cone": (99, traffic_cone), "bench": (99, bench),
    "mailbox": (99, mailbox),
}


def build(name: str, rng: np.random.Generator) -> tuple[int, list[Part], np.ndarray]:
    """Build an asset: (label, parts, extent (3,) = length, width, height of its local bbox)."""
    if name not in ASSETS:
        raise ValueError(f"unknown asset {name!r}; known: {sorted(ASSETS)}")
    label, fn = ASSETS[name]
    parts = fn(rng)
    V = np.vstack([p.V for p in parts])
    ext = np.r_[2 * np.abs(V[:, :2]).max(0), V[:, 2].max()]
    return label, parts, ext

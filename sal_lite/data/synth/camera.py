"""Pinhole-camera rendering of the synthetic world by ray casting (one ray per pixel).

Pipeline stage: data (docs/design.md §5; the images I_k of paper §3.1 that SAM sees).
Per pixel centre ``(u + 0.5, v + 0.5)`` a ray ``K^-1 [u v 1]`` is cast from the
camera's true pose. A hit is shaded

    rgb = albedo · (ambient(n) · sky + max(0, n·s) · vis · sun) + spec · vis · (n·h)^40

with ``s`` the sun direction and ``vis`` ∈ {0, 1} from a shadow ray towards the
sun (cast shadows); a miss shows a sky gradient with a sun glow. Distant hits
fade into haze. The 2D ground truth (label id, instance id per pixel; 0 = sky)
comes from the same primary rays, so it is exact for the pixel centre.
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np

from . import materials as M
from .rigs import CameraSpec

SKY_HORIZON = np.array([0.80, 0.86, 0.93])
SKY_ZENITH = np.array([0.33, 0.52, 0.82])
SUN_RGB = np.array([1.0, 0.96, 0.88])


@lru_cache(maxsize=16)
def _camera_dirs(cam: CameraSpec) -> np.ndarray:
    """(H·W, 3) float32 unit ray directions in the camera frame through the pixel centres."""
    v, u = np.mgrid[0:cam.height, 0:cam.width].astype(np.float32)
    d = np.stack([(u + 0.5 - cam.cx) / cam.fx, (v + 0.5 - cam.cy) / cam.fx, np.ones(u.shape, np.float32)], -1)
    d = d.reshape(-1, 3)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    d.setflags(write=False)
    return d


def pixel_rays(cam: CameraSpec, T_world_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Ray origins (H·W, 3) and unit directions (H·W, 3) float32, world frame, row-major pixels."""
    d = _camera_dirs(cam) @ T_world_cam[:3, :3].T.astype(np.float32)
    return np.broadcast_to(T_world_cam[:3, 3].astype(np.float32), d.shape), d


@lru_cache(maxsize=16)
def _vignette(cam: CameraSpec) -> np.ndarray:
    """(H, W) lens fall-off cos^4 of the angle to the optical axis, softened to 30 % strength."""
    cos = _camera_dirs(cam)[:, 2].reshape(cam.height, cam.width).astype(np.float64)
    return 0.7 + 0.3 * cos ** 4


def sky(d: np.ndarray, sun: np.ndarray, salt: int = 0) -> np.ndarray:
    """(M, 3) sky colour for world directions d (M, 3): horizon-to-zenith gradient, sun glow and
    soft clouds (value noise on a layer 1.5 km up, pattern chosen by ``salt``)."""
    t = np.clip(d[:, 2], 0, 1)[:, None] ** 0.6
    glow = np.clip(d @ sun, 0, 1)[:, None] ** 64
    rgb = SKY_HORIZON * (1 - t) + SKY_ZENITH * t + 0.5 * glow
    q = d[:, :2] / np.maximum(d[:, 2:3], 0.02) * 1500.0                      # (M, 2) metres on the layer
    q = np.c_[q, np.zeros(len(q))]
    n = 0.7 * M.value_noise(q, 900.0, salt + 11) + 0.3 * M.value_noise(q, 250.0, salt + 12)
    cover = (np.clip((n - 0.05) / 0.5, 0, 1) * np.clip(d[:, 2] / 0.08, 0, 1))[:, None]
    return np.clip(rgb * (1 - 0.85 * cover) + np.array([0.93, 0.94, 0.96]) * 0.85 * cover, 0, 1)


def shade(mesh: dict, prim: np.ndarray, p: np.ndarray, n: np.ndarray, d: np.ndarray,
          vis: np.ndarray, sun: np.ndarray) -> np.ndarray:
    """(M, 3) RGB of hits: prim (M,) triangle ids, p hit points, n normals facing the viewer,
    d view directions, vis (M,) bool sun visibility, sun (3,) unit vector; world frame."""
    mat = mesh["mat"][prim]
    alb = M.albedo(mat, mesh["color"][prim], p)
    ambient = (0.38 + 0.12 * n[:, 2])[:, None] * SKY_HORIZON
    diff = (np.clip(n @ sun, 0, 1) * vis)[:, None] * SUN_RGB * 0.85
    h = sun - d
    h /= np.linalg.norm(h, axis=1, keepdims=True)
    spec = (M.specular(mat) * vis * np.clip(np.sum(n * h, 1), 0, 1) ** 40)[:, None] * SUN_RGB
    return np.clip(alb * (ambient + diff) + spec, 0, 1)


def render(cast, occluded, mesh: dict, cam: CameraSpec, T_world_cam: np.ndarray,
           sun: np.ndarray, shadows: bool = True, salt: int = 0) -> dict[str, np.ndarray]:
    """Render one camera.

    cast:      ``cast(origins, dirs) -> dict(t_hit, prim, normal)`` world-frame ray cast.
    occluded:  ``occluded(origins, dirs) -> (M,) bool`` any hit along the ray.
    salt:      picks the cloud pattern (the world seed).
    Returns ``image`` (H, W, 3) uint8 RGB, ``sem`` and ``inst`` (H, W) uint16 (0 = sky),
    ``depth`` (H, W) float32 metres along the optical axis (0 = sky), and ``part`` /
    ``group`` (H, W) uint32 (the mesh's part and group ids, 0 = sky; see :mod:`.mesh`).
    """
    o, d = pixel_rays(cam, T_world_cam)
    hit = cast(o, d)
    ok = np.isfinite(hit["t_hit"])
    rgb = np.empty((len(d), 3))
    rgb[~ok] = sky(d[~ok], sun, salt)
    prim = hit["prim"][ok]
    t = hit["t_hit"][ok]
    p = o[ok] + d[ok] * t[:, None]
    n = hit["normal"][ok]
    n = np.where((np.sum(n * d[ok], 1) > 0)[:, None], -n, n)
    vis = np.ones(len(p), bool)
    if shadows:
        lit = n @ sun > 0
        vis = lit.copy()
        vis[lit] = ~occluded(p[lit] + n[lit] * 0.02, np.broadcast_to(sun, (int(lit.sum()), 3)))
    col = shade(mesh, prim, p, n, d[ok], vis, sun)
    haze = (1 - np.exp(-t / 350.0))[:, None]
    rgb[ok] = col * (1 - haze) + SKY_HORIZON * haze
    H, W = cam.height, cam.width
    sem = np.zeros(H * W, np.uint16)
    inst = np.zeros(H * W, np.uint16)
    depth = np.zeros(H * W, np.float32)
    part = np.zeros(H * W, np.uint32)
    group = np.zeros(H * W, np.uint32)
    sem[ok], inst[ok] = mesh["sem"][prim], mesh["inst"][prim]
    if "part" in mesh:
        part[ok], group[ok] = mesh["part"][prim], mesh["group"][prim]
    depth[ok] = t * (d[ok] @ T_world_cam[:3, 2])
    rgb = rgb.reshape(H, W, 3) * _vignette(cam)[..., None]
    img = np.round(np.clip(rgb, 0, 1) * 255).astype(np.uint8)
    return {"image": img, "sem": sem.reshape(H, W), "inst": inst.reshape(H, W), "depth": depth.reshape(H, W),
            "part": part.reshape(H, W), "group": group.reshape(H, W)}

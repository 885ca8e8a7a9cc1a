"""Targetless refinement of the camera-lidar rotation from edges (ours, not in the paper; issue #40).

A rotation error of a few tenths of a degree moves a 15 cm pole off its mask at 20 m and moves the
boundary between two ground classes by metres at grazing angles: :mod:`sal_lite.lidar.attribution`
finds it the largest single cause of stuff points in view ending in a segment of another class.
The engine can correct it per scan, before unprojection (``EngineConfig.calib_refine = "edges"``),
after the idea of Levinson & Thrun, *Automatic Online Calibration of Cameras and Lasers*, RSS 2013:
lidar points at depth discontinuities should project onto image edges.

* **Lidar edges** (:func:`lidar_edges`): the points are binned on an azimuth x elevation grid
  (the sensor's own view); a point whose neighbour cell (left, right, up, down) holds a return farther
  by ``min_jump_m`` (up or down: also by ``min_jump_rel`` of its range, since on flat ground the next
  beam always lands farther) is a foreground edge point, weighted by ``min(jump, max_jump_m) ** 0.5``.
* **Image edges** (:func:`image_edge_score`): Canny edges of the grey image, turned into a smooth
  score ``exp(-d / sigma_px)`` of the distance ``d`` to the nearest edge.
* **Search** (:func:`refine_rotation`): a small rotation ``dR`` applied in the camera frame
  (``T' = dR @ T_cam_lidar``), found by coordinate descent on its three angles (steps halving from
  ``step_deg``, within ``max_deg``), maximising the weighted mean score of the projected edge points.
  The correction is kept only when it raises the score by ``min_gain`` (relative); else the given
  calibration stands.

Translation is left alone: on the rendered streets a 2 cm error moves thin structures far less than
0.3° of rotation does (the attribution's measurement, ``docs/research_log.md``).
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..data.frame import Camera, project_points


@dataclass(frozen=True)
class RefineSettings:
    """Settings of :func:`refine_rotation` (our choices, measured on rendered streets)."""

    az_bin_deg: float = 0.2          # azimuth bin of the lidar's view grid
    el_bin_deg: float = 0.4          # elevation bin (a 64-beam sensor: about 0.4° apart)
    min_jump_m: float = 0.3          # a neighbour this much farther makes an edge point; up or down
    min_jump_rel: float = 0.25       # also by this share of its range (flat ground: beams step
                                     # outwards by less, about r * 0.4° / sensor height)
    max_jump_m: float = 4.0          # jumps are clipped here before the square root
    sigma_px: float = 2.0            # fall-off of the image-edge score
    canny: tuple[int, int] = (50, 150)
    step_deg: float = 0.4            # first step of the coordinate descent
    min_step_deg: float = 0.0125     # last step
    max_deg: float = 1.5             # no angle beyond this
    min_gain: float = 0.03           # relative score gain needed to accept a correction: on the real
                                     # KITTI frame 000008 the best gains 2 % (the given calibration
                                     # stands); on 8 rendered streets with a 0.3° error, 5-23 %


def lidar_edges(xyz: np.ndarray, settings: RefineSettings = RefineSettings()) -> tuple[np.ndarray, np.ndarray]:
    """Foreground depth-edge points of a scan: (idx (E,) int64 into ``xyz``, weights (E,), and
    ``edge_xyz`` (E, 3) where the edge is: the point moved to the mid-direction between it and its
    farther neighbour, at its own range (a point is inside the object's silhouette by up to one beam
    step; the edge lies half a step out, and without the move every top edge would pull the pitch)."""
    xyz = np.asarray(xyz, np.float64)[:, :3]
    r = np.linalg.norm(xyz, axis=1)
    az = np.degrees(np.arctan2(xyz[:, 1], xyz[:, 0]))
    el = np.degrees(np.arcsin(np.clip(xyz[:, 2] / np.maximum(r, 1e-9), -1, 1)))
    ia = np.floor((az + 180.0) / settings.az_bin_deg).astype(np.int64)
    ie = np.floor((el - el.min(initial=0.0)) / settings.el_bin_deg).astype(np.int64) + 1
    na, ne = int(np.ceil(360.0 / settings.az_bin_deg)) + 1, int(ie.max(initial=0)) + 2
    owner = np.full((ne, na), -1, np.int64)                 # nearest return per cell; border rows empty
    order = np.argsort(-r, kind="stable")                   # farthest first, nearest written last
    owner[ie[order], ia[order]] = order
    jump, nb_best = np.zeros(len(r)), np.full(len(r), -1, np.int64)
    for de, da in ((0, -1), (0, 1), (-1, 0), (1, 0)):
        nb = owner[ie + de, (ia + da) % na]
        d = np.where(nb >= 0, r[np.maximum(nb, 0)] - r, 0.0)      # empty neighbour cells say nothing
        if de:                                                    # up / down: flat ground steps outwards
            d = np.where(d >= settings.min_jump_rel * r, d, 0.0)
        better = d > jump
        jump, nb_best = np.where(better, d, jump), np.where(better, nb, nb_best)
    idx = np.flatnonzero(jump >= settings.min_jump_m)
    u = xyz[idx] / r[idx, None] + xyz[nb_best[idx]] / r[nb_best[idx], None]
    edge_xyz = u / np.linalg.norm(u, axis=1, keepdims=True) * r[idx, None]
    return idx, np.sqrt(np.minimum(jump[idx], settings.max_jump_m)), edge_xyz


def image_edge_score(image: np.ndarray, settings: RefineSettings = RefineSettings()) -> np.ndarray:
    """(H, W) float32 in (0, 1]: ``exp(-distance to the nearest Canny edge / sigma_px)``."""
    import cv2
    grey = cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2GRAY) if image.ndim == 3 else image
    edges = cv2.Canny(grey.astype(np.uint8), *settings.canny)
    dist = cv2.distanceTransform((edges == 0).astype(np.uint8), cv2.DIST_L2, 3)
    return np.exp(-dist / settings.sigma_px).astype(np.float32)


def rotation(angles_deg: np.ndarray) -> np.ndarray:
    """(3, 3) rotation of the rotation vector ``angles_deg`` (degrees, camera axes x, y, z)."""
    import cv2
    return cv2.Rodrigues(np.radians(np.asarray(angles_deg, np.float64)).reshape(3, 1))[0]


def corrected(camera: Camera, angles_deg: np.ndarray) -> Camera:
    """The camera with ``T_cam_lidar`` rotated by ``angles_deg`` in its own frame."""
    dT = np.eye(4)
    dT[:3, :3] = rotation(angles_deg)
    return replace(camera, T_cam_lidar=dT @ camera.T_cam_lidar)


def _score(views: list, angles: np.ndarray) -> float:
    """Weighted mean edge score of every view's edge points under the correction ``angles``."""
    num = den = 0.0
    for pts, w, camera, score in views:
        pr = project_points(pts, corrected(camera, angles))
        v = pr.valid
        uv = pr.uv[v]
        s = score[np.floor(uv[:, 1]).astype(np.int64), np.floor(uv[:, 0]).astype(np.int64)]
        num += float((w[v] * s).sum())
        den += float(w[v].sum())
    return num / den if den > 0 else 0.0


def edge_view(xyz: np.ndarray, camera: Camera, settings: RefineSettings = RefineSettings()) -> tuple:
    """(edge points, their weights, camera, image-edge score) of one scan seen by one camera."""
    if camera.image is None:
        raise ValueError(f"camera {camera.name}: calibration refinement needs the camera image")
    idx, w, pts = lidar_edges(xyz, settings)
    keep = project_points(pts, camera).valid
    return pts[keep], w[keep], camera, image_edge_score(camera.image, settings)


def refine_rotation(xyz, camera: Camera | None = None, settings: RefineSettings = RefineSettings()
                    ) -> tuple[np.ndarray, dict]:
    """The rotation correction (angles in degrees, camera axes) that best aligns the lidar's depth
    edges with the image's edges, and ``{"score_before", "score_after", "accepted", "edge_points",
    "angles_deg"}``. ``xyz`` and ``camera`` (with its image) of one scan, or ``xyz`` a list of
    :func:`edge_view` tuples of several scans of one camera (one correction for all: a rig's error
    stays). A correction that does not gain ``min_gain`` is returned as zeros."""
    views = xyz if camera is None else [edge_view(xyz, camera, settings)]
    best = np.zeros(3)
    s0 = s_best = _score(views, best)
    step = settings.step_deg
    while step >= settings.min_step_deg - 1e-12:
        moved = True
        while moved:
            moved = False
            for axis in range(3):
                for sign in (1.0, -1.0):
                    cand = best.copy()
                    cand[axis] += sign * step
                    if abs(cand[axis]) > settings.max_deg:
                        continue
                    s = _score(views, cand)
                    if s > s_best + 1e-9:
                        best, s_best, moved = cand, s, True
        step /= 2
    accepted = s_best >= s0 * (1 + settings.min_gain)
    info = {"score_before": round(s0, 5), "score_after": round(s_best, 5), "accepted": bool(accepted),
            "edge_points": int(sum(len(v[0]) for v in views)), "angles_deg": [round(float(a), 4) for a in best]}
    return (best if accepted else np.zeros(3)), info


def refine_sequence(seq, scan_ids=None, settings: RefineSettings = RefineSettings(),
                    cameras=None, prepare=None) -> dict[str, dict]:
    """One rotation correction per camera of a sequence, from the edges of its scans pooled
    (``scan_ids``: all of them by default; a rig's calibration error is the same in every scan);
    ``prepare(frame) -> frame`` runs on each frame first (the runner's motion compensation).
    Returns ``{camera name: info of refine_rotation}``; ``info["angles_deg"]`` is what
    :func:`apply_corrections` applies (zeros where the correction was not accepted)."""
    scan_ids = list(seq.scan_ids if scan_ids is None else scan_ids)
    views: dict[str, list] = {}
    for sid in scan_ids:
        frame = seq.frame(sid, images=True, labels=False)
        frame = prepare(frame) if prepare else frame
        for cam in frame.cameras:
            if cameras is None or cam.name in cameras:
                views.setdefault(cam.name, []).append(edge_view(frame.xyz, cam, settings))
    out = {}
    for name, v in views.items():
        angles, info = refine_rotation(v, None, settings)
        out[name] = info | {"angles_deg": [round(float(a), 4) for a in angles], "scans": len(v)}
    return out


def apply_corrections(frame, corrections: dict[str, dict]):
    """The frame with each named camera's ``T_cam_lidar`` corrected (:func:`refine_sequence`)."""
    cams = [corrected(c, np.asarray(corrections[c.name]["angles_deg"])) if c.name in corrections else c
            for c in frame.cameras]
    return replace(frame, cameras=cams)

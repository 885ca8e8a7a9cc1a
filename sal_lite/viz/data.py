"""Figures of the data tour (notebook 00, ``python -m sal_lite tour``): scans, images, projections.

Pipeline stage: data (paper §3.1: lidar scan P_t, images I_k, calibration). Every
projection goes through :func:`sal_lite.data.project_points`. Every scan is in the project's
lidar frame, x forward, y left, z up (converted nuScenes scans are rotated into it by
:mod:`sal_lite.data.convert`), so the bird's-eye axes are labelled that way. Unlabelled scans
are drawn by height (or remission) with a colour bar instead of a legend of classes. Colours follow the
SemanticKITTI colour map (``labels.CLASS_COLORS_RGB``; bicyclist teal, :data:`CLASS_COLORS`); the two original ids that the
19-class map folds away get their own colours: 99 other-object (cyan, ignored in
evaluation) and 16 on-rails (blue, evaluated as other-vehicle).
"""
from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Patch

from ..data.frame import Camera, Frame, project_points
from ..data.labels import CLASS_COLORS_RGB, LABEL_NAMES, to_learning

_EXTRA = {99: (50, 255, 255), 16: (0, 0, 255), 0: (0, 0, 0)}
#: the class colours of every figure: SemanticKITTI's, except bicyclist (learning id 7), whose official
#: (255, 40, 200) cannot be told from road's (255, 0, 255) at point size; teal instead
CLASS_COLORS = CLASS_COLORS_RGB.copy()
CLASS_COLORS[7] = (0, 130, 130)


def label_colors(sem: np.ndarray) -> np.ndarray:
    """(N, 3) float RGB in [0, 1] for original SemanticKITTI ids (N,)."""
    sem = np.asarray(sem).astype(np.int64)
    out = CLASS_COLORS[to_learning(sem)].astype(float) / 255
    for k, rgb in _EXTRA.items():
        out[sem == k] = np.array(rgb) / 255
    return out


def _legend(ax, ids, loc="upper right", ncol=1) -> None:
    ids = [int(i) for i in ids]
    handles = [Patch(color=label_colors(np.array([i]))[0], label=f"{i} {LABEL_NAMES.get(i, '?')}") for i in ids]
    ax.legend(handles=handles, loc=loc, fontsize=8, ncol=ncol, framealpha=0.8)


def _ax(ax, figsize):
    if ax is None:
        _, ax = plt.subplots(figsize=figsize, dpi=80)
    return ax


def show_image(image: np.ndarray, title: str = "", ax=None):
    """Show an (H, W, 3) uint8 image with pixel axes."""
    ax = _ax(ax, (12, 4))
    ax.imshow(image)
    ax.set(title=title, xlabel="u (px)", ylabel="v (px)")
    return ax


def bev(frame: Frame, extent_m: float = 40.0, ax=None, title: str | None = None, s: float = 0.4,
        color_by: str | None = None):
    """Bird's-eye view (lidar frame: x forward, y left, metres) with the field of view of each camera.

    color_by: ``"labels"`` (GT class, with a legend; the default when the scan has labels),
    ``"height"`` (z, m; the default for an unlabelled scan) or ``"remission"`` (0..1), with a colour bar.
    """
    ax = _ax(ax, (7, 7))
    color_by = color_by or ("labels" if frame.labels is not None else "height")
    if color_by not in ("labels", "height", "remission"):
        raise ValueError(f"color_by must be 'labels', 'height' or 'remission', got {color_by!r}")
    xyz = frame.xyz
    keep = (np.abs(xyz[:, 0]) < extent_m) & (np.abs(xyz[:, 1]) < extent_m)
    order = np.argsort(xyz[keep, 2])                    # draw high points last
    x, y = xyz[keep, 0][order], xyz[keep, 1][order]
    if color_by == "labels":
        sem = frame.sem[keep][order]
        ax.scatter(x, y, c=label_colors(sem), s=s, lw=0)
    else:
        v = xyz[keep, 2][order] if color_by == "height" else frame.points[keep, 3][order]
        lo, hi = (np.percentile(v, [1, 99]) if len(v) else (0, 1)) if color_by == "height" else (0, 1)
        sc = ax.scatter(x, y, c=v, s=s, lw=0, cmap="viridis", vmin=lo, vmax=hi)
        plt.colorbar(sc, ax=ax, fraction=0.04, pad=0.02, label="height z (m)" if color_by == "height" else "remission")
    for cam in frame.cameras:
        _fov(ax, cam, extent_m)
    what = "GT class" if color_by == "labels" else ("height" if color_by == "height" else "remission")
    ax.set(xlim=(-extent_m, extent_m), ylim=(-extent_m, extent_m), aspect="equal", xlabel="x forward (m)",
           ylabel="y left (m)", title=title or f"scan {frame.scan_id}: bird's-eye view by {what}")
    if color_by == "labels":
        _legend(ax, np.unique(frame.sem[keep]), loc="center left", ncol=1)
        ax.legend_.set_bbox_to_anchor((1.01, 0.5))
    return ax


def _fov(ax, cam: Camera, r: float) -> None:
    """Draw a camera's horizontal field of view as two rays from its centre (lidar frame)."""
    T = np.linalg.inv(cam.T_cam_lidar)
    c = T[:3, 3]
    for u in (0.0, cam.width):
        d = T[:3, :3] @ np.array([(u - cam.K[0, 2]) / cam.K[0, 0], 0.0, 1.0])
        d = d / np.linalg.norm(d[:2])
        ax.plot([c[0], c[0] + r * d[0]], [c[1], c[1] + r * d[1]], "k--", lw=0.6)


def depth_overlay(frame: Frame, camera: str | Camera | None = None, ax=None, max_depth: float = 50.0,
                  title: str | None = None, s: float = 3.0):
    """Lidar points drawn over the image, coloured by depth (m) with a colour bar."""
    cam = _camera(frame, camera)
    ax = show_image(cam.image, ax=ax)
    pr = project_points(frame.xyz, cam)
    v = pr.valid
    order = np.argsort(-pr.depth[v])
    sc = ax.scatter(pr.uv[v, 0][order], pr.uv[v, 1][order], c=pr.depth[v][order], s=s, lw=0, cmap="turbo",
                    vmin=0, vmax=max_depth)
    plt.colorbar(sc, ax=ax, fraction=0.025, pad=0.01, label="depth (m)")
    ax.set(xlim=(0, cam.width), ylim=(cam.height, 0),
           title=title or f"{cam.name}: {int(v.sum())} lidar points projected, pixel ~ P·T·[x y z 1]")
    return ax


def _camera(frame: Frame, camera) -> Camera:
    if isinstance(camera, Camera):
        return camera
    if camera is None:
        return frame.cameras[0]
    return frame.camera(camera)


def instance_colors(inst: np.ndarray) -> np.ndarray:
    """(N, 3) float RGB: a fixed pseudo-random colour per instance id (0 -> grey)."""
    inst = np.asarray(inst).astype(np.int64)
    rgb = np.stack([(inst * 97) % 255, (inst * 193 + 60) % 255, (inst * 41 + 120) % 255], -1) / 255
    rgb = 0.25 + 0.75 * rgb
    rgb[inst == 0] = 0.6
    return rgb


def panoptic_overlay(frame: Frame, camera: str | None = None, ax=None, s: float = 2.0):
    """Projected lidar points: stuff in its class colour (faint), things / objects by instance id,
    each instance labelled with its fine-grained name from ``frame.meta["instances"]``."""
    cam = _camera(frame, camera)
    if frame.labels is None:
        raise ValueError(f"scan {frame.scan_id!r} has no labels: panoptic_overlay needs labels "
                         "(use depth_overlay for an unlabelled scan)")
    ax = show_image((cam.image * 0.6).astype(np.uint8), ax=ax)
    pr = project_points(frame.xyz, cam)
    v = pr.valid
    uv, sem, inst = pr.uv[v], frame.sem[v], frame.inst[v]
    stuff = inst == 0
    ax.scatter(uv[stuff, 0], uv[stuff, 1], c=label_colors(sem[stuff]), s=s * 0.4, lw=0, alpha=0.5)
    ax.scatter(uv[~stuff, 0], uv[~stuff, 1], c=instance_colors(inst[~stuff]), s=s, lw=0)
    names = frame.meta.get("instances", {})
    for i in np.unique(inst[~stuff]):
        m = inst == i
        if m.sum() >= 15:
            u, w = np.median(uv[m], 0)
            ax.text(u, w, names.get(str(int(i)), {}).get("name", str(int(i))), fontsize=7, color="w",
                    ha="center", bbox=dict(fc="k", alpha=0.5, pad=1, lw=0))
    ax.set(xlim=(0, cam.width), ylim=(cam.height, 0),
           title=f"{cam.name}: GT panoptic labels ({len(np.unique(inst[~stuff]))} instances in view)")
    return ax


def gt2d(sem: np.ndarray, inst: np.ndarray, ax=None, title: str = "2D ground truth"):
    """Per-pixel 2D GT: class colours, instance boundaries in white."""
    ax = _ax(ax, (12, 4))
    rgb = label_colors(sem.ravel()).reshape(*sem.shape, 3)
    edge = np.zeros(sem.shape, bool)
    edge[:, 1:] |= inst[:, 1:] != inst[:, :-1]
    edge[1:] |= inst[1:] != inst[:-1]
    rgb[edge & (inst > 0)] = 1.0
    ax.imshow(rgb)
    ax.set(title=title, xlabel="u (px)", ylabel="v (px)")
    _legend(ax, [i for i in np.unique(sem) if i], loc="center left")
    ax.legend_.set_bbox_to_anchor((1.01, 0.5))
    return ax


def calibration_overlay(frame: Frame, cam_true: Camera, cam_err: Camera, ax=None, max_depth: float = 40.0,
                        title: str | None = None, crop: tuple[int, int, int, int] | None = None):
    """Thing points projected with the true (green) and the erroneous (red) calibration."""
    ax = show_image(cam_true.image, ax=ax)
    things = frame.inst > 0
    a, b = project_points(frame.xyz, cam_true), project_points(frame.xyz, cam_err)
    v = a.valid & b.valid & things & (a.depth < max_depth)
    ax.scatter(a.uv[v, 0], a.uv[v, 1], s=2, c="lime", lw=0, label="true calibration")
    ax.scatter(b.uv[v, 0], b.uv[v, 1], s=2, c="red", lw=0, label="written (erroneous) calibration")
    x0, x1, y0, y1 = crop or (0, cam_true.width, 0, cam_true.height)
    ax.set(xlim=(x0, x1), ylim=(y1, y0), title=title or "object points: true vs erroneous calibration")
    ax.legend(loc="upper right", fontsize=8, markerscale=4)
    return ax


def camera_ring(frame: Frame, overlay: bool = True, max_depth: float = 50.0):
    """All cameras of a multi-camera frame in a 2 × 3 grid, optionally with depth-coloured points."""
    n = len(frame.cameras)
    cols = min(n, 3)
    rows = int(np.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(4.5 * cols, 2.9 * rows), dpi=80, squeeze=False)
    sc = None
    for ax, cam in zip(axes.ravel(), frame.cameras):
        if overlay:
            pr = project_points(frame.xyz, cam)
            ax.imshow(cam.image)
            sc = ax.scatter(pr.uv[pr.valid, 0], pr.uv[pr.valid, 1], c=pr.depth[pr.valid], s=0.8, lw=0, cmap="turbo",
                            vmin=0, vmax=max_depth)
            ax.set(xlim=(0, cam.width), ylim=(cam.height, 0))
        else:
            ax.imshow(cam.image)
        ax.set_title(cam.name, fontsize=9)
        ax.axis("off")
    for ax in axes.ravel()[n:]:
        ax.axis("off")
    fig.tight_layout(h_pad=1.0)
    if sc is not None:                                   # one depth scale for all panels
        fig.colorbar(sc, ax=axes.ravel().tolist(), fraction=0.015, pad=0.01, label="depth (m)")
    return fig

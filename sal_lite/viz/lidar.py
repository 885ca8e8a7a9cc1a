"""Plots of the lidar side of the pseudo-label engine (paper §3.2, Fig. 3/4 style):
lidar masks projected into an image, bird's-eye views, stage timings, PQ curves."""
from __future__ import annotations

from typing import Mapping, Sequence

import matplotlib.pyplot as plt
import numpy as np

from ..data.frame import Camera, project_points

UNLABELLED = (0.75, 0.75, 0.75)


def instance_colours(instance: np.ndarray, seed: int = 3) -> np.ndarray:
    """(N, 3) float RGB in [0, 1]: a fixed random colour per id, grey for 0 (unlabelled)."""
    instance = np.asarray(instance)
    rng = np.random.default_rng(seed)
    table = rng.uniform(0.1, 0.95, (int(instance.max(initial=0)) + 1, 3))
    table[0] = UNLABELLED
    return table[instance]


def _axes(ax):
    return ax if ax is not None else plt.subplots(figsize=(8, 3), dpi=80)[1]


def image_points(camera: Camera, xyz: np.ndarray, instance: np.ndarray, ax=None,
                 title: str = "", size: float = 2.0, labelled_only: bool = False):
    """The camera image with lidar points (lidar frame, metres) drawn at their pixels,
    coloured by instance id (grey = unlabelled)."""
    ax = _axes(ax)
    proj = project_points(xyz, camera)
    sel = proj.valid & ((np.asarray(instance) > 0) if labelled_only else True)
    if camera.image is not None:
        ax.imshow(camera.image)
    ax.scatter(proj.uv[sel, 0], proj.uv[sel, 1], c=instance_colours(instance)[sel], s=size, linewidths=0)
    ax.set(xlim=(0, camera.width), ylim=(camera.height, 0), xlabel="u (px)", ylabel="v (px)",
           title=title or f"{camera.name}: lidar points by pseudo-label id (grey = none)")
    return ax


def label_changes(camera: Camera, xyz: np.ndarray, before: np.ndarray, after: np.ndarray, ax=None,
                  title: str = "what the refinement changed", size: float = 3.0):
    """The camera image with the lidar points a refinement touched: red = labelled before, unlabelled
    after (dropped); orange = moved to a segment that is not the one it came from (by the largest
    overlap of the old segment with the new ids); faint grey = unchanged labelled points."""
    ax = _axes(ax)
    before, after = np.asarray(before), np.asarray(after)
    proj = project_points(xyz, camera)
    dropped = (before > 0) & (after == 0)
    follow = np.zeros(int(before.max(initial=0)) + 1, np.int64)          # old id -> the new id most of it went to
    both = (before > 0) & (after > 0)
    if both.any():
        pairs, cnt = np.unique(np.stack([before[both], after[both]]), axis=1, return_counts=True)
        for (b, a), c in sorted(zip(pairs.T.tolist(), cnt), key=lambda t: t[1]):
            follow[b] = a
    moved = both & (after != follow[before])
    same = (before > 0) & ~dropped & ~moved
    if camera.image is not None:
        ax.imshow(camera.image, alpha=0.5)
    for m, col, lab in ((same, "0.6", "unchanged"), (moved, "tab:orange", "moved to another segment"),
                        (dropped, "tab:red", "dropped (now unlabelled)")):
        sel = m & proj.valid
        ax.scatter(proj.uv[sel, 0], proj.uv[sel, 1], c=col, s=size if m is not same else size / 3, linewidths=0,
                   label=f"{lab}: {int(sel.sum())} points")
    ax.set(xlim=(0, camera.width), ylim=(camera.height, 0), xlabel="u (px)", ylabel="v (px)", title=title)
    ax.legend(loc="upper right", fontsize=8, markerscale=3)
    return ax


def bev(xyz: np.ndarray, instance: np.ndarray | None = None, ax=None, title: str = "",
        extent: float = 40.0, size: float = 1.0):
    """Bird's-eye view (lidar frame, metres; the convention of every BEV in the notebooks: x forward
    to the right, y left up the page) coloured by instance id (grey = unlabelled), or by height z
    with a colour bar when ``instance`` is None."""
    ax = ax if ax is not None else plt.subplots(figsize=(5, 5), dpi=80)[1]
    sel = (np.abs(xyz[:, 0]) < extent) & (np.abs(xyz[:, 1]) < extent)
    if instance is None:
        pts = xyz[sel][np.argsort(xyz[sel, 2])]                      # high points on top
        sc = ax.scatter(pts[:, 0], pts[:, 1], c=pts[:, 2], s=size, linewidths=0, cmap="viridis")
        plt.colorbar(sc, ax=ax, fraction=0.04, pad=0.02, label="height z (m)")
    else:
        order = np.argsort(np.asarray(instance)[sel] > 0, kind="stable")   # labelled points on top
        pts, col = xyz[sel][order], instance_colours(instance)[sel][order]
        ax.scatter(pts[:, 0], pts[:, 1], c=col, s=size, linewidths=0)
    ax.set(aspect="equal", xlim=(-extent, extent), ylim=(-extent, extent), xlabel="x forward (m)", ylabel="y left (m)",
           title=title or ("bird's-eye view by height" if instance is None else "pseudo-labels, bird's-eye view"))
    return ax


def bev_mask(xyz: np.ndarray, mask: np.ndarray, labels: tuple[str, str] = ("yes", "no"), ax=None,
             title: str = "", extent: float = 40.0, size: float = 1.0):
    """Bird's-eye view (convention of :func:`bev`) of a boolean point mask: True points in colour,
    False in grey, with a legend naming both and counting their points."""
    ax = ax if ax is not None else plt.subplots(figsize=(5, 5), dpi=80)[1]
    mask = np.asarray(mask, bool)
    sel = (np.abs(xyz[:, 0]) < extent) & (np.abs(xyz[:, 1]) < extent)
    for m, col, lab in ((~mask, "0.75", labels[1]), (mask, "tab:purple", labels[0])):
        k = sel & m
        ax.scatter(xyz[k, 0], xyz[k, 1], c=col, s=size, linewidths=0, label=f"{lab} ({int(m.sum())} points)")
    ax.set(aspect="equal", xlim=(-extent, extent), ylim=(-extent, extent), xlabel="x forward (m)", ylabel="y left (m)",
           title=title)
    ax.legend(loc="lower left", fontsize=8, markerscale=6)
    return ax


def stage_timings(ours: Mapping[str, float], paper: Mapping[str, float] | None = None, ax=None,
                  title: str = "pseudo-label engine: seconds per scan"):
    """Horizontal bars of seconds per stage, ours beside the paper's (App. B, Table B.6) where given."""
    ax = ax if ax is not None else plt.subplots(figsize=(6, 3), dpi=80)[1]
    keys = list(ours)
    y = np.arange(len(keys))
    ax.barh(y - 0.2, [ours[k] for k in keys], 0.4, label="ours (CPU)")
    if paper:
        ax.barh(y + 0.2, [paper.get(k, 0.0) for k in keys], 0.4, label="paper (A100)")
    ax.set(yticks=y, yticklabels=keys, xlabel="seconds per scan", title=title)
    ax.invert_yaxis()
    ax.legend()
    return ax


def pq_curves(x: Sequence[float], curves: Mapping[str, Sequence[float]], ax=None,
              xlabel: str = "calibration error", ylabel: str = "class-agnostic PQ (%)", title: str = ""):
    """One line per method: ``curves[name][i]`` is the value at ``x[i]``."""
    ax = ax if ax is not None else plt.subplots(figsize=(5, 3.5), dpi=80)[1]
    for name, ys in curves.items():
        ax.plot(x, ys, marker="o", label=name)
    ax.set(xlabel=xlabel, ylabel=ylabel, title=title or f"{ylabel} vs {xlabel}")
    ax.grid(alpha=0.3)
    ax.legend()
    return ax


def attribution_bars(results: Mapping[str, dict], classes: Sequence[str] | None = None, axes=None,
                     title: str = "where the GT points in view end"):
    """Stacked bars, one per class, of the causes of :func:`sal_lite.experiments.stuff_attribution.
    attribution_on_scans` (share of the class's points in view), one panel per named result."""
    from ..lidar.attribution import CAUSE_TEXT, CAUSES
    names = list(results)
    if axes is None:
        _, axes = plt.subplots(1, len(names), figsize=(5.2 * len(names), 3.8), dpi=80, sharey=True, squeeze=False)
        axes = axes[0]
    colours = plt.get_cmap("tab10")(np.arange(len(CAUSES)))
    colours[0] = (0.75, 0.75, 0.75, 1.0)                       # kept: grey, the rest stand out
    for ax, name in zip(axes, names):
        counts = results[name]["counts"]
        cls = [c for c in (classes or counts) if c in counts]
        share = np.array([[counts[c][k] for k in CAUSES] for c in cls], float)
        share /= share.sum(1, keepdims=True)
        left = np.zeros(len(cls))
        for j, k in enumerate(CAUSES):
            ax.barh(cls, share[:, j], left=left, color=colours[j], label=CAUSE_TEXT[k])
            left += share[:, j]
        ax.set_xlim(0, 1)
        ax.invert_yaxis()
        ax.set_title(f"{name}: kept {results[name]['coverage_mean']:.2f} (stuff mean)", fontsize=9)
        ax.set_xlabel("share of the class's points in view")
    axes[-1].legend(fontsize=7, loc="center left", bbox_to_anchor=(1.0, 0.5))
    axes[0].figure.suptitle(title, fontsize=10)
    return axes

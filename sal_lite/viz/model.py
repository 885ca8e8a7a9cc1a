"""Figures of the SAL model (paper §3.4, App. A.2): loss curves and predicted instances.

    from sal_lite import viz
    viz.model.loss_curves("runs/sal.log.json")
    viz.model.instances_bev(points, instance)
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Mapping

import matplotlib.pyplot as plt
import numpy as np

LOSS_KEYS = ("loss", "obj", "mask", "dice", "token", "token_aux")


def read_log(path: str | Path) -> list[dict]:
    """Rows of a training log (``<ckpt>.log.json`` written by ``train``)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: training log not found (written beside the checkpoint)")
    return json.loads(path.read_text())


def loss_curves(log: str | Path | list[dict], ax=None, smooth: int = 5, dpi: int = 80):
    """Loss terms (final decoder layer, unweighted; ``loss`` = weighted total over all layers)
    against the training step, log-scaled, smoothed by a running mean of ``smooth`` steps."""
    rows = read_log(log) if not isinstance(log, list) else log
    if ax is None:
        _, ax = plt.subplots(figsize=(7, 3.5), dpi=dpi)
    steps = np.array([r["step"] for r in rows])
    for key in LOSS_KEYS:
        vals = np.array([r.get(key, np.nan) for r in rows], float)
        if not np.isfinite(vals).any() or np.nanmax(vals) <= 0:
            continue
        k = max(1, min(smooth, len(vals)))
        ax.plot(steps[k - 1:], np.convolve(vals, np.ones(k) / k, "valid"), label=key)
    ax.set_yscale("log")
    ax.set_xlabel("training step")
    ax.set_ylabel("loss")
    ax.set_title("SAL model training losses")
    ax.legend(fontsize=7, ncol=6, loc="upper center", bbox_to_anchor=(0.5, -0.2), frameon=False,
              handlelength=1.2, columnspacing=0.8)          # below the x label: it hides no curve
    ax.figure.tight_layout()
    return ax


def instances_bev(points: np.ndarray, instance: np.ndarray, ax=None, title: str = "predicted instances",
                  extent: float = 40.0, dpi: int = 80, seed: int = 0):
    """Bird's-eye view (x forward, y left, metres) of points coloured by instance id; 0 grey."""
    points, instance = np.asarray(points), np.asarray(instance)
    if len(points) != len(instance):
        raise ValueError(f"points ({len(points)}) and instance ({len(instance)}) lengths differ")
    if ax is None:
        _, ax = plt.subplots(figsize=(5, 5), dpi=dpi)
    k = int(instance.max()) if len(instance) else 0
    colours = np.random.default_rng(seed).uniform(0.15, 0.95, (k + 1, 3))
    colours[0] = 0.8
    bg = instance == 0
    ax.scatter(points[bg, 0], points[bg, 1], s=0.2, c=[colours[0]], label="no segment")
    ax.scatter(points[~bg, 0], points[~bg, 1], s=0.3, c=colours[instance[~bg]])
    ax.set_xlim(-extent, extent)
    ax.set_ylim(-extent, extent)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m, forward)")
    ax.set_ylabel("y (m, left)")
    ax.set_title(f"{title} ({k} segments)")
    if bg.any():                                   # a legend only where grey points exist
        ax.legend(loc="upper right", fontsize=7, markerscale=20)
    return ax


def samples_bev(points_list: list, instance_list: list, titles: list, extent: float = 40.0,
                dpi: int = 80, size: float = 3.6):
    """Side-by-side bird's-eye views (one per (points (N, ≥2), instance (N,)) pair; metres)
    via :func:`instances_bev`, e.g. partial labels → frustum filter → FrankenFrustum → mix."""
    if not (len(points_list) == len(instance_list) == len(titles)):
        raise ValueError(f"{len(points_list)} point sets, {len(instance_list)} instance sets, {len(titles)} titles")
    fig, axes = plt.subplots(1, len(titles), figsize=(size * len(titles), size), dpi=dpi, squeeze=False)
    for ax, p, i, t in zip(axes[0], points_list, instance_list, titles):
        instances_bev(p, i, ax=ax, title=t, extent=extent)
    fig.tight_layout()
    return fig


def table1_bars(table, paper: Mapping[str, float], labels: Mapping[str, str], ax=None, dpi: int = 80,
                seeds=None):
    """Paper Table 1 (PQ, ``paper``: variant -> PQ, in row order) beside ours (full-cloud
    class-agnostic PQ, mean over the classes present in GT) from a ``partial_labels`` table
    (:mod:`sal_lite.experiments.results`, e.g. ``sal_lite/assets/table1_classroom.json``);
    ``labels``: variant -> tick label. ``seeds``: the file's ``seeds`` table, whose rows
    (``partial_labels:<variant>``) add the mean ± std over training seeds as black error bars."""
    if ax is None:
        _, ax = plt.subplots(figsize=(8.5, 3.8), dpi=dpi)
    rows = list(paper)
    x = np.arange(len(rows))
    ours = [table.value(k, "full/pq_present") for k in rows]
    paper = [paper[k] for k in rows]
    ax.bar(x - 0.2, paper, 0.4, label="paper (real KITTI, 300 queries)", color="0.6")
    ax.bar(x + 0.2, ours, 0.4, label="ours, seed 0 (the shipped models)", color="tab:orange")
    if seeds is not None:
        have = [i for i, k in enumerate(rows) if f"partial_labels:{k}" in seeds]
        if have:
            m = [seeds.value(f"partial_labels:{rows[i]}", "full/pq_present") for i in have]
            sd = [seeds.value(f"partial_labels:{rows[i]}", "full/pq_present std") for i in have]
            n = len(seeds.row(f"partial_labels:{rows[have[0]]}").info.get("seeds", ()))
            ax.errorbar(x[have] + 0.2, m, yerr=sd, fmt="o", c="k", ms=4, capsize=3,
                        label=f"ours, mean ± std over {n} seeds")
    ax.set_xticks(x, [labels[k] for k in rows], fontsize=8)
    ax.set_ylabel("class-agnostic PQ (%)\n(classes present in GT)")
    ax.set_ylim(0, 100)
    ax.set_title("Table 1: training with partial labels (val, full cloud)")
    ax.legend(fontsize=7, loc="upper left")
    ax.figure.tight_layout()
    return ax

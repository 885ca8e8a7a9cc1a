"""Figures of the demo and the reproduction report (paper §4, Table 4; notebooks 07, 08).

* :func:`zero_shot_bars` - zero-shot PQ per source and setting, the paper's Table 4 beside;
* :func:`class_maps` - GT classes and each source's zero-shot classes of one scan (BEV);
* :func:`paper_vs_ours` - every ordering's two quantities, paper (x) against ours (y).

BEV panels are in the lidar frame (x forward, y left, metres).
"""
from __future__ import annotations

from typing import Mapping, Sequence

import matplotlib.pyplot as plt
import numpy as np

from ..data.labels import CLASS_COLORS_RGB, CLASS_NAMES, to_learning

SETTINGS = (("frustum", "semantic_kitti"), ("full", "semantic_kitti"), ("frustum", "super"), ("full", "super"))


def zero_shot_bars(table, paper: Mapping[str, float] | None = None, ax=None, metric: str = "pq"):
    """Grouped bars of a ``zero_shot`` table (:mod:`sal_lite.experiments.zero_shot`; rows
    ``<source>/<frustum|full>``, metrics ``<vocab>/<metric>``, percent) per setting; paper values
    (keys ``<source>/<where>/<vocab>``, e.g. ``sal_lite.experiments.paper.TABLE4_ZERO_SHOT``;
    None: none) as black ticks."""
    paper = {} if paper is None else paper
    sources = sorted({v.split("/")[0] for v in table.variants}, key=lambda s: (s != "SAL", s))
    fig = None
    if ax is None:
        fig, ax = plt.subplots(figsize=(7, 3.5), dpi=80)
    w = 0.8 / max(len(sources), 1)
    for i, src in enumerate(sources):
        x = np.arange(len(SETTINGS)) + (i - (len(sources) - 1) / 2) * w
        ys = [table.value(f"{src}/{wh}", f"{v}/{metric}") for wh, v in SETTINGS]
        ax.bar(x, ys, w, label=f"{src} (ours)")
        pys = [paper.get(f"{src}/{wh}/{v}", np.nan) for wh, v in SETTINGS]
        ax.scatter(x, pys, marker="_", s=300, c="k", label="paper" if i == 0 else None, zorder=3)
    ax.set_xticks(range(len(SETTINGS)), [f"{wh}\n{'default' if v == 'semantic_kitti' else 'super-classes'}"
                                         for wh, v in SETTINGS])
    ax.set(ylabel=f"{metric.upper()} [%] (classes present in GT)", title="zero-shot LPS (paper Table 4)")
    ax.legend(fontsize=8)
    return fig or ax.figure


def class_maps(frame, sources: Mapping[str, object], encoder, extent: float = 40.0):
    """1 + len(sources) BEV panels: GT classes, then each source's zero-shot SemanticKITTI classes.
    sources: name -> ``frame -> (instance (N,), tokens (K, D))``."""
    from ..prompt.zeroshot import zero_shot_segment
    from .prompt import plot_bev_classes
    panels = [("ground truth", to_learning(frame.sem))]
    for name, src in sources.items():
        inst, tok = src(frame)
        panels.append((f"{name}: zero-shot", zero_shot_segment(inst, tok, encoder)[0]))
    fig, axes = plt.subplots(1, len(panels), figsize=(5.5 * len(panels), 5), dpi=80)
    for ax, (title, sem) in zip(np.atleast_1d(axes), panels):
        plot_bev_classes(frame.xyz, sem, CLASS_NAMES, CLASS_COLORS_RGB, ax=ax, extent=extent,
                         title=f"scan {frame.scan_id}, {title}")
    fig.tight_layout()
    return fig


def paper_vs_ours(rows: Sequence[dict], ax=None):
    """Scatter of each ordering's two quantities: paper value (x) vs ours (y), percent; a line
    joins the pair, green if the ordering is reproduced, red if not."""
    fig = None
    if ax is None:
        fig, ax = plt.subplots(figsize=(5, 5), dpi=80)
    colour = {"yes": "tab:green", "no": "tab:red"}
    for r in rows:
        if r["reproduced"] not in colour:
            continue
        ax.plot([r["paper_a"], r["paper_b"]], [r["ours_a"], r["ours_b"]], "-o", c=colour[r["reproduced"]],
                ms=4, lw=1)
    ax.plot([0, 100], [0, 100], ":", c="grey", lw=1)
    ax.plot([], [], "-o", c="tab:green", label="ordering reproduced")
    ax.plot([], [], "-o", c="tab:red", label="not reproduced")
    ax.set(xlabel="paper [%]", ylabel="ours [%]", title="each ordering: paper vs ours", xlim=(0, 100), ylim=(0, 100))
    ax.legend(fontsize=8)
    return fig or ax.figure

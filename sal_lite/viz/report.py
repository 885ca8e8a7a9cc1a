"""Figures of the demo and the reproduction report (paper §4, Table 4; notebooks 07, 08).

* :func:`zero_shot_bars` - zero-shot PQ per source and setting, the paper's Table 4 beside;
* :func:`class_maps` - GT classes and each source's zero-shot classes of one scan (BEV);
* :func:`paper_vs_ours` - every ordering's margin, paper beside ours (central claims first).

BEV panels are in the lidar frame (x forward, y left, metres).
"""
from __future__ import annotations

from typing import Mapping, Sequence

import matplotlib.pyplot as plt
import numpy as np

from ..data.labels import CLASS_NAMES, to_learning
from .data import CLASS_COLORS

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
        plot_bev_classes(frame.xyz, sem, CLASS_NAMES, CLASS_COLORS, ax=ax, extent=extent,
                         title=f"scan {frame.scan_id}, {title}")
    fig.tight_layout()
    return fig


def paper_vs_ours(rows: Sequence[dict], ax=None):
    """One row per ordering of :func:`sal_lite.experiments.report.ordering_rows`: the margin by which
    it holds (its ``paper_margin`` / ``margin`` / ``margin_std``, computed by the same function as the
    verdict: a − b for ">", b − a for "<", at most a for a gap that must be in a's favour; PQ points),
    the paper's (grey) beside ours, coloured by the verdict (green: reproduced, the margin beyond the
    seed spread; orange: holds, but within the spread or on one seed; red: does not hold), with the
    seed spread of our margin as an error bar where it was measured. Right of zero = the ordering
    holds. Central claims are listed first and in bold; unmeasured orderings are left out."""
    colour = {"yes": "tab:green", "no": "tab:red", "within spread": "tab:orange", "one seed": "tab:orange"}
    rows = [r for r in rows if r["reproduced"] in colour]
    rows = sorted(rows, key=lambda r: not r.get("central"))          # stable: central claims first
    fig = None
    if ax is None:
        fig, ax = plt.subplots(figsize=(8, 0.32 * len(rows) + 1.4), dpi=80)

    y = np.arange(len(rows))[::-1]
    paper = [r["paper_margin"] for r in rows]
    ours = [r["margin"] for r in rows]
    err = [r["margin_std"] or 0.0 for r in rows]
    ax.barh(y + 0.2, paper, 0.4, color="0.7", label="paper")
    bars = ax.barh(y - 0.2, ours, 0.4, xerr=err, error_kw={"lw": 0.8, "capsize": 2},
                   color=[colour[r["reproduced"]] for r in rows], label="ours")
    ax.bar_label(bars, labels=[f"{m:+.1f}" for m in ours], fontsize=6, padding=2)   # a near-zero bar stays visible
    ax.axvline(0, c="k", lw=0.8)
    ax.set_yticks(y, [r["name"] for r in rows], fontsize=8)
    for t, r in zip(ax.get_yticklabels(), rows):
        t.set_fontweight("bold" if r.get("central") else "normal")
    ax.set(xlabel="margin by which the ordering holds (PQ points; < 0: it does not; bar: ± seed spread)",
           title="each ordering: paper vs ours (bold: the paper's central claims)")
    from matplotlib.patches import Patch
    ax.legend(handles=[Patch(color="0.7", label="paper"), Patch(color="tab:green", label="ours: reproduced"),
                       Patch(color="tab:orange", label="ours: holds within spread / one seed"),
                       Patch(color="tab:red", label="ours: does not hold")], fontsize=7, loc="lower right")
    return fig or ax.figure

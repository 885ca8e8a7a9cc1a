"""Figures of the mask stage (paper §3.2, Alg. 1 L6-L7): mask overlays, the hierarchy, flattening.

All functions take mask records (:mod:`sal_lite.masks.records`) and a (H, W, 3) uint8
RGB image and draw on matplotlib axes (created when ``ax`` is None). Colours are
deterministic (fixed seed), so figures are stable between runs.
"""
from __future__ import annotations

from typing import Sequence

import matplotlib.pyplot as plt
import numpy as np


def mask_colours(n: int, seed: int = 0) -> np.ndarray:
    """(n, 3) float in [0, 1]: distinct-ish random colours, the same for the same seed."""
    rng = np.random.default_rng(seed)
    return rng.uniform(0.15, 1.0, size=(n, 3))


def overlay(image: np.ndarray, masks: Sequence[dict], alpha: float = 0.55,
            order: str = "large_first") -> np.ndarray:
    """(H, W, 3) float RGB in [0, 1]: image with each mask tinted in its own colour.

    ``order="large_first"`` paints large masks first so that smaller (nested) masks stay
    visible on top, as SAM's own figures do; ``"given"`` paints in list order.
    """
    out = image.astype(np.float64) / 255.0
    idx = list(range(len(masks)))
    if order == "large_first":
        idx.sort(key=lambda i: -masks[i]["area"])
    colours = mask_colours(len(masks))
    for i in idx:
        seg = masks[i]["segmentation"]
        out[seg] = (1 - alpha) * out[seg] + alpha * colours[i]
    return out


def show_masks(image: np.ndarray, masks: Sequence[dict], ax=None, title: str | None = None,
               alpha: float = 0.55):
    """Draw the image with its masks tinted; title says how many masks. Returns the axes."""
    if ax is None:
        _, ax = plt.subplots(figsize=(12, 4), dpi=80)
    ax.imshow(overlay(image, masks, alpha))
    ax.set_title(title or f"{len(masks)} masks")
    ax.set_xlabel("u (px)")
    ax.set_ylabel("v (px)")
    return ax


def show_hierarchy(image: np.ndarray, masks: Sequence[dict], key: str = "level", dpi: int = 80,
                   names: dict | None = None, label: str = ""):
    """One panel per value of ``masks[i][key]``: the classical hierarchy's cuts (``level`` 0 =
    finest) or LiteSAM's three outputs (pass ``names={0: "sub-part", 1: "part", 2: "whole"}``).
    ``label`` (e.g. the backend) starts every panel title."""
    values = sorted({m[key] for m in masks})
    fig, axes = plt.subplots(len(values), 1, figsize=(12, 3.2 * len(values)), dpi=dpi, squeeze=False)
    for ax, v in zip(axes[:, 0], values):
        sel = [m for m in masks if m[key] == v]
        what = names.get(v, f"{key} {v}") if names else f"{key} {v}"
        show_masks(image, sel, ax=ax, title=f"{label + ': ' if label else ''}{what}: {len(sel)} masks "
                   f"(median area {int(np.median([m['area'] for m in sel]))} px)")
    fig.tight_layout()
    return fig


def compare_flattening(image: np.ndarray, results: dict[str, Sequence[dict]], dpi: int = 60):
    """One panel per flattening result (``{"NMS by area": masks, ...}``), stacked vertically."""
    fig, axes = plt.subplots(len(results), 1, figsize=(12, 3.4 * len(results)), dpi=dpi, squeeze=False)
    for ax, (name, masks) in zip(axes[:, 0], results.items()):
        show_masks(image, masks, ax=ax, title=f"{name}: {len(masks)} non-overlapping masks")
    fig.tight_layout()
    return fig


def part_vs_whole_scores(masks: Sequence[dict], ax=None, key: str = "predicted_iou", label: str | None = None):
    """Each nested pair (a part and the smallest mask holding ≥ 90 % of it,
    :func:`sal_lite.masks.flatten.nested_pairs`): the whole's score (x) against the part's (y).
    Above the diagonal the part wins, so NMS by score keeps the part and drops the whole.
    ``key``: the record field holding the score; ``label``: what the axes call it (default ``key``;
    LiteSAM writes its boundary confidence into SAM's ``predicted_iou`` field)."""
    from ..masks.flatten import nested_pairs
    if ax is None:
        _, ax = plt.subplots(figsize=(5, 4), dpi=80)
    pairs = nested_pairs(masks)
    score = np.array([m[key] for m in masks])
    if len(pairs) == 0:
        ax.set_title("no nested pairs")
        return ax
    child, parent = score[pairs[:, 0]], score[pairs[:, 1]]
    wins = child > parent
    ax.scatter(parent[~wins], child[~wins], s=12, c="tab:blue", label=f"whole scores higher ({(~wins).sum()})")
    ax.scatter(parent[wins], child[wins], s=12, c="tab:red", label=f"part scores higher ({wins.sum()})")
    lo, hi = float(min(child.min(), parent.min())), float(max(child.max(), parent.max()))
    ax.plot([lo, hi], [lo, hi], "k--", lw=0.8)
    label = label or key
    ax.set_xlabel(f"{label} of the whole (parent mask)")
    ax.set_ylabel(f"{label} of the part (child mask)")
    ax.set_title(f"part vs the whole it lies in: part wins {100 * wins.mean():.0f} % of {len(pairs)} pairs")
    ax.legend(loc="upper left", fontsize=8)
    return ax


def score_vs_area(masks: Sequence[dict], ax=None, key: str = "predicted_iou"):
    """Scatter of a mask score against log area: why sorting by score prefers parts."""
    if ax is None:
        _, ax = plt.subplots(figsize=(5, 3.5), dpi=80)
    area = np.array([m["area"] for m in masks])
    score = np.array([m[key] for m in masks])
    c = np.array([m.get("level", 0) for m in masks])
    sc = ax.scatter(area, score, c=c, s=10, cmap="viridis")
    ax.set_xscale("log")
    ax.set_xlabel("mask area (px)")
    ax.set_ylabel(key)
    ax.set_title(f"{key} vs area ({len(masks)} masks)")
    plt.colorbar(sc, ax=ax, label="level")
    return ax

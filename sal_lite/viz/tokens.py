"""Figures of the token stage (paper §3.2, App. A.1, Fig. A.6): crops, zero-shot labels of
crops (visualisation only, as the paper stresses), accuracies, any-text query maps."""
from __future__ import annotations

from typing import Mapping, Sequence

import matplotlib.pyplot as plt
import numpy as np


def crop_grid(crops: Sequence[np.ndarray], titles: Sequence[str] | None = None, ncols: int = 8,
              title: str = "", colours: Sequence[str] | None = None, dpi: int = 70):
    """Grid of (h, w, 3) uint8 crops with a small title each (``colours``: title colours)."""
    n = len(crops)
    nrows = max(1, -(-n // ncols))
    fig, axes = plt.subplots(nrows, ncols, figsize=(1.5 * ncols, 1.9 * nrows), dpi=dpi, squeeze=False)
    for i, ax in enumerate(axes.ravel()):
        ax.axis("off")
        if i < n:
            ax.imshow(crops[i])
            if titles is not None:
                ax.set_title(titles[i], fontsize=8, color=(colours[i] if colours else "black"))
    fig.suptitle(title, fontsize=10)
    fig.tight_layout(h_pad=1.2)
    return fig


def accuracy_bars(acc: Mapping[str, float], title: str = "zero-shot top-1 accuracy",
                  chance: float | None = None, dpi: int = 70):
    """Horizontal bars of accuracies (fractions) in percent, with an optional chance line."""
    fig, ax = plt.subplots(figsize=(6, 0.45 * len(acc) + 1.0), dpi=dpi)
    names, vals = list(acc), [100 * v for v in acc.values()]
    ax.barh(names, vals, color="tab:blue")
    for y, v in enumerate(vals):
        ax.text(v + 1, y, f"{v:.1f} %", va="center", fontsize=8)
    if chance is not None:
        ax.axvline(100 * chance, color="grey", ls="--", label=f"chance {100 * chance:.1f} %")
        ax.legend(loc="lower right", fontsize=8)
    ax.set_xlim(0, 105)
    ax.set_xlabel("top-1 accuracy (%)")
    ax.invert_yaxis()
    ax.set_title(title)
    fig.tight_layout()
    return fig


def query_map(image: np.ndarray, masks: Sequence[dict], scores: np.ndarray, query: str,
              dpi: int = 70):
    """The image above a map of each mask's score for a text query (colour bar; unmasked pixels
    and scores below 0.05 are not coloured). ``scores`` (M,) e.g. softmax(query vs "other")."""
    heat = np.full(image.shape[:2], np.nan)
    for m, s in zip(masks, scores):
        heat[np.asarray(m["segmentation"], bool)] = s
    fig, axes = plt.subplots(2, 1, figsize=(10, 6.4), dpi=dpi)       # stacked: a KITTI image is 3.3 : 1
    axes[0].imshow(image)
    axes[0].set_title("camera image")
    axes[1].imshow(image)
    low = np.where(heat < 0.05, np.nan, heat)      # p < 0.05 left clear, so the scene shows through
    im = axes[1].imshow(low, cmap="magma", vmin=0, vmax=1, alpha=0.8)
    axes[1].set_title(f"P('{query}' | mask) vs 'other'")
    for ax in axes:
        ax.set_xlabel("u (px)")
        ax.set_ylabel("v (px)")
    fig.colorbar(im, ax=axes[1], fraction=0.02, label="probability (clear: < 0.05)")
    fig.tight_layout()
    return fig


def confusion(truth: Sequence[int], pred: Sequence[int], names: Sequence[str],
              title: str = "crop classification (rows: GT, columns: predicted)", dpi: int = 70):
    """Row-normalised confusion matrix of class indices (percent), with a colour bar."""
    k = len(names)
    cm = np.zeros((k, k))
    np.add.at(cm, (np.asarray(truth), np.asarray(pred)), 1)
    cm = 100 * cm / np.maximum(cm.sum(1, keepdims=True), 1)
    fig, ax = plt.subplots(figsize=(8, 7), dpi=dpi)
    im = ax.imshow(cm, cmap="Blues", vmin=0, vmax=100)
    ax.set_xticks(range(k), names, rotation=90, fontsize=8)
    ax.set_yticks(range(k), names, fontsize=8)
    ax.set_xlabel("predicted class")
    ax.set_ylabel("ground-truth class")
    ax.set_title(title, fontsize=9)
    fig.colorbar(im, ax=ax, fraction=0.04, label="% of the GT class's crops")
    fig.tight_layout()
    return fig

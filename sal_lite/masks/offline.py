"""Offline stand-in for SAM: a classical multi-scale segmentation hierarchy (paper §3.2, Alg. 1 L6).

SAL starts from SAM's automatic masks: an *overlapping* set of sub-parts, parts and
wholes, ~171 per image on SemanticKITTI (App. A.1). No SAM weights can ship with this
project, so the default backend builds a comparable overlapping hierarchy with
classical image processing, in the same record format (:mod:`sal_lite.masks.records`):

1. **Superpixels** (:mod:`sal_lite.masks.superpixels`): SLIC-style k-means in CIELAB + xy,
   ~2400 superpixels per 1242×375 image.
2. **Merge tree** (:mod:`sal_lite.masks.hierarchy`): agglomerative merging of adjacent
   regions by colour difference and boundary gradient, down to one region.
3. **Masks = admissible tree nodes alive at several cuts** (``levels``: the number of
   regions left, e.g. 200, 100, 50, 25). A cut of a merge tree is a partition of the whole
   image, and its coarse cuts merge objects into the road or a facade; SAM never returns
   such masks (its masks answer a point prompt and pass quality filters). So a node is
   admissible only if it is *homogeneous* (stuff: RMS Lab std ≤ ``stuff_sigma``) or
   *object-like* (≤ ``max_mixed_frac`` of the image and filling ≥ ``min_fill`` of its
   bounding box); an inadmissible node is replaced by its children, recursively. A node
   emitted at several cuts appears once. Masks of different levels are nested, so they
   overlap like SAM's sub-part/part/whole masks. Masks under ``min_area`` px (100, SAM's
   ``min_mask_region_area``, Table A.1) are dropped.
4. **Scores**, in SAM's keys: ``predicted_iou`` = exp(−σ/τ) with σ the RMS CIELAB
   standard deviation inside the mask: a homogeneity score. A uniform part scores higher
   than the whole it belongs to in ~75 % of nested pairs on the samples (the bias the
   paper attributes to score-sorted NMS, App. A.1); large uniform stuff such as sky scores
   high too. ``stability_score`` = 1 − birth/death (clipped at 0: merge costs are not
   monotone), the fraction of the merge-cost range over which the node exists in the tree,
   an analogue of SAM's stability (how robust a mask is to the threshold).
   ``level`` (0 = finest cut) and ``node`` (tree node id) are extra keys.

How it differs from SAM, honestly: it knows nothing about objects. It groups pixels by
colour and edges only, so a whole object appears as one mask only where its parts are
separated from the surroundings by a stronger edge than from each other; shadows,
reflections and similar-coloured neighbours are merged or split wrongly far more often
than SAM does; scores are heuristics, not learned IoU estimates; masks are unions of
superpixels, so boundaries are only as good as SLIC's. It is deterministic (no random
numbers at all) and takes about 1-2.5 s per 1242×375 image on a shared 2-core machine.
On the synthetic samples it returns more masks than SAM (≈ 230 per image vs SAM's 171;
≈ 100 after NMS by area vs SAM's 45), and its hierarchy holds fewer whole objects
(measured in notebook 01).
"""
from __future__ import annotations

import time

import cv2
import numpy as np
from scipy import ndimage

from .hierarchy import Tree, build_tree
from .records import DEFAULT_PRESET, check_image, preset_params
from .superpixels import slic, to_lab

#: Named parameter sets (values are ours unless cited; tuned on KITTI-sized 1242×375 images).
PRESETS: dict[str, dict] = {
    "paper": dict(
        n_segments=2400,  # superpixels per image: ~190 px each at 1242x375, fine enough for far cars
        compactness=10.0,  # SLIC m (Lab units per grid step): boundaries follow colour, not the grid
        n_iter=5,  # k-means iterations on the half-resolution image
        blur_sigma=1.0,  # Gaussian smoothing (px) before everything: removes sensor/texture noise
        beta=4.0,  # weight of the boundary gradient in the merge cost (vs mean-colour difference)
        gamma=0.0,  # merge-cost discount for enclosed regions (window in a body): cost *= 1 - gamma*share
        levels=(200, 100, 50, 25),  # tree cuts (regions left) = granularities, like SAM's 3 per prompt
        tau=8.0,  # homogeneity scale (Lab units) of predicted_iou = exp(-sigma / tau)
        min_area=100,  # drop masks under 100 px: SAM's min_mask_region_area (Table A.1)
        max_mixed_frac=0.05,  # a mixed (non-homogeneous) mask may cover at most 5 % of the image ...
        min_fill=0.6,  # ... and must fill >= 60 % of its bounding box (compact, object-like) ...
        stuff_sigma=4.0,  # ... unless homogeneous (RMS Lab std <= 4: road, sky, a facade)
    ),
    "classroom": dict(
        n_segments=1200,  # half the superpixels: faster, coarser boundaries, misses far objects
        compactness=10.0,  # as paper preset
        n_iter=3,  # fewer k-means iterations
        blur_sigma=1.0,  # as paper preset
        beta=4.0,  # as paper preset
        gamma=0.0,  # as paper preset
        levels=(100, 50, 25),  # fewer, coarser cuts
        tau=8.0,  # as paper preset
        min_area=100,  # as paper (Table A.1)
        max_mixed_frac=0.05,  # as paper preset
        min_fill=0.6,  # as paper preset
        stuff_sigma=4.0,  # as paper preset
    ),
}


def colour_gradient(lab: np.ndarray) -> np.ndarray:
    """(H, W) float32 CIELAB gradient magnitude (Lab units per px), Sobel on each channel."""
    g2 = np.zeros(lab.shape[:2], dtype=np.float32)
    for c in range(3):
        gx = cv2.Sobel(lab[..., c], cv2.CV_32F, 1, 0, ksize=3) / 8.0
        gy = cv2.Sobel(lab[..., c], cv2.CV_32F, 0, 1, ksize=3) / 8.0
        g2 += gx * gx + gy * gy
    return np.sqrt(g2)


def _sigma(s: np.ndarray) -> float:
    """RMS CIELAB standard deviation inside a region from its (n, ΣLab, ΣLab²) stats."""
    var = np.maximum(s[4:7] / s[0] - (s[1:4] / s[0]) ** 2, 0.0)
    return float(np.sqrt(var.mean()))


def node_boxes(tree: Tree, label: np.ndarray) -> np.ndarray:
    """(nodes, 4) int: [y0, x0, y1, x1) pixel box of every tree node (end exclusive)."""
    k = tree.n_leaves
    box = np.zeros((k + len(tree.children), 4), dtype=np.int64)
    for i, sl in enumerate(ndimage.find_objects(label + 1)):
        box[i] = (sl[0].start, sl[1].start, sl[0].stop, sl[1].stop) if sl else (0, 0, 1, 1)
    for j, (a, b) in enumerate(tree.children):
        box[k + j, :2] = np.minimum(box[a, :2], box[b, :2])
        box[k + j, 2:] = np.maximum(box[a, 2:], box[b, 2:])
    return box


def bbox_fill(tree: Tree, box: np.ndarray) -> np.ndarray:
    """(nodes,) float: area / bounding-box area of every tree node (1 = a filled rectangle)."""
    return tree.stats[:, 0] / np.maximum((box[:, 2] - box[:, 0]) * (box[:, 3] - box[:, 1]), 1)


class OfflineMaskGenerator:
    """SAM-like automatic mask generator without a network (see the module docstring).

    ``generate(image)`` takes a (H, W, 3) uint8 RGB image and returns a list of mask
    records (overlapping across levels). ``last_timing`` holds the seconds per stage.
    """

    def __init__(self, preset: str = DEFAULT_PRESET, **overrides):
        self.params = preset_params(PRESETS, preset, overrides, "OfflineMaskGenerator")
        self.preset = preset
        self.last_timing: dict[str, float] = {}

    def generate(self, image: np.ndarray) -> list[dict]:
        """Mask records of one (H, W, 3) uint8 RGB image, ordered by level then tree node."""
        p, t = self.params, [time.perf_counter()]
        lab = to_lab(check_image(image), p["blur_sigma"])
        label = slic(lab, p["n_segments"], p["compactness"], p["n_iter"])
        t.append(time.perf_counter())
        tree = build_tree(label, lab, colour_gradient(lab), p["beta"], p["gamma"])
        t.append(time.perf_counter())
        masks = self._records(tree, label)
        t.append(time.perf_counter())
        self.last_timing = dict(zip(("superpixels", "tree", "records"), np.diff(t)))
        return masks

    def superpixels(self, image: np.ndarray) -> np.ndarray:
        """(H, W) int32 superpixel ids of the finest level (for figures)."""
        p = self.params
        return slic(to_lab(check_image(image), p["blur_sigma"]), p["n_segments"], p["compactness"],
                    p["n_iter"])

    def _records(self, tree: Tree, label: np.ndarray) -> list[dict]:
        """One record per distinct admissible tree node alive at any of the cuts in ``levels``."""
        seen: set[int] = set()
        out = []
        box = node_boxes(tree, label)
        fill = bbox_fill(tree, box)
        for level, n_regions in enumerate(sorted(self.params["levels"], reverse=True)):
            for node in self._admissible(tree, tree.cut(n_regions), fill, label.size):
                if node in seen:
                    continue
                seen.add(node)
                if tree.stats[node, 0] >= self.params["min_area"]:
                    out.append(self._record(tree, label, box[node], node, level))
        return out

    def _admissible(self, tree: Tree, nodes: list[int], fill: np.ndarray, n_pixels: int) -> list[int]:
        """Replace each node that is mixed and not object-like by its children, recursively.

        Admissible: homogeneous (RMS Lab std <= ``stuff_sigma``: road, sky, a facade), or
        object-like (at most ``max_mixed_frac`` of the image and filling at least
        ``min_fill`` of its bounding box: compact, like a car or a person), or no coarser
        than the finest cut (the finest granularity is always kept, like SAM's sub-parts).
        """
        p = self.params
        finest = tree.n_leaves + max(0, tree.n_leaves - max(p["levels"]))  # nodes below: finest cut
        out, stack = [], list(nodes)
        while stack:
            k = stack.pop()
            homogeneous = _sigma(tree.stats[k]) <= p["stuff_sigma"]
            objectlike = tree.stats[k, 0] <= p["max_mixed_frac"] * n_pixels and fill[k] >= p["min_fill"]
            if k >= finest and not (homogeneous or objectlike):
                stack.extend(tree.children[k - tree.n_leaves])
            else:
                out.append(k)
        return sorted(out)

    def _record(self, tree: Tree, label: np.ndarray, box: np.ndarray, node: int, level: int) -> dict:
        """Mask record of one node; the mask is filled only inside its box (exact, and fast)."""
        lut = np.zeros(tree.n_leaves, dtype=bool)
        lut[tree.leaves_of(node)] = True
        y0, x0, y1, x1 = (int(v) for v in box)
        seg = np.zeros(label.shape, dtype=bool)
        seg[y0:y1, x0:x1] = lut[label[y0:y1, x0:x1]]
        sigma = _sigma(tree.stats[node])
        death = tree.death[node]
        stability = 1.0 if not np.isfinite(death) or death <= 0 else max(0.0, 1.0 - tree.birth[node] / death)
        return {"segmentation": seg, "area": int(round(tree.stats[node, 0])), "bbox": [x0, y0, x1 - x0, y1 - y0],
                "predicted_iou": float(np.exp(-sigma / self.params["tau"])), "stability_score": float(stability),
                "level": level, "node": int(node)}

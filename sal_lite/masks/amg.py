"""SAM's automatic mask generator, for LiteSAM (paper §3.2, Alg. 1 L6; Table A.1).

SAM (Kirillov et al., ICCV 2023, §7.1 and App. A "automatic mask generation") turns a
promptable segmenter into an "everything" segmenter. This module writes that algorithm
out for :class:`~sal_lite.masks.litesam.LiteSAM`, step by step, with SAM's parameter
names (``segment_anything/automatic_mask_generator.py``):

1. **Point grid** (``points_per_side``): an n × n grid of clicks at the centres of an
   n × n tiling of the image (:func:`build_point_grid`); Table A.1: n = 32, 1024 clicks.
2. **Encode** the image once; **decode** the clicks in batches of ``points_per_batch``,
   three masks (sub-part, part, whole) and three predicted IoUs per click.
3. **Filter by predicted IoU**: keep masks with ``predicted_iou > pred_iou_thresh``
   (Table A.1: 0.84).
4. **Stability score** (:func:`stability_score`): the IoU between the mask thresholded at
   ``mask_threshold + stability_score_offset`` and at ``mask_threshold −
   stability_score_offset`` (SAM: logits 0 ± 1); keep ``> stability_score_thresh``
   (Table A.1: 0.86). A stable mask does not change when the threshold moves.
5. **Binarise** at ``mask_threshold`` (0), drop empty masks, compute boxes
   (:func:`mask_to_box`, XYXY with inclusive max, SAM's ``batched_mask_to_box``).
6. **Box NMS** within the image (:func:`box_nms`, IoU > ``box_nms_thresh`` = 0.7 is
   suppressed, higher predicted IoU first): the grid clicks each object many times.
7. **Small regions** (``min_mask_region_area``, Table A.1: 100 px): per mask, fill holes
   and then remove islands smaller than that (:func:`remove_small_regions`, 8-connected
   components); a second box NMS prefers masks that did not change (SAM's
   ``postprocess_small_regions``).
8. **Records** in the project's format (:mod:`.records`): ``segmentation``, ``area``,
   ``bbox``, ``predicted_iou``, ``stability_score``, ``point_coords`` and ``level``
   (0 sub-part, 1 part, 2 whole).

**Decoders** (``decoder``): SAM decodes every click with its prompt decoder (``"click"``
here: LiteSAM's three masks per click). LiteSAM's click masks are weak (a single interior
click gives IoU > 0.5 for about one object in five), so the default decoder reads the
model's other output, its affinities (:mod:`.regions`): ``"regions"`` = per granularity,
seeded watershed + greedy merging with long-range evidence, the partitions nested (a part
never crosses its whole, as SAM's hierarchy); a click's mask is the region under it, each
region once, so the box NMS of step 6, which removes the grid's duplicates, has nothing to
remove and is skipped (also its second pass in step 7). ``"components"`` = connected
components of the neighbour links (the v3 decoder, kept for comparison). Measured on the
tuning streets 45 000–45 005 (never used for training or for `bench masks`), LiteSAM v4,
recall@0.5 of objects >= 2000 px after the paper's flattening: click 0.21 (single click,
`bench masks`), components 0.54, regions 0.87 (merge threshold 0.6: 0.83; whole level only: 0.87).

One deliberate difference, for speed on a CPU: steps 3–6 run on LiteSAM's stride-4
logits (SAM upsamples every mask to full resolution first); only the masks that survive
the box NMS are decoded again, upsampled (bilinear,
:func:`~sal_lite.masks.litesam.upsample_logits`) and binarised at full resolution; with the region
decoder every candidate is a region of one of three partitions, so each partition is upsampled once
(:func:`~sal_lite.masks.litesam.upsample_partition`: the same pixels as upsampling every region's
indicator, 0.58 × the generator's time on 4 tuning images). No crop layers (SAM's default ``crop_n_layers=0``).
"""
from __future__ import annotations

import time

import cv2
import numpy as np
import torch

from .litesam import LiteSAM, load_litesam, prepare_image, upsample_logits, upsample_partition
from .records import DEFAULT_PRESET, check_image, preset_params, make_record

#: AutomaticMaskGenerator parameters (SAM's names).
PRESETS: dict[str, dict] = {
    "paper": dict(
        points_per_side=32,            # Table A.1
        pred_iou_thresh=0.84,          # Table A.1
        stability_score_thresh=0.86,   # Table A.1
        min_mask_region_area=100,      # Table A.1
        stability_score_offset=1.0,    # SAM's default
        box_nms_thresh=0.7,            # SAM's default
        mask_threshold=0.0,            # SAM's default (logit 0 = probability 0.5)
        points_per_batch=128,          # SAM: 64; a CPU runs larger batches faster
        decoder="regions",             # LiteSAM's affinity decoder (measured better than "click", see below)
        seed_thresh=0.1,               # decoder "regions": watershed seeds where boundary prob < 0.1 (ours)
        seed_min_area=4,               # ... of at least 4 stride-4 pixels (ours)
        merge_thresh=0.7,              # ... merge adjacent regions while mean boundary prob < 0.7 (ours)
        merge_stability_offset=0.1,    # ... stability: partitions at merge_thresh ± 0.1 (ours)
        levels=(0, 1, 2),              # granularities decoded (0 sub-part, 1 part, 2 whole): all, as SAM
    ),
}
#: classroom: the same algorithm with LiteSAM's own score scale: its scores are not SAM's, and the paper's
#: 0.84 / 0.86 keep too few masks (on the real KITTI photo they cover 0.37 of the pixels, without them
#: 0.985; the measurement that set them off: docs/research_log.md), so both filters are off.
PRESETS["classroom"] = dict(PRESETS["paper"], pred_iou_thresh=0.0, stability_score_thresh=0.0)


def build_point_grid(n: int) -> np.ndarray:
    """(n², 2) float (x, y) in [0, 1]: centres of an n × n tiling, row by row (SAM's grid)."""
    if int(n) != n or n < 1:
        raise ValueError(f"points_per_side: expected a positive integer, got {n!r}")
    c = (np.arange(n) + 0.5) / n
    xx, yy = np.meshgrid(c, c)
    return np.stack([xx.ravel(), yy.ravel()], -1)


def stability_score(logits: torch.Tensor, mask_threshold: float, offset: float) -> torch.Tensor:
    """(..., h, w) logits -> (...) IoU of the masks at ``threshold ± offset``.

    The high-threshold mask lies inside the low-threshold one, so the IoU is the ratio of
    their areas; an empty low-threshold mask gives 0/0, returned as NaN like SAM does
    (it is filtered out either way).
    """
    hi = (logits > mask_threshold + offset).sum((-1, -2), dtype=torch.int32)
    lo = (logits > mask_threshold - offset).sum((-1, -2), dtype=torch.int32)
    return hi.float() / lo.float()


def mask_to_box(masks: torch.Tensor) -> torch.Tensor:
    """(..., h, w) bool -> (..., 4) XYXY boxes (inclusive max index); [0, 0, 0, 0] for empty masks."""
    if masks.numel() == 0:
        return torch.zeros(*masks.shape[:-2], 4)
    h, w = masks.shape[-2:]
    rows, cols = masks.any(-1), masks.any(-2)                                      # (..., h), (..., w)
    ar_h = torch.arange(h)
    ar_w = torch.arange(w)
    y1 = torch.where(rows, ar_h, -1).amax(-1)
    y0 = torch.where(rows, ar_h, h).amin(-1)
    x1 = torch.where(cols, ar_w, -1).amax(-1)
    x0 = torch.where(cols, ar_w, w).amin(-1)
    box = torch.stack([x0, y0, x1, y1], -1)
    empty = ~rows.any(-1)
    return torch.where(empty[..., None], torch.zeros_like(box), box)


def box_iou(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """(N, 4), (M, 4) XYXY -> (N, M) IoU, areas (x1 − x0)·(y1 − y0) as torchvision computes them."""
    area = lambda x: (x[:, 2] - x[:, 0]).clamp(min=0) * (x[:, 3] - x[:, 1]).clamp(min=0)
    lt = torch.maximum(a[:, None, :2], b[None, :, :2])
    rb = torch.minimum(a[:, None, 2:], b[None, :, 2:])
    inter = (rb - lt).clamp(min=0).prod(-1)
    return inter / (area(a)[:, None] + area(b)[None, :] - inter).clamp(min=1e-9)


def box_nms(boxes: torch.Tensor, scores: torch.Tensor, iou_thresh: float) -> torch.Tensor:
    """Indices kept by greedy NMS, by descending score (ties: input order): a box is dropped
    when its IoU with a kept box exceeds ``iou_thresh``."""
    order = torch.argsort(scores, descending=True, stable=True)
    iou = box_iou(boxes[order].float(), boxes[order].float())
    keep = torch.ones(len(order), dtype=torch.bool)
    for i in range(len(order)):
        if keep[i]:
            keep[i + 1:] &= iou[i, i + 1:] <= iou_thresh
    return order[keep]


def remove_small_regions(mask: np.ndarray, area_thresh: float, mode: str) -> tuple[np.ndarray, bool]:
    """Fill holes (``mode="holes"``) or remove islands (``"islands"``) under ``area_thresh`` px.

    (H, W) bool -> (mask, changed), SAM's ``remove_small_regions`` semantics: components
    are 8-connected; a hole is any connected component of the background with fewer than
    ``area_thresh`` pixels (filled); an island is a connected component of the mask with
    fewer (removed), except that when every island is small the largest one is kept.
    """
    if mode not in ("holes", "islands"):
        raise ValueError(f"mode: expected 'holes' or 'islands', got {mode!r}")
    work = (~mask if mode == "holes" else mask).astype(np.uint8)
    n, lab, stats, _ = cv2.connectedComponentsWithStats(work, connectivity=8)
    sizes = stats[1:, cv2.CC_STAT_AREA]
    small = np.flatnonzero(sizes < area_thresh) + 1
    if small.size == 0:
        return mask, False
    if mode == "holes":
        return mask | np.isin(lab, small), True
    keep = np.setdiff1d(np.arange(1, n), small)
    if keep.size == 0:
        keep = np.array([int(np.argmax(sizes)) + 1])
    return np.isin(lab, keep), True


def _clean_small(mask: np.ndarray, area: int, box: tuple | None = None) -> tuple[np.ndarray, bool]:
    """Holes then islands of one full-resolution mask, computed inside its box (+1 px ring);
    ``box`` = its tight (row slice, column slice) when known (else found here)."""
    if box is None:
        ys, xs = np.nonzero(mask.any(1))[0], np.nonzero(mask.any(0))[0]
        if ys.size == 0:
            return mask, False
        box = slice(ys[0], ys[-1] + 1), slice(xs[0], xs[-1] + 1)
    y0, y1 = max(box[0].start - 1, 0), min(box[0].stop + 1, mask.shape[0])
    x0, x1 = max(box[1].start - 1, 0), min(box[1].stop + 1, mask.shape[1])
    crop = np.zeros((y1 - y0 + 2, x1 - x0 + 2), bool)          # a background ring around the box
    crop[1:-1, 1:-1] = mask[y0:y1, x0:x1]
    crop, c1 = _fill_holes_inside(crop, area)
    crop, c2 = remove_small_regions(crop, area, "islands")
    if not (c1 or c2):
        return mask, False
    out = np.zeros_like(mask)
    out[y0:y1, x0:x1] = crop[1:-1, 1:-1]
    return out, True


def _fill_holes_inside(crop: np.ndarray, area: int) -> tuple[np.ndarray, bool]:
    """:func:`remove_small_regions` ``"holes"`` on a crop whose border ring is background: the
    ring's component continues outside the crop (it is the image's outer background), so it
    is never a hole, however small the crop."""
    n, lab, stats, _ = cv2.connectedComponentsWithStats((~crop).astype(np.uint8), connectivity=8)
    small = np.flatnonzero(stats[1:, cv2.CC_STAT_AREA] < area) + 1
    small = small[small != lab[0, 0]]
    if small.size == 0:
        return crop, False
    return crop | np.isin(lab, small), True


def _intersect(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(h, w) ids of the pieces of partition ``b`` cut by partition ``a`` (a ∩ b), ids >= 1."""
    _, inv = np.unique(a.astype(np.int64) * (int(b.max()) + 1) + b, return_inverse=True)
    return inv.reshape(a.shape) + 1


class LiteSamMaskGenerator:
    """``generate((H, W, 3) uint8 RGB) -> list of mask records`` with LiteSAM (module docstring).

    ``checkpoint``: LiteSAM weights (default: the shipped ``sal_lite/assets/litesam.pt``);
    ``model``: an already loaded :class:`LiteSAM` instead. ``preset``: ``"paper"`` (Table
    A.1 values) or ``"classroom"`` (the default, :data:`~sal_lite.masks.records.DEFAULT_PRESET`); ``overrides`` replace preset values. ``last_timing``
    holds the seconds per stage of the last call.
    """

    def __init__(self, checkpoint=None, preset: str = DEFAULT_PRESET, model: LiteSAM | None = None, **overrides):
        self.params = preset_params(PRESETS, preset, overrides, "LiteSamMaskGenerator")
        self.preset = preset
        self.model, self.meta = (model.eval(), {}) if model is not None else load_litesam(checkpoint)
        self.last_timing: dict[str, float] = {}

    @torch.no_grad()
    def generate(self, image: np.ndarray) -> list[dict]:
        """Mask records of one image, in descending predicted IoU (see the module docstring)."""
        p, t = self.params, [time.perf_counter()]
        image = check_image(image)
        H, W = image.shape[:2]
        x, _ = prepare_image(image, self.model.cfg.input_scale)
        state = self.model.encode(x)
        t.append(time.perf_counter())
        pts = torch.from_numpy(build_point_grid(p["points_per_side"]) * np.array([W, H])).float()
        if p["decoder"] == "regions":
            cand = self._candidates_regions(state, pts, (H, W))
        elif p["decoder"] == "components":
            cand = self._candidates_components(state, pts, (H, W))
        elif p["decoder"] == "click":
            cand = self._candidates(state, pts, (H, W))
        else:
            raise ValueError(f"decoder: expected 'regions', 'components' or 'click', got {p['decoder']!r}")
        t.append(time.perf_counter())
        distinct = p["decoder"] == "regions"    # one candidate per region: no duplicate clicks to remove
        if not distinct:
            keep = box_nms(cand["box"], cand["iou"], p["box_nms_thresh"])
            cand = {k: v[keep] for k, v in cand.items()}
        if "logits" not in cand:
            cand["logits"] = self._decode_again(state, cand, (H, W)) if len(cand["iou"]) else torch.zeros(0)
        records = self._full_resolution(cand, state["stride"], (H, W), nms=not distinct)
        t.append(time.perf_counter())
        self.last_timing = dict(zip(("encode", "decode+filter", "nms+upsample+small"), np.diff(t)))
        return records

    def _candidates(self, state: dict, pts: torch.Tensor, size: tuple[int, int]) -> dict:
        """Steps 2-5 over batches of clicks: scores, full-res boxes, clicks and levels of the
        masks that pass the filters (their logits are not kept: survivors are decoded again)."""
        p = self.params
        out = {k: [] for k in ("iou", "stab", "box", "point", "level")}
        H, W = size
        stride = state["stride"]
        h, w = int(np.ceil(H / stride)), int(np.ceil(W / stride))
        for b in range(0, len(pts), p["points_per_batch"]):
            q = pts[b:b + p["points_per_batch"]]
            z, iou = self.model.decode(state, q[None], size)
            z, iou = z[0, :, :, :h, :w].flatten(0, 1), iou[0].flatten()              # (P·3, h, w), (P·3,)
            stab = stability_score(z, p["mask_threshold"], p["stability_score_offset"])
            ok = (iou > p["pred_iou_thresh"]) & (stab > p["stability_score_thresh"])  # NaN (empty) fails
            idx = torch.nonzero(ok).flatten()
            m = z[idx] > p["mask_threshold"]
            nonempty = m.flatten(1).any(1)
            idx, m = idx[nonempty], m[nonempty]
            box = mask_to_box(m).float()
            box = torch.stack([box[:, 0] * stride, box[:, 1] * stride, (box[:, 2] + 1) * stride - 1,
                               (box[:, 3] + 1) * stride - 1], -1)                   # full-res XYXY
            out["iou"].append(iou[idx])
            out["stab"].append(stab[idx])
            out["box"].append(box)
            out["point"].append(q[idx // 3])
            out["level"].append(idx % 3)
        return {k: torch.cat(v) if v else torch.zeros(0) for k, v in out.items()}

    def _candidates_components(self, state: dict, pts: torch.Tensor, size: tuple[int, int]) -> dict:
        """Steps 2-5 with the affinity decoder: a click's mask at granularity l is the connected
        component under it of the links with affinity logit > ``mask_threshold``; stability =
        |component at threshold + offset| / |component at threshold − offset| (nested, as SAM's);
        predicted IoU = mean confidence 1 − σ(a) of the links on the component's boundary
        (a heuristic score: this decoder has no IoU head)."""
        p = self.params
        H, W = size
        stride = state["stride"]
        h, w = int(np.ceil(H / stride)), int(np.ceil(W / stride))
        t, o = p["mask_threshold"], p["stability_score_offset"]
        comp = self.model.components(state, t)[:, :h, :w]
        lo = self.model.components(state, t - o)[:, :h, :w]
        hi = self.model.components(state, t + o)[:, :h, :w]
        conf = torch.sigmoid(-state["aff"][0, :, :, :h, :w]).numpy()                   # (3, 2, h, w)
        r = np.clip((pts[:, 1].numpy() / stride).astype(int), 0, h - 1)
        c = np.clip((pts[:, 0].numpy() / stride).astype(int), 0, w - 1)
        out = {k: [] for k in ("iou", "stab", "point", "level", "logits")}
        for l in range(3):
            ids = comp[l][r, c]
            _, first = np.unique(ids, return_index=True)
            for k in np.sort(first):                                                   # first click per component
                m = comp[l] == ids[k]
                stab = float((hi[l] == hi[l][r[k], c[k]]).sum() / (lo[l] == lo[l][r[k], c[k]]).sum())
                self._add_region(out, m, stab, conf[l, 0, :, :-1], conf[l, 1, :-1, :], pts[k], l)
        return self._stack_candidates(out, stride)

    def _add_region(self, out: dict, m: np.ndarray, stab: float, right: np.ndarray, down: np.ndarray,
                    point: torch.Tensor, level: int) -> bool:
        """Score a stride-4 region ``m`` by the mean boundary probability of the neighbour links
        on its border (``right`` / ``down``: σ(−a) of the right and lower links), apply the two
        filters (steps 3-4) and append it to the candidate lists ``out``; True if it passed."""
        p = self.params
        edge_r, edge_d = m[:, :-1] != m[:, 1:], m[:-1, :] != m[1:, :]
        vals = np.r_[right[edge_r], down[edge_d]]
        score = float(vals.mean()) if vals.size else 1.0
        if score <= p["pred_iou_thresh"] or stab <= p["stability_score_thresh"]:
            return False
        out["iou"].append(score)
        out["stab"].append(stab)
        out["point"].append(point)
        out["level"].append(level)
        out["logits"].append(torch.from_numpy(m).float() * 8 - 4)                        # indicator as logits
        return True

    @staticmethod
    def _stack_candidates(out: dict, stride: float) -> dict:
        """Lists of per-candidate values -> tensors, with full-res XYXY boxes of the stride-4 masks."""
        if not out["iou"]:
            return {k: torch.zeros(0) for k in ("iou", "stab", "box", "point", "level", "logits")}
        res = {"iou": torch.tensor(out["iou"]), "stab": torch.tensor(out["stab"]), "level": torch.tensor(out["level"]),
               "point": torch.stack(out["point"]), "logits": torch.stack(out["logits"])}
        box = mask_to_box(res["logits"] > 0).float()
        res["box"] = torch.stack([box[:, 0] * stride, box[:, 1] * stride, (box[:, 2] + 1) * stride - 1,
                                  (box[:, 3] + 1) * stride - 1], -1)
        return res

    def _candidates_regions(self, state: dict, pts: torch.Tensor, size: tuple[int, int]) -> dict:
        """Steps 2-5 with the region decoder (:mod:`.regions`): per granularity, seeded watershed
        of the boundary map and greedy merging up to ``merge_thresh``; a click's mask is the
        region under it. Stability = |largest piece of the region at ``merge_thresh −
        merge_stability_offset``| / |its region at ``merge_thresh + offset``| (nested partitions,
        so an IoU as SAM's); predicted IoU = mean confidence 1 − σ(a) of the neighbour links on
        the region's boundary (a heuristic score: this decoder has no IoU head)."""
        from .regions import boundary_probabilities, merge_regions, replay, seeded_watershed
        p = self.params
        H, W = size
        stride = state["stride"]
        h, w = int(np.ceil(H / stride)), int(np.ceil(W / stride))
        r = np.clip((pts[:, 1].numpy() / stride).astype(int), 0, h - 1)
        c = np.clip((pts[:, 0].numpy() / stride).astype(int), 0, w - 1)
        mt, dt = p["merge_thresh"], p["merge_stability_offset"]
        out = {k: [] for k in ("iou", "stab", "point", "level", "logits", "region")}
        partitions = {}
        coarser = None
        for l in sorted(p["levels"], reverse=True):                                  # whole first
            probs = boundary_probabilities(state["aff"][0, l, :, :h, :w].numpy(), state["offsets"])
            right, down = probs[0][1], probs[0][2]
            lab = seeded_watershed(right, down, p["seed_thresh"], p["seed_min_area"])
            seq = merge_regions(lab, probs, mt + dt)
            part, lo, hi = replay(lab, seq, mt), replay(lab, seq, mt - dt), replay(lab, seq, mt + dt)
            if coarser is not None:      # nest: a part never crosses its whole (SAM's hierarchy is nested)
                part, lo, hi = (_intersect(coarser, x) for x in (part, lo, hi))
            coarser = partitions[l] = part
            ids = part[r, c]
            _, first = np.unique(ids, return_index=True)
            for k in np.sort(first):                                                   # first click per region
                m = part == ids[k]
                if m.sum() < p["seed_min_area"]:          # a sliver where two partitions disagree
                    continue
                stab = float(np.bincount(lo[m]).max() / (hi == hi[r[k], c[k]]).sum())
                if self._add_region(out, m, stab, right, down, pts[k], l):
                    out["region"].append(int(ids[k]))
        cand = self._stack_candidates({k: v for k, v in out.items() if k != "region"}, stride)
        cand["region"], cand["partitions"] = np.array(out["region"], np.int64), partitions
        return cand

    def _decode_again(self, state: dict, cand: dict, size: tuple[int, int]) -> torch.Tensor:
        """(K, h, w) low-res logits of the kept candidates (their click, their level)."""
        z, _ = self.model.decode(state, cand["point"][None], size)
        return z[0, torch.arange(len(cand["level"])), cand["level"].long()]

    def _binarised(self, cand: dict, stride: float, size: tuple[int, int]):
        """(mask, box) per candidate, in order: the full-resolution bool mask (stride-4 logits
        upsampled, bilinear, and thresholded at ``mask_threshold``) and its tight box (row slice,
        column slice; None when not known, or the mask is empty). Region candidates are indicator
        maps of a partition, so each level's partition is upsampled once
        (:func:`upsample_partition`, the same pixels as upsampling every indicator) instead of
        every mask, and its regions' boxes come from one ``ndimage.find_objects``."""
        from scipy import ndimage
        if "partitions" in cand and float(stride).is_integer() and self.params["mask_threshold"] == 0.0:
            full, boxes = {}, {}
            for lvl, rid in zip(cand["level"].tolist(), cand["region"].tolist()):
                if lvl not in full:
                    full[lvl] = upsample_partition(cand["partitions"][lvl], stride, size)
                    boxes[lvl] = ndimage.find_objects(full[lvl])
                box = boxes[lvl][rid - 1] if rid - 1 < len(boxes[lvl]) else None
                yield full[lvl] == rid, box
            return
        for i in range(0, len(cand["iou"]), 32):
            for m in (upsample_logits(cand["logits"][i:i + 32], stride, size) > self.params["mask_threshold"]).numpy():
                yield m, None

    def _full_resolution(self, cand: dict, stride: float, size: tuple[int, int], nms: bool = True) -> list[dict]:
        """Steps 7-8: upsample, binarise, small-region clean-up, second NMS (unless ``nms`` is
        False), records."""
        p = self.params
        masks, changed = [], []
        for m, box in self._binarised(cand, stride, size):
            if p["min_mask_region_area"] > 0:
                m, c = _clean_small(m, p["min_mask_region_area"], box)
            else:
                c = False
            masks.append(m)
            changed.append(c)
        if not masks:
            return []
        if nms and any(changed):   # SAM: prefer unchanged masks, NMS on the recomputed boxes
            boxes = mask_to_box(torch.from_numpy(np.stack(masks))).float()
            keep = box_nms(boxes, torch.tensor([0.0 if c else 1.0 for c in changed]), p["box_nms_thresh"])
            order = sorted(keep.tolist(), key=lambda k: -float(cand["iou"][k]))
        else:
            order = list(range(len(masks)))
        out = []
        for k in order:
            if masks[k].any():
                out.append(make_record(masks[k], float(cand["iou"][k]), float(cand["stab"][k]),
                                       point_coords=[[float(v) for v in cand["point"][k]]],
                                       level=int(cand["level"][k])))
        return out

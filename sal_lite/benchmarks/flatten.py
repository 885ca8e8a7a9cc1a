"""Mask flattening speed: all-pairs sparse IoU NMS vs a per-pair loop (paper Alg. 1 L7).

``python -m sal_lite bench flatten [--masks 200] [--width 1242] [--height 375]``
draws random elliptical masks (log-uniform sizes, so many nest and overlap like SAM's
hierarchy), runs :func:`sal_lite.masks.flatten.nms_indices` (vectorised) and
:func:`~sal_lite.masks.flatten.nms_indices_loop` (one dense IoU per pair), asserts they
keep the same masks, and prints both times (fastest of ``--repeat`` runs) and their
ratio (same process, same input).
"""
from __future__ import annotations

import argparse
import time

import cv2
import numpy as np

from ..masks.flatten import flatten_masks, max_overlap, nms_indices, nms_indices_loop
from ..masks.records import make_record
from ..utils import positive_int, probability, seed_int
from . import add_json_argument, report, text_output


def random_masks(n: int, width: int, height: int, seed: int = 0) -> list[dict]:
    """``n`` random filled-ellipse mask records on a (height, width) grid (deterministic)."""
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        area = np.exp(rng.uniform(np.log(150), np.log(width * height / 6)))  # px
        ratio = rng.uniform(0.3, 3.0)
        a, b = np.sqrt(area / np.pi * ratio), np.sqrt(area / np.pi / ratio)
        seg = np.zeros((height, width), np.uint8)
        cv2.ellipse(seg, (int(rng.integers(width)), int(rng.integers(height))),
                    (max(1, int(a)), max(1, int(b))), float(rng.uniform(0, 180)), 0, 360, 1, -1)
        if seg.sum() >= 100:
            out.append(make_record(seg.astype(bool), rng.uniform(0.5, 1.0), rng.uniform(0.5, 1.0)))
    return out


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--masks", type=positive_int, default=200, help="number of masks")
    parser.add_argument("--width", type=positive_int, default=1242, help="image width (px)")
    parser.add_argument("--height", type=positive_int, default=375, help="image height (px)")
    parser.add_argument("--seed", type=seed_int, default=0, help="random seed of the masks")
    parser.add_argument("--iou", type=probability, default=0.01, help="NMS IoU threshold (Table A.1)")
    parser.add_argument("--repeat", type=positive_int, default=3, help="runs of each; the fastest is reported")
    add_json_argument(parser)


def _time(repeat: int, fn, *args) -> tuple[float, object]:
    """Fastest of ``repeat`` runs (s) and the output (the machine is shared and noisy)."""
    best = np.inf
    for _ in range(max(1, repeat)):
        t0 = time.perf_counter()
        out = fn(*args)
        best = min(best, time.perf_counter() - t0)
    return best, out


def run(args: argparse.Namespace) -> int:
    masks = random_masks(args.masks, args.width, args.height, args.seed)
    with text_output(args.json):
        ours, base = _measure(args, masks)
    report("flatten", ours, base, base["loop_nms_area_s"] / ours["nms_area_s"], args.json,
           {"masks": len(masks), "width": args.width, "height": args.height, "iou": args.iou})
    return 0


def _measure(args, masks) -> tuple[dict, dict]:
    """Vectorised NMS and flatten_masks (ours) and the per-pair loop (baseline), per sort order."""
    ours, base = {}, {}
    print(f"{len(masks)} random masks at {args.width}x{args.height}, IoU threshold {args.iou}")
    for sort_by in ("area", "score"):
        t_vec, keep_vec = _time(args.repeat, nms_indices, masks, sort_by, args.iou)
        t_loop, keep_loop = _time(args.repeat, nms_indices_loop, masks, sort_by, args.iou)
        assert keep_vec == keep_loop, f"sort_by={sort_by}: vectorised and loop NMS disagree"
        t_flat, flat = _time(args.repeat, flatten_masks, masks, sort_by, args.iou)
        assert max_overlap(flat) <= 1, "flattened masks overlap"
        print(f"sort_by={sort_by:5s}: kept {len(keep_vec):3d} | vectorised NMS {t_vec * 1e3:7.1f} ms"
              f" | per-pair loop {t_loop * 1e3:8.1f} ms | ratio {t_loop / t_vec:6.1f}x"
              f" | full flatten_masks {t_flat * 1e3:7.1f} ms -> {len(flat)} disjoint masks")
        ours |= {f"nms_{sort_by}_s": t_vec, f"flatten_{sort_by}_s": t_flat}
        base[f"loop_nms_{sort_by}_s"] = t_loop
    return ours, base

"""Panoptic evaluator speed: time per scan of PanopticEvaluator vs a brute-force double loop.

Benchmark for sal_lite.evaluate (paper §4.1, docs/design.md §4). Synthetic scans with the
sizes of a SemanticKITTI scan (default 120k points, ~100 GT and ~200 predicted
segments) are scored by :class:`sal_lite.evaluate.PanopticEvaluator` and by a
brute-force reference in this module (per class, a double loop over predicted x GT
segments with boolean point masks), in the same process. Prints the time per scan of
each, their ratio, and the largest difference between their per-class metrics.
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from ..data.labels import STUFF_IDS, THING_IDS
from ..evaluate import PanopticEvaluator
from . import add_json_argument, report, text_output


def synthetic_scan(rng: np.random.Generator, n_points: int, n_gt: int, n_pred: int):
    """One scan as (pred_sem, pred_inst, gt_sem, gt_inst), (N,) int64 learning ids.

    GT: each stuff class one segment (instance 0), the rest thing segments with sparse
    ids, Dirichlet sizes, 5 % unlabelled points. Prediction: each GT segment split into
    about ``n_pred / n_gt`` pieces (one holds >= 75 %), 10 % of points moved to a random piece, 10 % of pieces mislabelled.
    """
    n_thing = max(n_gt - len(STUFF_IDS), 1)
    seg_cls = np.r_[list(STUFF_IDS), rng.choice(THING_IDS, n_thing)]
    seg_inst = np.r_[np.zeros(len(STUFF_IDS), int), rng.choice(np.arange(1, 1 << 16), n_thing, replace=False)]
    size = rng.dirichlet(np.full(len(seg_cls), 0.7))
    gseg = rng.choice(len(seg_cls), n_points, p=size)
    gt_sem, gt_inst = seg_cls[gseg], seg_inst[gseg]
    gt_sem[rng.random(n_points) < 0.05] = 0
    k = max(1, round(n_pred / len(seg_cls)))                   # pieces per GT segment
    sub = np.where(rng.random(n_points) < 0.75, 0, rng.integers(0, k, n_points))  # a 75 % core
    _, pseg = np.unique(gseg * k + sub, return_inverse=True)
    noisy = rng.random(n_points) < 0.1
    pseg[noisy] = rng.integers(0, pseg.max() + 1, noisy.sum())
    n_p = pseg.max() + 1
    p_cls = np.zeros(n_p, int)
    p_cls[pseg] = seg_cls[gseg]
    wrong = rng.random(n_p) < 0.1
    p_cls[wrong] = rng.integers(1, 20, wrong.sum())
    p_inst = rng.choice(np.arange(1, 1 << 16), n_p, replace=False)
    return p_cls[pseg], p_inst[pseg], gt_sem, gt_inst


def brute_force_counts(scan, n_classes=20, ignore=(0,), min_points=50) -> np.ndarray:
    """(4, C) TP, FP, FN, sum IoU per class by a double loop over segments."""
    ps, pi, gs, gi = (a[~np.isin(scan[2], ignore)] for a in scan)
    out = np.zeros((4, n_classes))
    for c in range(n_classes):
        if c in ignore:
            continue
        preds = [(ps == c) & (pi == i) for i in np.unique(pi[ps == c])]
        gts = [(gs == c) & (gi == i) for i in np.unique(gi[gs == c])]
        hit_p, hit_g = np.zeros(len(preds), bool), np.zeros(len(gts), bool)
        for a, pm in enumerate(preds):
            for b, gm in enumerate(gts):
                iou = (pm & gm).sum() / (pm | gm).sum()
                if iou > 0.5:
                    out[0, c] += 1
                    out[3, c] += iou
                    hit_p[a] = hit_g[b] = True
        out[1, c] = sum(m.sum() >= min_points for m, h in zip(preds, hit_p) if not h)
        out[2, c] = sum(m.sum() >= min_points for m, h in zip(gts, hit_g) if not h)
    return out


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--points", type=int, default=120_000, help="points per scan")
    parser.add_argument("--gt-segments", type=int, default=100, help="GT segments per scan")
    parser.add_argument("--pred-segments", type=int, default=200, help="predicted segments per scan")
    parser.add_argument("--scans", type=int, default=3, help="scans timed")
    parser.add_argument("--seed", type=int, default=0)
    add_json_argument(parser)


def run(args: argparse.Namespace) -> int:
    rng = np.random.default_rng(args.seed)
    scans = [synthetic_scan(rng, args.points, args.gt_segments, args.pred_segments)
             for _ in range(args.scans)]
    fast, slow, diff = [], [], 0.0
    for scan in scans:
        ev = PanopticEvaluator()
        t0 = time.perf_counter()
        ev.add(*scan)
        fast.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        ref = brute_force_counts(scan)
        slow.append(time.perf_counter() - t0)
        got = np.stack([ev.tp, ev.fp, ev.fn, ev.iou_sum]).astype(np.float64)
        diff = max(diff, float(np.abs(got - ref).max()))
    n_p = len(np.unique(np.c_[scans[0][0], scans[0][1]], axis=0))
    n_g = len(np.unique(np.c_[scans[0][2], scans[0][3]][scans[0][2] > 0], axis=0))
    with text_output(args.json):
        print(f"{args.scans} scans x {args.points} points, ~{n_g} GT and ~{n_p} predicted segments (scan 0)")
        print(f"PanopticEvaluator.add : {1e3 * np.mean(fast):8.1f} ms / scan")
        print(f"brute-force reference : {1e3 * np.mean(slow):8.1f} ms / scan")
        print(f"speed-up              : {np.mean(slow) / np.mean(fast):8.1f} x   "
              f"(max |difference| of TP/FP/FN/sum-IoU: {diff:.2e})")
    report("evaluate", {"evaluator_s_per_scan": float(np.mean(fast))}, {"brute_force_s_per_scan": float(np.mean(slow))},
           np.mean(slow) / np.mean(fast), args.json,
           {"scans": args.scans, "points": args.points, "gt_segments": n_g, "pred_segments": n_p, "max_diff": diff})
    return 0 if diff < 1e-9 else 1

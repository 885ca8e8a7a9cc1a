"""Per-stage seconds of the pseudo-label engine on one sample scan, beside paper App. B (Table B.6).

``python -m sal_lite bench engine [--data DIR] [--scan 0] [--preset classroom] [--repeat 1]``

Prints the median seconds per stage over ``--repeat`` runs of
:func:`sal_lite.lidar.engine.pseudo_label_scan` (masks, tokens, unprojection, ground,
DBSCAN, refine, fusion) next to the paper's per-scan timing table (App. B, Table B.6,
"Per-scan pseudo-labeling timing analysis", NVIDIA A100, real SAM ViT-H + MaskCLIP),
then the ratio of the sparse-matrix IoU matching used by ``replace`` against a
per-pair loop baseline, on the same scan's masks and pool, in this process.
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from ..utils import nonneg_int, positive_int
from . import add_json_argument, report, text_output

# App. B, Table B.6: Scan, SAM, CLIP, Unprojection, DBSCAN (seconds per scan, A100)
PAPER_A6 = {"SemanticKITTI (1 cam)": (31.9, 6.7, 1.8, 0.9, 22.2),
            "Panoptic nuScenes (6 cams)": (129.2, 56.4, 14.8, 14.34, 41.1)}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", default=None, help="a sequence folder (default: data_samples/kitti/sequences/00)")
    p.add_argument("--scan", type=nonneg_int, default=0, help="scan index in the sequence")
    p.add_argument("--preset", default="classroom", choices=["classroom", "paper"])
    p.add_argument("--repeat", type=positive_int, default=1, help="runs (median reported)")
    add_json_argument(p)
    p.add_argument("--no-baseline", action="store_true", help="skip the IoU-loop baseline")


def loop_best_match(masks: list, pool: list) -> tuple[np.ndarray, np.ndarray]:
    """Baseline: best-IoU cluster of every mask by a per-pair Python loop."""
    best, iou = np.full(len(masks), -1), np.zeros(len(masks))
    pool_sets = [set(c.tolist()) for c in pool]
    for i, m in enumerate(masks):
        ms = set(m.tolist())
        for j, c in enumerate(pool_sets):
            inter = len(ms & c)
            v = inter / (len(ms) + len(c) - inter) if inter else 0.0
            if v > iou[i]:
                best[i], iou[i] = j, v
    return best, iou


def print_table(t: dict[str, float], n_cams: int) -> None:
    ours = {"masks (SAM)": t["masks"], "tokens (CLIP)": t["tokens"], "unprojection": t["unprojection"],
            "ground": t["ground"], "DBSCAN": t["dbscan"], "refine": t["refine"], "fusion": t["fusion"]}
    key = "SemanticKITTI (1 cam)" if n_cams == 1 else "Panoptic nuScenes (6 cams)"
    scan, sam, clip, unp, dbs = PAPER_A6[key]
    paper = {"masks (SAM)": sam, "tokens (CLIP)": clip, "unprojection": unp, "ground": None,
             "DBSCAN": dbs, "refine": None, "fusion": "(in unproj.)"}
    print(f"{'stage':<16}{'ours (s)':>10}{'share':>8}   {'paper ' + key + ' (s)':>34}{'share':>8}")
    for k, v in ours.items():
        p = paper[k]
        if isinstance(p, float):
            ps = f"{p:>34.2f}{100 * p / scan:>7.0f}%"
        else:
            ps = f"{p or '(in DBSCAN)':>34}{'':>8}"
        print(f"{k:<16}{v:>10.3f}{100 * v / max(t['total'], 1e-9):>7.0f}%   {ps}")
    print(f"{'total':<16}{t['total']:>10.3f}{'100%':>8}   {scan:>34.2f}{'100%':>8}")
    print("paper: NVIDIA A100, SAM ViT-H + MaskCLIP ViT-L/14; its DBSCAN column is the whole "
          "refinement (ground removal + clustering + replace).")


def run(args: argparse.Namespace) -> int:
    from ..data.kitti import load_sequence
    from ..data.samples import kitti_sequence
    from ..lidar.engine import build_stages, get_config
    config = get_config(args.preset)
    args.data = args.data or str(kitti_sequence())
    frame = load_sequence(args.data).frame(args.scan, labels=False)
    stages = build_stages(config)
    with text_output(args.json):
        t, s, match = _measure(args, frame, stages, config)
    ours = {"scan_s": t["total"]} | ({"sparse_match_s": match["sparse_s"]} if match else {})
    base = {"loop_match_s": match["loop_s"]} if match else {}
    report("engine", ours, base, match["loop_s"] / max(match["sparse_s"], 1e-9) if match else None, args.json,
           {"stage_seconds": t, "n_instances": s["n_instances"], "coverage": s["coverage"],
            "pool_size": s["pool_size"], "match": match, "paper_a6": PAPER_A6})
    return 0


def _measure(args, frame, stages, config) -> tuple[dict, dict, dict | None]:
    """(median stage timings, stats of the first run, IoU-matching baseline or None)."""
    import torch
    from ..lidar.engine import build_pool, camera_masks, pseudo_label_scan
    from ..lidar.refine import best_match, unique_clusters
    print(f"scan {args.data} #{args.scan}: {len(frame.points)} points, {len(frame.cameras)} camera(s); "
          f"preset {args.preset}: masks {config.mask_backend}, tokens {config.token_backend}, "
          f"ground {config.ground}, {len(config.radii)} radii; torch threads {torch.get_num_threads()}")
    runs = [pseudo_label_scan(frame, stages, config) for _ in range(max(args.repeat, 1))]
    t = {k: float(np.median([r.stats["timings"][k] for r in runs])) for k in runs[0].stats["timings"]}
    print_table(t, len(frame.cameras))
    s = runs[0].stats
    print(f"instances {s['n_instances']}, coverage {100 * s['coverage']:.1f} % of all points, "
          f"pool {s['pool_size']} clusters, replaced {s['replaced']}; per camera raw -> flat -> lidar: "
          + ", ".join(f"{c['masks_raw']}->{c['masks_flat']}->{c['masks_lidar']}" for c in s["cameras"]))
    if args.no_baseline:
        return t, s, None
    return t, s, baseline(frame, stages, config, build_pool, camera_masks, best_match, unique_clusters)


def baseline(frame, stages, config, build_pool, camera_masks, best_match, unique_clusters) -> dict:
    """Sparse-product IoU matching vs a per-pair loop on this scan's masks and pool."""
    pool = unique_clusters(build_pool(frame.xyz, stages, config, {}))
    stats = {"cameras": [], "warnings": []}
    masks = camera_masks(frame, frame.cameras[0], stages, config, {}, stats)[0]
    t0 = time.perf_counter()
    fast = best_match(masks, pool, len(frame.points))
    t1 = time.perf_counter()
    slow = loop_best_match(masks, pool)
    t2 = time.perf_counter()
    same = bool(np.array_equal(fast[0][fast[1] > 0], slow[0][slow[1] > 0])
                and np.allclose(fast[1], slow[1]))
    print(f"IoU matching, {len(masks)} masks x {len(pool)} clusters: sparse {t1 - t0:.4f} s, "
          f"per-pair loop {t2 - t1:.4f} s, ratio {(t2 - t1) / max(t1 - t0, 1e-9):.1f}x; same result: {same}")
    return {"sparse_s": t1 - t0, "loop_s": t2 - t1, "masks": len(masks), "clusters": len(pool), "same": same}

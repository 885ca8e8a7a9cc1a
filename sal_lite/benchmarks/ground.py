"""Ground removal on one scan: Patchwork++ vs the RANSAC plane (paper App. A.1).

Times both methods (presets ``paper`` and ``classroom`` of :mod:`sal_lite.lidar.ground`, median of
``--repeats``), reports the ground fraction, the median ground height, the agreement of the two
masks, whether two calls give identical masks, and — when ``--label`` gives a SemanticKITTI
``.label`` file for the scan — precision / recall against the GT ground classes.
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from ..data.kitti import read_bin, read_label
from ..data.labels import decode_labels, to_learning
from ..lidar.ground import PRESETS, ground_precision_recall, remove_ground
from ..utils import positive_int
from . import add_json_argument, report, text_output


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scan", type=Path, default=None,
                        help="(N, 4) float32 .bin scan (default: ../shared/real/kitti_raw_scans/000000.bin)")
    parser.add_argument("--label", type=Path, default=None, help="its .label file (optional)")
    parser.add_argument("--repeats", type=positive_int, default=3, help="timed repeats (median reported)")
    add_json_argument(parser)


def _method_stats(points: np.ndarray, preset: str, repeats: int, sem) -> tuple[np.ndarray, dict]:
    cfg = PRESETS[preset]
    times, masks = [], []
    for _ in range(max(2, repeats)):
        t0 = time.perf_counter()
        masks.append(remove_ground(points, cfg.method, **cfg.params))
        times.append(time.perf_counter() - t0)
    mask = masks[0]
    stats = {"method": cfg.method, "params": cfg.params, "seconds": round(float(np.median(times)), 4),
             "fraction": round(float(mask.mean()), 4),
             "median_z_m": round(float(np.median(points[mask, 2])), 3) if mask.any() else None,
             "deterministic": all(np.array_equal(mask, m) for m in masks[1:])}
    if sem is not None:
        stats.update({k: round(v, 4) if isinstance(v, float) else v
                      for k, v in ground_precision_recall(mask, sem).items()})
    return mask, stats


def run(args: argparse.Namespace) -> int:
    if args.repeats < 1:
        raise ValueError(f"--repeats: expected >= 1, got {args.repeats}")
    from ..data.samples import real_kitti_scan
    args.scan = args.scan or real_kitti_scan()
    points = read_bin(args.scan)
    sem = None
    if args.label is not None:
        sem = to_learning(decode_labels(read_label(args.label, len(points)))[0], str(args.label))
    res = {"scan": str(args.scan), "n_points": len(points)}
    masks = {}
    for preset in ("paper", "classroom"):
        masks[preset], res[preset] = _method_stats(points, preset, args.repeats, sem)
    res["agreement"] = round(float((masks["paper"] == masks["classroom"]).mean()), 4)
    with text_output(args.json):
        print(f"{args.scan}: {len(points)} points")
        for preset in ("paper", "classroom"):
            s = res[preset]
            pr = f", precision {s['precision']:.3f}, recall {s['recall']:.3f}" if sem is not None else ""
            print(f"  {preset:9s} {s['method']:11s}: ground {s['fraction']:.1%}, median z "
                  f"{s['median_z_m']} m, {s['seconds'] * 1e3:.0f} ms, deterministic {s['deterministic']}{pr}")
        print(f"  masks agree on {res['agreement']:.1%} of the points")
    ours, base = res["classroom"]["seconds"], res["paper"]["seconds"]     # plane vs the paper's Patchwork++
    report("ground", {"plane_s": ours}, {"patchworkpp_s": base}, base / max(ours, 1e-9), args.json, res)
    return 0

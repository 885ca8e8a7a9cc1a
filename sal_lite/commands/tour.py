"""``python -m sal_lite tour``: the data-tour figures of one scan (notebook 00).

Wraps :func:`sal_lite.data.tour.scan_summary` and :func:`sal_lite.viz.tour.make_tour`.
"""
from __future__ import annotations

import argparse


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", default="data_samples/kitti/sequences/00", help="a SemanticKITTI-layout sequence folder")
    p.add_argument("--scan", default="0", help="scan index (0, 1, ...) or id ('000003')")
    p.add_argument("--out", default="out/tour", help="folder for the PNGs")
    p.add_argument("--overwrite", action="store_true", help="write into an --out that holds files tour did not write")
    p.add_argument("--point-columns", type=int, default=None,
                   help="float32 columns per point in velodyne/*.bin (default: the folder's layout.json, else 4)")


def run(args: argparse.Namespace) -> int:
    from ..data.kitti import load_sequence
    from ..data.tour import scan_summary
    from ..utils import claim_out_dir
    from ..viz.tour import make_tour
    scan = int(args.scan) if args.scan.isdigit() and len(args.scan) < 6 else args.scan
    s = scan_summary(load_sequence(args.data, args.point_columns).frame(scan))
    print(f"scan {scan}: {s['points']} points, {s['frustum_fraction']:.1%} in a camera frustum, "
          + (f"{s['instances']} instances" if s["labelled"] else "no labels"))
    claim_out_dir(args.out, "tour", args.overwrite, own=("*.png",))
    for p in make_tour(args.data, scan, args.out, args.point_columns):
        print(f"wrote {p}")
    return 0

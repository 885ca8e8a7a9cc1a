"""``python -m sal_lite demo``: SAL end to end on the shipped samples (paper §3, §4.3, Fig. 1).

Wraps :func:`sal_lite.experiments.demo.run_demo` (what it does, and its measured time, is
described there).

    python -m sal_lite demo                       # 4 val scans -> out/demo/report.md
    python -m sal_lite demo --scans 1 --query "trash bin" --query "bench"
"""
from __future__ import annotations

import argparse
from pathlib import Path

from ..data.samples import ENV, VAL_SCANS
from ..experiments.demo import QUERIES


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", type=Path, default=None,
                   help="sequence folder (SemanticKITTI layout, with GT; default: data_samples/kitti/sequences/00, "
                        f"found as sal_lite.data.samples says, or ${ENV})")
    p.add_argument("--scans", default=None, help="N (the first N val scans; N > 4: the last N scans) or comma-separated scan ids "
                                                 f"(default: {','.join(VAL_SCANS)})")
    p.add_argument("--ckpt", type=Path, default=None, help="SAL checkpoint (default: the shipped sal_classroom_pseudo.pt)")
    p.add_argument("--query", action="append", default=None, metavar="TEXT",
                   help=f"any-text query, repeatable (default: {', '.join(QUERIES)})")
    p.add_argument("--out", type=Path, default=Path("out/demo"), help="output folder (report.md, PNGs)")
    p.add_argument("--overwrite", action="store_true", help="write into an --out that holds files the demo did not write")
    p.add_argument("--threads", type=int, default=1,
                   help="torch CPU threads (1 is fastest on a shared 2-core machine; 0 = torch default)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    from ..experiments.demo import headline, run_demo
    if args.threads:
        import torch
        torch.set_num_threads(args.threads)
    results, path = run_demo(args.data, args.scans, args.ckpt, args.query, args.out, not args.no_progress,
                             overwrite=args.overwrite)
    print(headline(results))
    print(f"report: {path.resolve()}  ({results['meta']['seconds']:.0f} s)")
    return 0

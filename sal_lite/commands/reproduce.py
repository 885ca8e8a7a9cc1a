"""``python -m sal_lite reproduce``: every table of notebook 08 from scratch (paper §4).

Wraps :func:`sal_lite.experiments.reproduce.reproduce` (stages, outputs and timings are
described there).

    python -m sal_lite reproduce --preset classroom            # full chain
    python -m sal_lite reproduce --preset classroom --quick    # chain check
"""
from __future__ import annotations

import argparse
from pathlib import Path

from ..utils import positive_int


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--preset", default="classroom", choices=["classroom", "paper"],
                   help="engine + model preset (paper: Table A.1 values; needs a GPU and real SAM/CLIP)")
    p.add_argument("--out", type=Path, default=Path("out/reproduce"), help="output folder")
    p.add_argument("--overwrite", action="store_true", help="write into an --out that holds files the chain did not write")
    p.add_argument("--quick", action="store_true", help="shipped samples + LiteCLIP, 4 training epochs")
    p.add_argument("--epochs", type=positive_int, default=None, help="override the training epochs")
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads (1 is fastest on a shared 2-core box)")
    p.add_argument("--jobs", type=positive_int, default=2, help="models trained at once (separate processes, 1 thread each)")


def run(args: argparse.Namespace) -> int:
    from ..experiments.reproduce import reproduce
    reproduce(args.preset, args.out, args.quick, args.epochs, args.threads, args.jobs, args.overwrite)
    return 0

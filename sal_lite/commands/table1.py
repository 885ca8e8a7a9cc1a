"""``python -m sal_lite table1``: paper Table 1 (and the Table 3 probe), classroom recipe.

By default the variants train on the shipped sample's 12 training scans plus 16 rendered streets
(192 scans, built once under ``--streets-root``: about 30 s per street on 2 cores) and are
validated on the sample's 4 validation scans plus 8 scans of 2 more streets; ``--sample-only``
trains and validates on the sample alone (the recipe before the streets).

Wraps :func:`sal_lite.experiments.partial_labels.run_table1`.
"""
from __future__ import annotations

import argparse
from pathlib import Path

from ..utils import positive_int, seed_int


def add_arguments(p: argparse.ArgumentParser) -> None:
    from ..experiments.partial_labels import VARIANTS
    p.add_argument("--out-dir", type=Path, default=Path("runs/table1"), help="checkpoints and table1.json")
    p.add_argument("--jobs", type=positive_int, default=2, help="variants trained at once (2 cores: 2)")
    p.add_argument("--variants", nargs="*", default=list(VARIANTS), choices=list(VARIANTS))
    p.add_argument("--evaluate-only", action="store_true", help="re-evaluate out-dir/*.pt, no training")
    p.add_argument("--sample-only", action="store_true",
                   help="train on the sample's 12 scans only (preset epochs), validate on its 4 (no rendered streets)")
    p.add_argument("--streets-root", type=Path, default=Path("out/streets"),
                   help="where the rendered training / validation streets are built and reused")
    p.add_argument("--seeds", type=seed_int, nargs="+", default=[0], metavar="SEED",
                   help="training seeds of the headline rows (mix, gt): seed 0 is the shipped one; e.g. "
                        "--seeds 0 1 2 trains mix and gt twice more and adds table 'seeds' (mean ± std)")
    p.add_argument("--ship", action="store_true",
                   help="also copy mix / gt (weights only) and table1.json into sal_lite/assets")


def run(args: argparse.Namespace) -> int:
    from ..experiments.partial_labels import run_table1
    run_table1(args.out_dir, args.variants, args.jobs, args.evaluate_only, args.ship,
               scale=not args.sample_only, streets_root=args.streets_root, seeds=args.seeds)
    return 0

"""``python -m sal_lite table2``: paper Table 2 (number of queries, amount of data), classroom recipe.

Trains the rows that are not shipped — with the sparse recipe (``scaling.SPARSE_GT`` / ``SPARSE_MIX``):
``gt_q100``, ``mix_q100`` (100 decoder queries instead of 300) and their 300-query partners ``gt_sparse``,
``mix_sparse``; ``bigtrain``: ``mix_sparse`` on 32 rendered streets instead of 16, the same number of steps;
ours, ``gt_long`` / ``mix_long``: twice the steps; ``mix_pts`` / ``mix_small``: each half of the classroom
preset's denser supervision — and evaluates them beside the shipped models (``gt`` / ``mix``) on Table 1's 12 validation
scans (a row without a checkpoint in ``--out-dir`` keeps its shipped values).
The extra streets are built once under ``--streets-root`` (about 45 s
each on 2 cores); each training takes about as long as a Table 1 row (the long rows twice as long).
``--fresh SEED ...`` scores every trained row on streets nobody tuned on instead.

Wraps :func:`sal_lite.experiments.scaling.run_table2` and :func:`~sal_lite.experiments.scaling.fresh_streets`.
"""
from __future__ import annotations

import argparse
from pathlib import Path

from ..utils import positive_int


def add_arguments(p: argparse.ArgumentParser) -> None:
    from ..experiments.scaling import ROWS
    p.add_argument("--out-dir", type=Path, default=Path("runs/table2"), help="checkpoints and table2.json")
    p.add_argument("--jobs", type=positive_int, default=2, help="rows trained at once (2 cores: 2)")
    p.add_argument("--rows", nargs="*", default=list(ROWS), choices=list(ROWS),
                   help="rows to train (gt and mix are the shipped models, never retrained here)")
    p.add_argument("--evaluate-only", action="store_true", help="re-evaluate out-dir/*.pt, no training")
    p.add_argument("--streets-root", type=Path, default=Path("out/streets"),
                   help="where the rendered training / validation streets are built and reused")
    p.add_argument("--ship", action="store_true", help="also copy table2.json to sal_lite/assets/table2_classroom.json")
    p.add_argument("--fresh", type=int, nargs="+", default=None, metavar="SEED",
                   help="instead: evaluate every trained row on streets rendered with these seeds (built under "
                        "--streets-root if absent, ~1-2 min each; e.g. 31415 77001, which nobody tuned on), full "
                        "cloud and frustum, with the pseudo / GT ratios; writes out-dir/table2_fresh.json")


def run(args: argparse.Namespace) -> int:
    from ..experiments.scaling import fresh_streets, run_table2
    if args.fresh:
        fresh_streets(args.fresh, args.out_dir, args.streets_root, args.rows)
        return 0
    run_table2(args.out_dir, args.rows, args.jobs, args.evaluate_only, args.ship, args.streets_root)
    return 0

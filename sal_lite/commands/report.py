"""``python -m sal_lite report``: the paper's claims checked on the shipped results (paper §4).

Wraps :mod:`sal_lite.experiments.report`: every ordering of
:data:`sal_lite.experiments.paper.ORDERINGS` judged on the shipped result files
(:func:`~sal_lite.experiments.report.shipped_results`), as in notebook 08.

    python -m sal_lite report --markdown          # the README's "claims at a glance" table
    python -m sal_lite report                     # the same as text, central claims first
    python -m sal_lite report --measure --ship    # recompute notebook 08's live tables, then ship them
"""
from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--markdown", action="store_true", help="print the claims table as Markdown (the README's table)")
    p.add_argument("--measure", action="store_true",
                   help="recompute the pseudo-label and zero-shot tables from the samples and the shipped SAL "
                        "model (≈ 1 min) instead of reading sal_lite/assets/claims_classroom.json")
    p.add_argument("--ship", action="store_true", help="with --measure: write them to sal_lite/assets/claims_classroom.json")
    p.add_argument("--out", type=Path, default=None, help="with --measure: also write them to this JSON file")
    p.add_argument("--overwrite", action="store_true", help="with --out: replace an existing file there")


def run(args: argparse.Namespace) -> int:
    from ..data import samples
    from ..experiments import report
    from ..experiments.results import write_results
    from ..utils import ensure_writable_file
    if (args.ship or args.out) and not args.measure:
        raise SystemExit("--ship / --out: only with --measure (they write the recomputed tables)")
    if args.overwrite and not args.out:
        raise SystemExit("--overwrite: only with --out (the file it would replace)")
    if args.out:                                           # before the minute of measuring
        ensure_writable_file(args.out, "--out")
        if args.out.exists() and not args.overwrite:
            raise FileExistsError(f"--out {args.out}: expected a new file path, got an existing file; "
                                  f"--overwrite replaces it")
    if args.ship:
        ensure_writable_file(samples.asset(report.CLAIMS_FILE, must_exist=False), "--ship")
    ours = report.shipped_results()
    if args.measure:
        live = report.measure_claims()
        for path in ([samples.asset(report.CLAIMS_FILE, must_exist=False)] if args.ship else []) + ([args.out] if args.out else []):
            print(f"wrote {write_results(path, live)}")
        ours = ours | live
    rows = report.ordering_rows(ours)
    print(report.claims_table(rows) if args.markdown else report.text_table(rows, split=True))
    return 0

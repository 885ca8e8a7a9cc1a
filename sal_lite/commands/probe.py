"""``python -m sal_lite probe``: linear probe of checkpoints (paper Table 3) on the shipped sample.

Wraps :func:`sal_lite.experiments.linear_probe.probe_checkpoints`.
"""
from __future__ import annotations

import argparse
import json

from ..utils import positive_float


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--ckpt", nargs="+", required=True, help="checkpoints to probe")
    p.add_argument("--C", type=positive_float, default=1.0, help="inverse L2 strength of the probe")
    p.add_argument("--json", action="store_true", help="print JSON")


def run(args: argparse.Namespace) -> int:
    from ..experiments.linear_probe import probe_checkpoints, probe_summary
    res = probe_checkpoints(args.ckpt, args.C)
    print(json.dumps(res, indent=1) if args.json else probe_summary(res))
    return 0

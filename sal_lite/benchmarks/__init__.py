"""Benchmark commands: ``python -m sal_lite bench NAME`` runs ``sal_lite.benchmarks.NAME``.

Each benchmark module defines ``add_arguments(parser)`` and ``run(args) -> int``, times its
subject together with a baseline run in the same process (machines are noisy; absolute
times are not comparable across runs) and ends with :func:`report`: one output shape for
every benchmark, ``{"bench", "figures", "baseline", "ratio", "threads", "details"}``
(seconds unless a key says otherwise; ``ratio`` = baseline / ours, > 1 means ours is
faster), printed as one JSON object with ``--json``, else as the benchmark's own text and
a closing summary line.
"""
from __future__ import annotations

import contextlib
import io
import json
import os
import sys
from typing import Iterator, Mapping


def add_json_argument(parser) -> None:
    parser.add_argument("--json", action="store_true", help="print one JSON object (the shape of sal_lite.benchmarks.report)")


def threads() -> dict:
    """The machine's CPU count and, if torch is loaded, its intra-op thread count."""
    torch = sys.modules.get("torch")
    return {"cpu_count": os.cpu_count(), "torch_threads": torch.get_num_threads() if torch else None}


@contextlib.contextmanager
def text_output(as_json: bool) -> Iterator[None]:
    """The benchmark's own text printing, silenced when the output is JSON."""
    if not as_json:
        yield
        return
    with contextlib.redirect_stdout(io.StringIO()):
        yield


def _fmt(d: Mapping[str, float]) -> str:
    return ", ".join(f"{k} {v:.4g}" if isinstance(v, (int, float)) else f"{k} {v}" for k, v in d.items())


def report(name: str, figures: Mapping[str, float], baseline: Mapping[str, float], ratio: float | None,
           as_json: bool, details: Mapping | None = None) -> dict:
    """Print (and return) one benchmark result in the shared shape."""
    out = {"bench": name, "figures": dict(figures), "baseline": dict(baseline),
           "ratio": None if ratio is None else round(float(ratio), 3), "threads": threads(),
           "details": dict(details or {})}
    if as_json:
        print(json.dumps(out, default=str))
    else:
        t = out["threads"]
        print(f"[{name}] ours: {_fmt(out['figures'])} | baseline: {_fmt(out['baseline']) or 'none'} | ratio "
              f"{'n/a' if ratio is None else f'{ratio:.2f}x'} | {t['cpu_count']} CPUs, torch threads {t['torch_threads']}")
    return out

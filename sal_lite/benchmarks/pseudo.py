"""Pseudo-label quality on a freshly rendered street, one mask backend beside another (paper Table 4 rows).

``python -m sal_lite bench pseudo [--seed 51234] [--backends litesam classical] [--json]``

Renders scans 0, 4, 8, 12 of the KITTI-like street ``--seed`` (``samples`` realism: calibration
error, rolling shutter, noise; pick a seed nothing was tuned on), runs the classroom engine with
each backend in every pseudo-label variant of paper Table 4 (NMS area / NMS score / +erosion /
+DBS filter / +DBS replace; :data:`sal_lite.experiments.zero_shot.PSEUDO_LABEL_VARIANTS`) and
scores them class-agnostically with the semantic oracle, stuff merged, inside the camera frustum,
as the mean over the classes present in the GT (and the 19-class mean beside it). The first
backend is reported in ``figures``, the last in ``baseline``; ``ratio`` = their +DBS replace PQ ratio.
"""
from __future__ import annotations

import argparse
import dataclasses

from . import report

SCANS = (0, 4, 8, 12)


def street_scores(seed: int, backend: str, scans=SCANS) -> dict[str, dict[str, float]]:
    """{variant: {pq, pq_things, pq_stuff, pq_all19}} in percent for one backend on street ``seed``."""
    from ..data import frustum_mask
    from ..data.synth.render import PRESETS, render_frame_gt
    from ..evaluate import evaluate_class_agnostic
    from ..experiments.zero_shot import PSEUDO_LABEL_VARIANTS
    from ..lidar.engine import build_stages, get_config, pseudo_label_scan, with_mask_cache
    frames = [render_frame_gt("kitti", seed, k, **PRESETS["samples"])[0] for k in scans]
    cfg = get_config("classroom", mask_backend=backend)
    stages = with_mask_cache(build_stages(cfg))
    out = {}
    for name, overrides in PSEUDO_LABEL_VARIANTS.items():
        res = [pseudo_label_scan(f, stages, dataclasses.replace(cfg, **overrides)) for f in frames]
        r = evaluate_class_agnostic([x.instance for x in res], [f.labels for f in frames],
                                    masks=[frustum_mask(f) for f in frames])
        p, a = r.summary(present_only=True), r.summary()
        out[name] = {"pq": 100 * p["pq"], "pq_things": 100 * p["pq_things"], "pq_stuff": 100 * p["pq_stuff"],
                     "pq_all19": 100 * a["pq"]}
    return out


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seed", type=int, default=51234, help="street seed (one nothing was tuned on)")
    parser.add_argument("--backends", nargs="+", default=["litesam", "classical"],
                        help="mask backends; the last one is the baseline")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def run(args: argparse.Namespace) -> int:
    scores = {b: street_scores(args.seed, b) for b in args.backends}
    if not args.json:
        for b, rows in scores.items():
            for name, r in rows.items():
                print(f"seed {args.seed} {b:9s} {name:13s} PQ {r['pq']:5.1f} (things {r['pq_things']:5.1f}, "
                      f"stuff {r['pq_stuff']:5.1f}) | 19-class mean {r['pq_all19']:5.1f}")
    first, base = scores[args.backends[0]], scores[args.backends[-1]]
    flat = lambda rows: {f"{n} pq": r["pq"] for n, r in rows.items()}
    report("pseudo", flat(first), flat(base), first["+DBS replace"]["pq"] / max(base["+DBS replace"]["pq"], 1e-9),
           args.json, details={"seed": args.seed, "scans": list(SCANS), "scores": scores})
    return 0

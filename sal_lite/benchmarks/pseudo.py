"""Pseudo-label quality on a freshly rendered street, one mask backend beside another (paper Table 4 rows).

``python -m sal_lite bench pseudo [--seed 51234 [61234 ...]] [--backends litesam classical] [--json]``

Renders scans 0, 4, 8, 12 of the KITTI-like street ``--seed`` (``samples`` realism: calibration
error, rolling shutter, noise; pick a seed nothing was tuned on), runs the classroom engine with
each backend in every pseudo-label variant of paper Table 4 (NMS area / NMS score / +erosion /
+DBS filter / +DBS replace; :data:`sal_lite.experiments.zero_shot.PSEUDO_LABEL_VARIANTS`) and
scores them class-agnostically with the semantic oracle, stuff merged, inside the camera frustum,
as the mean over the classes present in the GT (and the 19-class mean beside it). The first
backend is reported in ``figures``, the last in ``baseline``; ``ratio`` = their +DBS replace PQ ratio.
With several ``--seed`` values: every street, then the mean ± std over streets (``figures`` = means):
one street's PQ varies by several points with what the street holds.
"""
from __future__ import annotations

import argparse
import dataclasses

from ..utils import seed_int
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
    parser.add_argument("--seed", type=seed_int, nargs="+", default=[51234],
                        help="street seed(s) (ones nothing was tuned on); several: mean ± std over streets")
    parser.add_argument("--backends", nargs="+", default=["litesam", "classical"],
                        help="mask backends; the last one is the baseline")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def mean_std(per_seed: list[dict[str, dict[str, float]]]) -> dict[str, dict[str, tuple[float, float]]]:
    """{variant: {metric: (mean, std)}} over streets (population std; 0 for one street)."""
    import numpy as np
    return {name: {k: (float(np.mean([r[name][k] for r in per_seed])), float(np.std([r[name][k] for r in per_seed])))
                   for k in per_seed[0][name]} for name in per_seed[0]}


def run(args: argparse.Namespace) -> int:
    seeds = list(args.seed)
    scores = {b: [street_scores(s, b) for s in seeds] for b in args.backends}
    summary = {b: mean_std(rows) for b, rows in scores.items()}
    if not args.json:
        for b, rows in scores.items():
            for seed, street in zip(seeds, rows):
                for name, r in street.items():
                    print(f"seed {seed} {b:9s} {name:13s} PQ {r['pq']:5.1f} (things {r['pq_things']:5.1f}, "
                          f"stuff {r['pq_stuff']:5.1f}) | 19-class mean {r['pq_all19']:5.1f}")
        if len(seeds) > 1:
            for b, rows in summary.items():
                for name, r in rows.items():
                    f = lambda k: f"{r[k][0]:5.1f} ± {r[k][1]:4.1f}"
                    print(f"{len(seeds)} streets {b:9s} {name:13s} PQ {f('pq')} (things {f('pq_things')}, "
                          f"stuff {f('pq_stuff')}) | 19-class mean {f('pq_all19')}")
    first, base = summary[args.backends[0]], summary[args.backends[-1]]
    flat = lambda rows: {f"{n} pq": r["pq"][0] for n, r in rows.items()}
    report("pseudo", flat(first), flat(base), first["+DBS replace"]["pq"][0] / max(base["+DBS replace"]["pq"][0], 1e-9),
           args.json, details={"seeds": seeds, "scans": list(SCANS), "scores": scores, "mean_std": summary})
    return 0

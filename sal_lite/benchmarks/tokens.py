"""Token benchmark: do the student's tokens name its segments as well as the teacher's tokens do?

    python -m sal_lite bench tokens [--streets 66101 66102] [--root out/streets] [--ckpt shipped|PATH] [--json]

On every scan of freshly rendered streets (:func:`sal_lite.experiments.streets.street`: rendered and
pseudo-labelled on the first call, ≈ 20 s per street of 12 scans, then reused), each predicted
segment that matches a pseudo-label segment (IoU > 0.5, camera frustum) is named twice with the
same prompts: by its predicted token and by the teacher token of the segment it matches
(:func:`sal_lite.prompt.naming.token_naming`). The baseline is the teacher; ``ratio`` here is
student ÷ teacher macro class accuracy (1 = as good as the teacher; the issue's bar is 0.9).
"""
from __future__ import annotations

import argparse

from . import add_json_argument, report, text_output

#: streets no experiment tuned on (disjoint from every seed in sal_lite.experiments.streets)
DEFAULT_STREETS = (66101, 66102)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--streets", type=int, nargs="+", default=list(DEFAULT_STREETS),
                   help="seeds of the streets to render and evaluate (12 scans each)")
    p.add_argument("--root", default="out/streets", help="folder of the rendered streets (built on first use)")
    p.add_argument("--ckpt", default="shipped",
                   help="SAL checkpoint: 'shipped' (sal_lite/assets/sal_classroom_pseudo.pt) or a path")
    add_json_argument(p)


def run(args: argparse.Namespace) -> int:
    from ..data import frustum_mask
    from ..data.samples import checkpoint
    from ..experiments.partial_labels import street_frames
    from ..lidar.pseudo_io import read_pseudo
    from ..model.sources import checkpoint_source
    from ..prompt.naming import token_naming
    from ..tokens import get_encoder
    ckpt = checkpoint("pseudo") if args.ckpt == "shipped" else args.ckpt
    encoder = get_encoder()
    with text_output(args.json):
        frames, files = street_frames(args.streets, args.root, with_label_files=True)
        source = checkpoint_source(ckpt, encoder)
        preds = [source(f) for f in frames]
        teachers = [read_pseudo(p, len(f.points))[:2] for p, f in zip(files, frames)]
        r = token_naming(preds, teachers, frames, [frustum_mask(f) for f in frames], encoder)
        s, t = r["student"], r["teacher"]
        print(f"{len(frames)} scans of streets {args.streets}, {r['n_matched']} matched segments")
        print(f"{'':<22}{'student':>9}{'teacher':>9}")
        for k in ("macro", "instance", "oov"):
            print(f"{k + ' accuracy':<22}{100 * s[k]:>9.1f}{100 * t[k]:>9.1f}")
        a = r["agreement"]
        print(f"spread (mean pairwise cosine): student {a['spread_pred']:.2f}, teacher {a['spread_teacher']:.2f}; "
              f"cos to teacher {a['cos_matched']:.2f}, centred {a['cos_matched_centred']:.2f}")
        print(f"student / teacher (macro): {r['ratio']:.2f}")
    report("tokens", {"macro": s["macro"], "instance": s["instance"], "oov": s["oov"]},
           {"macro": t["macro"], "instance": t["instance"], "oov": t["oov"]}, r["ratio"], args.json,
           {"ckpt": str(ckpt), "streets": list(args.streets), **r})
    return 0

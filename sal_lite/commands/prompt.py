"""``python -m sal_lite prompt``: any-text query of one scan (paper Fig. 1 iii-iv, App. A.3).

    python -m sal_lite prompt --ckpt CKPT --data SEQ_ROOT --scan 000012 "trash bin"
    python -m sal_lite prompt --labels PSEUDO.npz --data SEQ_ROOT --scan 000012 "trash bin" --out q.png

Instances and tokens come from a model checkpoint (``--ckpt``, predicted with
:mod:`sal_lite.model.infer`) or from a file in the pseudo-label format (``--labels``: the
lifted baseline's pseudo-labels, or a saved ``predict`` output). Each text is scored with
the background prompt "other" (:func:`sal_lite.prompt.query.query`); the command prints the
matching instances (and their synthetic GT names where the scan has them) and draws them in
bird's-eye view and over the camera image (:func:`sal_lite.viz.prompt.query_figure`).
"""
from __future__ import annotations

import argparse
from pathlib import Path

from ..prompt.query import check_texts, describe, load_instances, query, query_points
from ..prompt.zeroshot import check_token_dim
from ..tokens.vocab import BACKGROUND_PROMPT, TEMPLATES
from ..data.checks import load_frame
from ..utils import ensure_writable_file

FIGURE_SUFFIXES = (".png", ".jpg", ".jpeg", ".pdf", ".svg")


def add_arguments(p: argparse.ArgumentParser) -> None:
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--ckpt", type=Path, help="SAL model checkpoint written by 'train'")
    src.add_argument("--labels", type=Path, help="pseudo-label format .npz (pseudo-labels or 'predict' output)")
    p.add_argument("--data", type=Path, required=True, help="sequence folder (sequences/XX)")
    p.add_argument("--scan", default=None, help="scan id, e.g. 000012 (default: the --labels file's stem)")
    p.add_argument("texts", nargs="+", metavar="TEXT", help="query text(s), e.g. 'trash bin'")
    p.add_argument("--out", type=Path, default=None,
                   help=f"figure path ({', '.join(FIGURE_SUFFIXES)}); default: no figure")
    p.add_argument("--camera", default=None, help="camera drawn in the figure (with --out; default: the first)")
    bg = p.add_mutually_exclusive_group()
    bg.add_argument("--background", action="append", default=None, metavar="TEXT",
                    help=f"background prompt a text must beat, repeatable (default: paper App. A.3's "
                         f"{BACKGROUND_PROMPT!r})")
    bg.add_argument("--no-background", action="store_true",
                   help="no background prompt: every instance goes to its best text")
    p.add_argument("--no-templates", action="store_true", help="score the bare texts, no sentence templates")
    p.add_argument("--clip", default=None, help="text encoder backend: liteclip | openclip "
                                                "(default $SAL_CLIP_BACKEND or liteclip)")
    p.add_argument("--clip-checkpoint", default=None, help="text encoder weights (default: the backend's)")


def check_out(args) -> None:
    """--out, when given: a writable file path with a figure suffix (ValueError)."""
    if args.out is None:
        return
    if args.out.suffix.lower() not in FIGURE_SUFFIXES:
        raise ValueError(f"--out {args.out}: expected a figure path ending in {', '.join(FIGURE_SUFFIXES)}, "
                         f"got {args.out.suffix or 'no suffix'}")
    ensure_writable_file(args.out, "--out")


def _sequence_and_scan(args):
    """(sequence, scan id) with --scan / --camera checked against the sequence."""
    from ..data import load_sequence
    scan = args.scan or (args.labels.stem if args.labels is not None else None)
    if scan is None:
        raise ValueError("--scan: expected a scan id with --ckpt (e.g. --scan 000012), got none")
    seq = load_sequence(args.data)
    if scan not in seq.scan_ids:
        raise ValueError(f"--scan {scan}: not in {seq.root / 'velodyne'} "
                         f"(has {seq.scan_ids[:5]}{' ...' if len(seq) > 5 else ''})")
    names = [c.name for c in seq.cameras]
    if args.camera is not None and args.camera not in names:
        raise ValueError(f"--camera {args.camera}: {seq.root} has cameras {names}")
    if args.camera is not None and args.out is None:
        raise ValueError(f"--camera {args.camera}: only applies with --out (the camera drawn in the figure)")
    return seq, scan


def run(args: argparse.Namespace) -> int:
    from ..tokens import get_encoder
    check_out(args)                                          # before any computation
    seq, scan = _sequence_and_scan(args)
    encoder = get_encoder(args.clip, args.clip_checkpoint)
    templates = () if args.no_templates else TEMPLATES
    background = () if args.no_background else tuple(args.background or (BACKGROUND_PROMPT,))
    texts = check_texts(args.texts, encoder)
    frame = load_frame(seq, scan, images=args.out is not None, labels=True)
    instance, tokens, source = load_instances(frame, encoder, args.ckpt, args.labels)
    check_token_dim(tokens, encoder, source)
    match = query(tokens, texts, encoder, background, templates)
    print(f"scan {scan}: {len(tokens)} instances from {source}; encoder {encoder.name}; "
          f"background {list(background)}")
    print("\n".join(describe(frame, instance, match, texts)))
    if args.out is not None:
        from ..viz.prompt import query_figure
        fig = query_figure(frame, query_points(instance, match), texts,
                           title=f"scan {scan}: {source} ({encoder.name})",
                           camera=args.camera if args.camera is not None else 0)
        args.out.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(args.out, dpi=80, bbox_inches="tight")
        print(f"wrote {args.out}")
    return 0

"""``python -m sal_lite evaluate``: panoptic quality of a sequence's prediction files.

Pipeline stage: evaluation (paper §4.1, docs/design.md §4). Reads the GT of every scan of a
SemanticKITTI-layout sequence (``labels/``) and the matching prediction files
(``predictions/NNNNNN.label``, see :mod:`sal_lite.evaluate.predictions`), optionally
applies the semantic oracle, stuff merging and frustum restriction, and prints the
per-class table and both means (or ``--json``). :func:`evaluate_sequence` is the same
path for notebooks.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path


from ..data import frustum_mask, load_sequence
from .oracle import gt_learning, merge_stuff as merge_stuff_fn, prepare_class_agnostic
from .panoptic import PanopticEvaluator
from .predictions import read_predictions
from .table import PanopticResult


def _scan_arrays(seq, sid: str, predictions, oracle: bool, merge: bool, frustum: bool):
    frame = seq.frame(sid, images=False, labels=True)
    if frame.labels is None:
        raise FileNotFoundError(f"scan {sid!r}: GT label file {seq.root / 'labels' / (sid + '.label')} "
                                f"not found (needed to evaluate)")
    gt_sem, gt_inst = gt_learning(frame.labels, f"scan {sid!r} GT labels")
    pred_sem, pred_inst = read_predictions(seq.root, sid, len(frame.points), predictions)
    if frustum:
        if not frame.cameras:
            raise ValueError(f"{seq.root}: --frustum needs a camera calibration (calib.txt with "
                             f"image_2/, or cameras.json); none found")
        m = frustum_mask(frame)
        pred_sem, pred_inst, gt_sem, gt_inst = pred_sem[m], pred_inst[m], gt_sem[m], gt_inst[m]
    if oracle:
        pred_sem, pred_inst = prepare_class_agnostic(pred_inst, gt_sem, merge)
    elif merge:
        pred_inst = merge_stuff_fn(pred_sem, pred_inst)
    return pred_sem, pred_inst, gt_sem, gt_inst


def evaluate_sequence(seq_root: str | Path, predictions: str | Path | None = None,
                      oracle: bool = False, merge_stuff: bool = True, frustum: bool = False,
                      min_points: int = 50) -> PanopticResult:
    """Evaluate every scan of ``seq_root`` (a ``sequences/XX`` folder).

    predictions: folder of ``NNNNNN.label`` files (default ``seq_root/predictions``).
    oracle: ignore the predicted classes, use the semantic oracle on the instance ids.
    merge_stuff: one segment per predicted stuff class. frustum: only points that project
    into a camera of the sequence's rig. A missing or malformed file raises, naming it.
    """
    seq = load_sequence(seq_root)
    if not len(seq):
        raise FileNotFoundError(f"{seq.root}: no scans in velodyne/")
    ev = PanopticEvaluator(min_points=min_points)
    for sid in seq.scan_ids:
        ev.add(*_scan_arrays(seq, sid, predictions, oracle, merge_stuff, frustum), scan=sid)
    res = ev.result()
    res.settings = {"oracle": oracle, "merge_stuff": merge_stuff, "frustum": frustum}
    return res


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--data", required=True, type=Path,
                        help="sequence folder (sequences/XX) with velodyne/ and labels/")
    parser.add_argument("--predictions", type=Path, default=None,
                        help="folder of NNNNNN.label prediction files (default: DATA/predictions)")
    parser.add_argument("--oracle", action="store_true",
                        help="class-agnostic: classes from the semantic oracle (paper §4.1)")
    parser.add_argument("--no-merge-stuff", dest="merge_stuff", action="store_false",
                        help="keep several predicted segments per stuff class")
    parser.add_argument("--frustum", action="store_true",
                        help="evaluate only points that project into a camera")
    parser.add_argument("--min-points", type=int, default=50,
                        help="unmatched segments smaller than this are not counted (SemanticKITTI: 50)")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")


def run(args: argparse.Namespace) -> int:
    res = evaluate_sequence(args.data, args.predictions, args.oracle, args.merge_stuff,
                            args.frustum, args.min_points)
    print(json.dumps(res.to_dict(), indent=1) if args.json else res.to_table())
    return 0

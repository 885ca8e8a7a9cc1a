"""Zero-shot lidar panoptic segmentation over a sequence (paper §4.3 Table 4, §4.4 Table 5).

One function per table cell: :func:`evaluate_zero_shot` scores a label source (the SAL
model or the lifted SAM+DBS+CLIP baseline) on a SemanticKITTI-layout sequence, with the
default classes or the six super-classes, on the full cloud or the camera frustum only.
:func:`evaluate_queries` gives any-text precision / recall per out-of-vocabulary name, and
:func:`query_coverage` where each named object is lost (out of the camera's view, not segmented,
or segmented with a token that scores the background prompt higher).

A **label source** gives, per frame, class-agnostic ``(instance (N,), tokens (K, D))``:

* a folder of ``NNNNNN.npz`` files in the pseudo-label format
  (:mod:`sal_lite.lidar.pseudo_io`) - the pseudo-labels themselves (lifted baseline,
  ``<out>/sequences/XX/pseudo``) or saved model predictions (``predict`` writes the same
  format and layout, by default to ``out/predict/sequences/XX/pseudo``);
* a model checkpoint ``*.pt`` (predicted on the fly with :mod:`sal_lite.model.infer`);
* a callable ``frame -> (instance, tokens)``.

Frustum evaluation keeps only points that project into a camera (``frustum_mask``), after
classification; full-cloud evaluation counts every point, so the lifted baseline's
unlabelled points outside the cameras are misses (why Table 4's full-cloud baseline drops).
"""
from __future__ import annotations

import itertools
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from ..data import frustum_mask, load_sequence
from ..data.kitti import Sequence as KittiSequence
from ..evaluate import PanopticResult, write_predictions
from ..evaluate.oracle import gt_learning
from ..model.sources import LabelFn, label_source
from .query import QueryPR, check_texts, instance_pr, named_instances, query, query_scores
from ..tokens.vocab import BACKGROUND_PROMPT, OOV_NAMES, TEMPLATES
from .zeroshot import Vocab, check_token_dim, label_space, zero_shot_segment


def _frames(seq: str | Path | KittiSequence, scans: Sequence[str] | None):
    seq = seq if isinstance(seq, KittiSequence) else load_sequence(seq)
    ids = list(seq.scan_ids if scans is None else scans)
    if not ids:
        raise FileNotFoundError(f"{seq.root}: no scans to evaluate (velodyne/ empty or scans=[])")
    for sid in ids:
        frame = seq.frame(sid, images=False, labels=True)
        if frame.labels is None:
            raise FileNotFoundError(f"scan {sid!r}: GT {seq.root / 'labels' / (sid + '.label')} "
                                    f"not found (needed to evaluate)")
        yield frame


def _frustum(frame) -> np.ndarray:
    if not frame.cameras:
        raise ValueError(f"scan {frame.scan_id!r}: frustum evaluation needs a camera calibration; "
                         f"the sequence has none")
    return frustum_mask(frame)


def _encoder(encoder):
    if encoder is not None:
        return encoder
    from ..tokens import get_encoder
    return get_encoder()


def segment_frame(frame, source: LabelFn, encoder, vocab: Vocab = "semantic_kitti",
                  prompt_engineering: bool = True, templates: Sequence[str] | None = TEMPLATES,
                  reduce: str = "max") -> tuple[np.ndarray, np.ndarray]:
    """(sem (N,), inst (N,)) zero-shot panoptic prediction of one frame (see zero_shot_segment)."""
    instance, tokens = source(frame)
    check_token_dim(tokens, encoder, f"scan {frame.scan_id!r} label source")
    return zero_shot_segment(instance, tokens, encoder, vocab, prompt_engineering, templates, reduce)


def evaluate_zero_shot(seq: str | Path | KittiSequence, source: str | Path | LabelFn,
                       vocab: Vocab = "semantic_kitti", frustum: bool = False, encoder=None,
                       prompt_engineering: bool = True,
                       templates: Sequence[str] | None = TEMPLATES, min_points: int = 50,
                       scans: Sequence[str] | None = None, reduce: str = "max") -> PanopticResult:
    """Zero-shot LPS of ``source`` on sequence ``seq`` (one cell of paper Table 4 / 5).

    vocab: "semantic_kitti" (19 classes, learning ids) or "super" (6 super-classes; GT
    mapped onto them). frustum: evaluate camera-visible points only. encoder: text encoder
    (default ``get_encoder()``, LiteCLIP). scans: scan ids (default all). reduce: prompt
    aggregation (:data:`~sal_lite.prompt.zeroshot.REDUCE`).
    """
    encoder, fn = _encoder(encoder), label_source(source)
    res = evaluate_segmenter(_frames(seq, scans),
                             lambda f: segment_frame(f, fn, encoder, vocab, prompt_engineering, templates, reduce),
                             vocab, frustum, min_points)
    res.settings = {"vocab": label_space(vocab).name, "frustum": bool(frustum), "encoder": encoder.name,
                    "prompt_engineering": bool(prompt_engineering),
                    "templates": len(templates or ()), "reduce": reduce,
                    "source": str(source) if isinstance(source, (str, Path)) else "callable"}
    return res


def evaluate_segmenter(frames, segment: Callable[[object], tuple[np.ndarray, np.ndarray]],
                       vocab: Vocab = "semantic_kitti", frustum: bool = False,
                       min_points: int = 50) -> PanopticResult:
    """SemanticKITTI panoptic metrics of ``segment(frame) -> (sem (N,), inst (N,))`` (ids of
    ``label_space(vocab)``) over ``frames`` (with GT labels); ``frustum``: camera points only.
    The one evaluation loop of zero-shot prompting and of the linear probe."""
    space = label_space(vocab)
    ev = space.evaluator(min_points)
    for frame in frames:
        sem, inst = segment(frame)
        gt_sem, gt_inst = gt_learning(frame.labels, f"scan {frame.scan_id!r} GT")
        gt_sem = space.gt(gt_sem)
        m = _frustum(frame) if frustum else np.ones(len(sem), bool)
        ev.add(sem[m], inst[m], gt_sem[m], gt_inst[m], scan=frame.scan_id)
    return ev.result()


def write_zero_shot_predictions(seq: str | Path, source: str | Path | LabelFn, out: str | Path,
                                encoder=None, prompt_engineering: bool = True,
                                templates: Sequence[str] | None = TEMPLATES) -> list[Path]:
    """Write SemanticKITTI ``.label`` predictions (default classes) of every scan to ``out``,
    for ``python -m sal_lite evaluate --data SEQ --predictions OUT`` or the official evaluator."""
    seq = load_sequence(seq)
    encoder, fn = _encoder(encoder), label_source(source)
    paths = []
    for sid in seq.scan_ids:
        frame = seq.frame(sid, images=False, labels=False)
        sem, inst = segment_frame(frame, fn, encoder, "semantic_kitti", prompt_engineering, templates)
        paths.append(write_predictions(seq.root, sid, sem, inst, folder=out))
    return paths


def _check_names(frame) -> None:
    if "instances" not in frame.meta:
        raise ValueError(f"scan {frame.scan_id!r}: no meta/{frame.scan_id}.json with per-instance "
                         f"names (only synthetic sequences have them)")


def evaluate_queries(seq: str | Path | KittiSequence, source: str | Path | LabelFn,
                     names: Sequence[str] | None = None, encoder=None, frustum: bool = False,
                     background: Sequence[str] = (BACKGROUND_PROMPT,),
                     templates: Sequence[str] | None = TEMPLATES, min_points: int = 50,
                     scans: Sequence[str] | None = None) -> dict[str, QueryPR]:
    """Instance precision / recall of single-text queries (each with the background prompt)
    against the synthetic per-instance names. names: default the out-of-vocabulary names
    (:data:`~sal_lite.tokens.vocab.OOV_NAMES`). Returns name -> :class:`QueryPR` over scans."""
    encoder, fn = _encoder(encoder), label_source(source)
    names = check_texts(list(OOV_NAMES if names is None else names), encoder)
    out = {n: QueryPR(n) for n in names}
    for frame in _frames(seq, scans):
        _check_names(frame)
        instance, tokens = fn(frame)
        m = _frustum(frame) if frustum else None
        for n in names:
            hit = query(tokens, [n], encoder, background, templates) == 0
            out[n].add(instance_pr(instance, hit, frame.inst, named_instances(frame.meta, n),
                                   n, min_points, m))
    return out


def query_coverage(seq: str | Path | KittiSequence, source: str | Path | LabelFn,
                   names: Sequence[str] | None = None, encoder=None,
                   background: Sequence[str] = (BACKGROUND_PROMPT,),
                   templates: Sequence[str] | None = TEMPLATES, min_points: int = 50,
                   scans: Sequence[str] | None = None) -> dict[str, dict[str, float]]:
    """Why a query finds what it finds: for every GT object named like an out-of-vocabulary query
    (:data:`~sal_lite.tokens.vocab.OOV_NAMES`, ≥ ``min_points`` points), whether most of its points
    are in a camera's view (``in_frustum``), whether one source segment matches it (IoU > 0.5,
    ``segmented``), and whether that segment's token then scores the text above the background
    prompt (``found``, the true positives of :func:`evaluate_queries`); ``margin``: the mean score
    of the text minus the background's over the segmented ones (NaN if none). name -> counts."""
    encoder, fn = _encoder(encoder), label_source(source)
    names = check_texts(list(OOV_NAMES if names is None else names), encoder)
    out = {n: {"objects": 0, "in_frustum": 0, "segmented": 0, "found": 0, "margins": []} for n in names}
    for frame in _frames(seq, scans):
        _check_names(frame)
        instance, tokens = fn(frame)
        scores = query_scores(tokens, names, encoder, background, templates) if len(tokens) else None
        fr = _frustum(frame)
        sizes = np.bincount(instance, minlength=len(tokens) + 1)
        for j, n in enumerate(names):
            for g in named_instances(frame.meta, n):
                gm = frame.inst == g
                if gm.sum() < min_points:
                    continue
                o = out[n]
                o["objects"] += 1
                o["in_frustum"] += int(fr[gm].mean() > 0.5)
                ids, inter = np.unique(instance[gm], return_counts=True)
                iou = np.where(ids > 0, inter / (sizes[ids] + gm.sum() - inter), 0.0)
                if not (iou > 0.5).any():
                    continue
                k = int(ids[np.argmax(iou)]) - 1
                margin = float(scores[k, j] - scores[k, len(names):].max())   # this text alone vs the background
                o["segmented"] += 1
                o["found"] += int(margin >= 0)          # as query(): ties go to the text
                o["margins"].append(margin)
    for o in out.values():
        m = o.pop("margins")
        o["margin"] = float(np.mean(m)) if m else float("nan")
    return out


def query_table(results: dict[str, QueryPR]) -> str:
    """Readable table: name, TP, FP, FN, precision, recall (percent, n/a when undefined)."""
    fmt = lambda v: "n/a" if v != v else f"{100 * v:.1f}"  # noqa: E731
    lines = [f"{'query':<16}{'TP':>5}{'FP':>5}{'FN':>5}{'prec.':>8}{'recall':>8}"]
    for r in results.values():
        lines.append(f"{r.name:<16}{r.tp:>5}{r.fp:>5}{r.fn:>5}{fmt(r.precision):>8}{fmt(r.recall):>8}")
    return "\n".join(lines)


def zero_shot_table(seq: str | Path | KittiSequence, sources: dict[str, str | Path | LabelFn],
                    encoder=None, scans: Sequence[str] | None = None,
                    prompt_engineering: bool = True) -> tuple[list[dict], str]:
    """Paper Table 4's zero-shot block: per source x (frustum, full) x (default, super) the
    means over classes present in the GT (PQ, SQ, PQ-Th, PQ-St, mIoU, in [0, 1]).
    Returns (rows, readable text in percent)."""
    encoder, rows = _encoder(encoder), []
    for (name, src), frustum in itertools.product(sources.items(), (True, False)):
        row = {"method": name, "frustum": frustum}
        for vocab in ("semantic_kitti", "super"):
            r = evaluate_zero_shot(seq, src, vocab, frustum, encoder, prompt_engineering, scans=scans)
            for k in ("pq", "sq", "pq_things", "pq_stuff", "miou"):
                row[f"{vocab}/{k}"] = getattr(r, f"{k}_present")
        rows.append(row)
    head = f"{'method':<14}{'frustum':>8} | default: PQ  SQ  PQTh PQSt mIoU | super: PQ  SQ  PQTh PQSt mIoU"
    fmt = lambda v: " n/a" if v != v else f"{100 * v:4.1f}"  # noqa: E731
    lines = [head] + [f"{r['method']:<14}{str(r['frustum']):>8} |" + "".join(
        " " + " ".join(fmt(r[f'{v}/{k}']) for k in ("pq", "sq", "pq_things", "pq_stuff", "miou")) + " |"
        for v in ("semantic_kitti", "super")) for r in rows]
    return rows, "\n".join(lines)

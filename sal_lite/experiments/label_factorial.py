"""Which property of the teacher's labels keeps the student below a GT-trained one? (a diagnostic of
issue #13, not in the paper).

With GT labels inside the camera frustum, the classroom recipe with sequence labels (``mix`` +
``seq_labels`` 6, no token terms: :data:`RECIPE`) comes much closer to the GT-trained model than with
LiteSAM's pseudo-labels. Each edit below changes one
property of the pseudo-labels towards the GT, using the GT (an oracle: for diagnosis only), or, for
``stuff_tokens``, a GT-free stand-in for the oracle edit next to it. Every edit but ``none`` first
drops the segments below the recipe's ``min_target_points`` (a target only from that size; without
this step their points could still spread to neighbouring scans as sequence labels):

* ``none`` — LiteSAM's segments as they are (:data:`RECIPE` on the teacher's labels);
* ``gt_pure`` — each segment split by GT class: LiteSAM's grouping with the GT's class purity;
* ``stuff_gt`` — the segments whose GT-majority class (the evaluator's semantic oracle) is stuff
  merged into one segment per class per scan, as the GT's stuff is (things unchanged);
* ``stuff_tokens`` — the same merge, each segment's class named by its teacher token (zero-shot,
  the SemanticKITTI vocabulary, :func:`sal_lite.tokens.zeroshot.classify`);
* ``gt_support`` — the GT-frustum ids, only on the points the teacher labels: GT grouping on
  LiteSAM's support (its holes kept);
* ``gt_holes`` — the converse: LiteSAM's segments, and the points of each GT-frustum segment that the
  teacher leaves unlabelled added as one new segment (token: the normalised mean of the scan's), so
  the holes are filled with objects of their own, never joined to a teacher segment;
* ``gt_things`` — LiteSAM's segments for its stuff points, and on its thing points (GT class a thing)
  the GT-frustum instances (token: the normalised mean of the scan's): the GT's thing instances on
  LiteSAM's support, LiteSAM's stuff;
* ``gt_stuff`` — its mirror: LiteSAM's segments for its thing points, and on its stuff points the
  GT-frustum stuff (one segment per class per scan, so pure and whole-class at once): LiteSAM's things,
  the GT's stuff on LiteSAM's support;
* ``gt_stuff_cover`` — the same with the GT's stuff on every stuff point in view, the teacher's holes
  included: a teacher whose stuff is the GT's, with LiteSAM's things.

Merged segments take the normalised mean of their members' tokens; split ones their parent's.
Train one edit (sample + the 16 training streets, :func:`train_edit`), then evaluate it like any
checkpoint (:func:`sal_lite.experiments.partial_labels.evaluate_on_street`)::

    python -c "from sal_lite.experiments.label_factorial import train_edit; train_edit('stuff_gt', 'runs/stuff_gt.pt')"

The measured results of every edit are in ``docs/research_log.md`` (entry "the label factorial").
"""
from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..data.labels import STUFF_IDS, THING_IDS
from ..model.data import Sample, compact_ids
from .partial_labels import NO_TOKEN, SCALE_EPOCHS, TRAIN_IDS, scale_streets, variant_preset

#: edit -> what it changes (module docstring)
EDITS = {
    "none": "LiteSAM's pseudo-labels as they are",
    "gt_pure": "each teacher segment split by GT class",
    "stuff_gt": "teacher segments whose GT-majority class is stuff: one segment per class per scan",
    "stuff_tokens": "teacher segments whose token names a stuff class (zero-shot): one segment per class per scan",
    "gt_support": "GT-frustum ids on the points the teacher labels",
    "gt_holes": "teacher segments, plus each GT-frustum segment's unlabelled points as a new segment",
    "gt_things": "GT-frustum thing instances on the teacher's thing points, teacher segments elsewhere",
    "gt_stuff": "GT-frustum stuff (one segment per class) on the teacher's stuff points, teacher segments elsewhere",
    "gt_stuff_cover": "GT-frustum stuff on every stuff point in view (the teacher's holes too), teacher things",
}
#: the edits that read the GT-frustum ids, and those that read the GT classes of the points
GT_FRUSTUM_EDITS = ("gt_support", "gt_holes", "gt_things", "gt_stuff", "gt_stuff_cover")
GT_CLASS_EDITS = ("gt_pure", "stuff_gt", "gt_things", "gt_stuff", "gt_stuff_cover")
#: the recipe every edit trains with: Table 1's ``mix`` with sequence labels, without the token terms
#: (the GT rows it is compared with carry no tokens)
VARIANT, RECIPE = "mix", {"seq_labels": 6, "loss_weights": NO_TOKEN}


def drop_small(instance: np.ndarray, min_points: int) -> np.ndarray:
    """``instance`` with the ids of fewer than ``min_points`` points set to 0 (ids not compacted)."""
    inst = np.asarray(instance, np.int64).copy()
    if len(inst) and min_points > 0:
        inst[(inst > 0) & (np.bincount(inst)[inst] < min_points)] = 0
    return inst


def split_by(instance: np.ndarray, tokens: np.ndarray | None, key: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    """Each segment split by a per-point ``key`` (e.g. the GT class): one new segment per (id, key)
    pair; tokens copied from the parent. Returns compact ids 1..K' and (K', D) tokens."""
    instance = np.asarray(instance, np.int64)
    lab = instance > 0
    pair = np.where(lab, instance * (int(key.max()) + 1 if len(key) else 1) + key, 0)
    u, inv = np.unique(pair[lab], return_inverse=True)
    new = np.zeros(len(instance), np.int64)
    new[lab] = inv.reshape(-1) + 1
    parent = np.zeros(len(u) + 1, np.int64)
    parent[new[lab]] = instance[lab]
    tok = tokens[parent[1:] - 1] if tokens is not None and len(u) else tokens
    return compact_ids(new, tok)


def merge_classes(instance: np.ndarray, tokens: np.ndarray | None, seg_class: np.ndarray,
                  classes=STUFF_IDS) -> tuple[np.ndarray, np.ndarray | None]:
    """Segments whose class (``seg_class[id - 1]``) is one of ``classes`` merged, one per class; the
    merged token is the normalised mean of its members'. Returns compact ids and tokens."""
    instance = np.asarray(instance, np.int64)
    k = int(instance.max()) if len(instance) else 0
    lut = np.arange(k + 1)
    for c in set(int(x) for x in seg_class[:k]) & set(int(x) for x in classes):
        ids = np.flatnonzero(seg_class[:k] == c) + 1
        lut[ids] = ids[0]
    tok = tokens
    if tokens is not None and k:
        tok = tokens[:k].astype(np.float64)
        for root in np.unique(lut[1:]):
            m = tokens[np.flatnonzero(lut[1:] == root)].mean(0)
            tok[root - 1] = m / max(np.linalg.norm(m), 1e-12)
        tok = tok.astype(np.float32)
    return compact_ids(lut[instance], tok)


def add_holes(instance: np.ndarray, tokens: np.ndarray | None, gt: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    """``instance`` plus, for each GT id of ``gt`` (0 = none), its points with instance 0 as one new
    segment after the existing ones (in GT id order); new tokens: the normalised mean of the scan's."""
    instance = np.asarray(instance, np.int64)
    k = int(instance.max()) if len(instance) else 0
    hole = (instance == 0) & (gt > 0)
    u, inv = np.unique(gt[hole], return_inverse=True)
    new = instance.copy()
    new[hole] = k + 1 + inv.reshape(-1)
    tok = tokens
    if tokens is not None and len(u):
        m = tokens[:k].mean(0) if k else np.zeros(tokens.shape[1], np.float32)
        m = m / max(np.linalg.norm(m), 1e-12)
        tok = np.concatenate([tokens[:k], np.repeat(m[None].astype(np.float32), len(u), 0)])
    return compact_ids(new, tok)


def segment_classes(instance: np.ndarray, point_class: np.ndarray) -> np.ndarray:
    """(K,) the class of each segment 1..K given the (N,) class of its points (constant per segment,
    as :func:`sal_lite.evaluate.oracle.semantic_oracle` gives); 0 for an id with no point."""
    instance = np.asarray(instance, np.int64)
    out = np.zeros(int(instance.max()) if len(instance) else 0, np.int64)
    lab = instance > 0
    out[instance[lab] - 1] = point_class[lab]
    return out


def edit_scan(edit: str, instance: np.ndarray, tokens: np.ndarray | None, sem: np.ndarray | None = None,
              gt_frustum: np.ndarray | None = None, encoder=None,
              min_points: int = 10) -> tuple[np.ndarray, np.ndarray | None]:
    """One scan's pseudo-labels (instance (N,), tokens (K, D)) under ``edit`` (:data:`EDITS`); ``sem``:
    the scan's GT learning classes (N,) for the GT edits, ``gt_frustum``: its GT-frustum ids for
    :data:`GT_FRUSTUM_EDITS`, ``encoder``: the token encoder for ``stuff_tokens``."""
    if edit not in EDITS:
        raise ValueError(f"edit must be one of {sorted(EDITS)}, got {edit!r}")
    if edit == "none":
        return instance, tokens
    inst = drop_small(instance, min_points)
    if edit == "gt_support":
        return compact_ids(np.where(inst > 0, gt_frustum, 0), None)
    if edit == "gt_holes":
        return add_holes(inst, tokens, np.asarray(gt_frustum, np.int64))
    if edit in ("gt_things", "gt_stuff", "gt_stuff_cover"):
        take = np.isin(sem, list(THING_IDS if edit == "gt_things" else STUFF_IDS)) & (np.asarray(gt_frustum) > 0)
        take &= (inst > 0) | (edit == "gt_stuff_cover")
        return add_holes(np.where(take, 0, inst), tokens, np.where(take, gt_frustum, 0))
    if edit == "gt_pure":
        return split_by(inst, tokens, np.asarray(sem, np.int64))
    if edit == "stuff_gt":
        from ..evaluate.oracle import semantic_oracle
        return merge_classes(inst, tokens, segment_classes(inst, semantic_oracle(inst, sem)))
    return merge_classes(inst, tokens, token_classes(encoder, tokens, int(inst.max()) if len(inst) else 0))


def token_classes(encoder, tokens: np.ndarray | None, k: int) -> np.ndarray:
    """(k,) learning id of the SemanticKITTI class each of the first ``k`` tokens is nearest (zero-shot)."""
    from ..data.labels import class_name
    from ..tokens.vocab import get_vocabulary
    from ..tokens.zeroshot import classify
    if not k or tokens is None:
        return np.zeros(k, np.int64)
    vocab = get_vocabulary("semantic_kitti")
    ids = {class_name(i): i for i in range(20)}
    return np.array([ids[n] for n in vocab], np.int64)[classify(encoder, tokens[:k], vocab)]


def edit_samples(edit: str, pseudo: list[Sample], gt_frustum: list[Sample] | None = None,
                 min_points: int = 10) -> list[Sample]:
    """:func:`edit_scan` on each pseudo-labelled Sample; the GT edits read each scan's GT from its
    sequence folder (``Sample.sequence``); :data:`GT_FRUSTUM_EDITS` need the same scans with GT-frustum labels."""
    from ..data import load_sequence
    from ..evaluate.oracle import gt_learning
    encoder = None
    if edit == "stuff_tokens":
        from ..tokens import get_encoder
        encoder = get_encoder()
    if edit in GT_FRUSTUM_EDITS:
        same = gt_frustum is not None and len(gt_frustum) == len(pseudo) and all(
            (g.sequence, g.scan_id) == (p.sequence, p.scan_id) for g, p in zip(gt_frustum, pseudo))
        if not same:
            raise ValueError(f"edit {edit!r} needs the GT-frustum Samples of the same scans, in the same order")
    seqs, out = {}, []
    for i, s in enumerate(pseudo):
        sem = None
        if edit in GT_CLASS_EDITS:
            seq = seqs.setdefault(s.sequence, load_sequence(s.sequence))
            sem = gt_learning(seq.frame(s.scan_id, images=False, labels=True).labels, s.scan_id)[0]
        gtf = gt_frustum[i].instance if edit in GT_FRUSTUM_EDITS else None
        inst, tok = edit_scan(edit, s.instance, s.tokens, sem, gtf, encoder, min_points)
        out.append(replace(s, instance=inst, tokens=tok))
    return out


def train_edit(edit: str, out: str | Path, seed: int = 0, streets: tuple | None = None,
               progress: bool = False, threads: int = 1) -> dict:
    """Train :data:`RECIPE` on the classroom data (the sample's 12 training scans + the 16 training
    streets, pseudo-labelled) under ``edit``; checkpoint at ``out``. ``threads``: torch CPU threads (1,
    as Table 1's trainings; results depend on it). Returns wall seconds, steps and scans."""
    import torch
    from ..data import samples
    from ..model.data import load_samples, load_street
    from ..model.train import train
    streets = scale_streets() if streets is None else streets

    def load(labels):
        data = load_samples(samples.kitti_sequence(), labels,
                            samples.pseudo_root() if labels == "pseudo" else None, limit=TRAIN_IDS)
        for st in streets:
            data += load_street(st, labels)
        return data
    preset = variant_preset(VARIANT, epochs=SCALE_EPOCHS, seed=seed)
    preset = replace(preset, train=replace(preset.train, **RECIPE))
    data = edit_samples(edit, load("pseudo"), load("gt-frustum") if edit in GT_FRUSTUM_EDITS else None,
                        preset.train.min_target_points)
    torch.set_num_threads(threads)
    t0 = time.perf_counter()
    rows = train(preset, data, out, progress=progress)
    return {"wall_s": round(time.perf_counter() - t0, 1), "steps": len(rows), "scans": len(data)}

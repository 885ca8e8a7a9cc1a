"""Training samples for the SAL model from pseudo-label or GT files (paper §3.4, App. A.2).

A :class:`Sample` is one scan with per-point instance ids (0 = unlabelled, 1..K) and, for
pseudo-labels, one CLIP token per instance. Sources:

* ``gt``: every GT instance is a target — things by (semantic class, instance id), stuff as
  one class-agnostic segment per stuff class; learning class 0 is unlabelled. No tokens.
* ``gt-frustum``: the same GT, kept only on points that project into a camera (the rest
  unlabelled, ``partial``): the oracle for training with partial labels — perfect pseudo-labels.
* ``pseudo``: ``<labels_root>/sequences/XX/pseudo/NNNNNN.npz`` written by the label engine
  (``instance`` (N,) int32, ``tokens`` (K, D) float32, ``version`` 1, ``settings`` json).

Pseudo-label files are read with :mod:`sal_lite.lidar.pseudo_io` (the label engine's format);
model predictions are written in the same format so the same evaluation code reads both.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..data import THING_IDS, frustum_mask, load_sequence, to_learning
from ..lidar.pseudo_io import read_pseudo


LABELS = ("gt", "pseudo", "gt-frustum")


@dataclass
class Sample:
    """points (N, 4) float32 lidar frame (x, y, z metres, remission); instance (N,) int64,
    0 = unlabelled, ids 1..K; tokens (K, D) float32 unit rows (row i-1 = instance i) or None;
    partial: labels cover only part of the cloud (FrankenFrustum applies); pose (4, 4) lidar -> world
    or None; sequence: the scan's sequence folder ("" if unknown) — both for sequence labels
    (:mod:`sal_lite.model.propagate`)."""

    points: np.ndarray
    instance: np.ndarray
    tokens: np.ndarray | None
    scan_id: str = ""
    partial: bool = False
    pose: np.ndarray | None = None
    sequence: str = ""


def compact_ids(instance: np.ndarray, tokens: np.ndarray | None) -> tuple[np.ndarray, np.ndarray | None]:
    """Renumber ids > 0 to 1..K in increasing order of old id; reorder token rows to match."""
    instance = np.asarray(instance, np.int64)
    old = np.unique(instance[instance > 0])
    lut = np.zeros(int(old.max()) + 1 if len(old) else 1, np.int64)
    lut[old] = np.arange(1, len(old) + 1)
    new = np.where(instance > 0, lut[np.clip(instance, 0, len(lut) - 1)], 0)
    return new, (tokens[old - 1] if tokens is not None else None)


def gt_instances(labels: np.ndarray, source: str = "labels") -> np.ndarray:
    """SemanticKITTI uint32 labels (N,) -> (N,) int64 class-agnostic segment ids 1..K
    (0 = learning class 0, ignored): things by (class, instance id), stuff one per class."""
    labels = np.asarray(labels, np.uint32)
    sem = to_learning(labels & 0xFFFF, source)
    inst = (labels >> 16).astype(np.int64)
    thing = np.isin(sem, list(THING_IDS))
    key = sem * (1 << 20) + np.where(thing, inst + 1, 0)                  # unique per segment
    key = np.where(sem == 0, 0, key + 1)                                  # 0 = ignore
    return compact_ids(key, None)[0]


def load_street(street: str | Path, labels: str = "gt") -> list[Sample]:
    """Every scan of a rendered street folder (``data/sequences/00`` + ``pseudo/``, the layout
    :mod:`sal_lite.experiments.streets` builds) as Samples."""
    street = Path(street)
    return load_samples(street / "data", labels, street / "pseudo" if labels == "pseudo" else None)


def sequence_dirs(data: str | Path) -> list[Path]:
    """``data`` is a sequence folder (has velodyne/) or a root with ``sequences/XX``."""
    data = Path(data)
    if data.exists() and not data.is_dir():
        raise NotADirectoryError(f"--data {data}: expected a sequence folder or a dataset root, got a file")
    if (data / "velodyne").is_dir():
        return [data]
    seqs = sorted(p for p in (data / "sequences").glob("*") if (p / "velodyne").is_dir())
    if not seqs:
        raise FileNotFoundError(f"{data}: neither a sequence folder (velodyne/) nor a root with sequences/XX/velodyne")
    return seqs


def load_samples(data: str | Path, labels: str = "gt", labels_root: str | Path | None = None,
                 limit: int | None = None) -> list[Sample]:
    """All scans of ``data`` as Samples. labels: one of :data:`LABELS` ("pseudo" is read from
    ``<labels_root or data>/sequences/XX/pseudo``, or ``<seq>/pseudo`` for a sequence folder)."""
    if labels not in LABELS:
        raise ValueError(f"labels must be one of {LABELS}, got {labels!r}")
    out = []
    for seq_dir in sequence_dirs(data):
        seq = load_sequence(seq_dir)
        if labels == "gt-frustum":
            from ..data.checks import require_cameras
            require_cameras(seq, "--labels gt-frustum keeps the labels inside the camera frustum")
        lab_dir = seq_dir / "pseudo" if labels_root is None else Path(labels_root) / "sequences" / seq_dir.name / "pseudo"
        for sid in seq.scan_ids[:limit]:
            out.append(_load_one(seq, sid, labels, lab_dir))
    if not out:
        raise FileNotFoundError(f"{data}: expected scans velodyne/NNNNNN.bin, got none")
    return out


def _load_one(seq, sid: str, labels: str, lab_dir: Path) -> Sample:
    from ..data.checks import load_frame
    fr = load_frame(seq, sid, images=False, labels=labels != "pseudo")
    if labels != "pseudo":
        if fr.labels is None:
            raise FileNotFoundError(f"{seq.root / 'labels' / (sid + '.label')}: GT labels requested but missing")
        inst = gt_instances(fr.labels, f"{seq.root}/labels/{sid}.label")
        if labels == "gt":
            return Sample(fr.points, inst, None, sid, False, fr.pose, str(seq.root))
        inst, _ = compact_ids(np.where(frustum_mask(fr), inst, 0), None)
        return Sample(fr.points, inst, None, sid, True, fr.pose, str(seq.root))
    path = lab_dir / f"{sid}.npz"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: pseudo-label file missing for scan {sid}")
    inst, tok, _ = read_pseudo(path, len(fr.points))
    tok = tok / np.maximum(np.linalg.norm(tok, axis=1, keepdims=True), 1e-12)
    return Sample(fr.points, inst.astype(np.int64), tok.astype(np.float32), sid, True, fr.pose, str(seq.root))

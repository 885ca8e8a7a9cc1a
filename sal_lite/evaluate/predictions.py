"""Prediction files in SemanticKITTI format, so the official evaluator can score them too.

Pipeline stage: evaluation (docs/design.md §4, file formats). One file per scan,
``sequences/XX/predictions/NNNNNN.label``: (N,) uint32 ``(inst << 16) | sem`` with
**original** label ids (10 car, 40 road, ...), as the SemanticKITTI panoptic
evaluator (semantic-kitti-api ``evaluate_panoptic.py``) reads them. Inside sal_lite
predictions are learning ids 0..19; these functions convert both ways.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..data.kitti import read_label, write_label
from ..data.labels import decode_labels, encode_labels, from_learning, to_learning

PREDICTIONS_DIR = "predictions"


def prediction_path(seq_root: str | Path, scan_id: str, folder: str | Path | None = None) -> Path:
    """``seq_root/predictions/<scan_id>.label`` (or ``folder/<scan_id>.label`` when given)."""
    base = Path(folder) if folder is not None else Path(seq_root) / PREDICTIONS_DIR
    return base / f"{scan_id}.label"


def check_unique_instances(sem: np.ndarray, inst: np.ndarray, scan: str) -> None:
    """Raise if a non-zero instance id carries more than one class in one scan."""
    m = inst > 0
    pairs = np.unique(np.stack([inst[m], sem[m]]), axis=1)     # (2, K) distinct (inst, sem)
    ids, count = np.unique(pairs[0], return_counts=True)
    if (count > 1).any():
        raise ValueError(f"scan {scan!r}: instance ids {ids[count > 1][:10].tolist()} carry "
                         f"more than one class; expected each non-zero id to be one segment")


def write_predictions(seq_root: str | Path, scan_id: str, sem_learning: np.ndarray,
                      inst: np.ndarray, folder: str | Path | None = None) -> Path:
    """Write one scan's prediction as a SemanticKITTI ``.label`` file.

    sem_learning: (N,) int learning ids 0..19; inst: (N,) int instance ids in [0, 65535]
    (0 = none / stuff), each non-zero id belonging to one class only.
    Returns the written path (atomic write).
    """
    sem = np.asarray(sem_learning)
    inst = np.asarray(inst)
    if sem.ndim != 1 or sem.shape != inst.shape:
        raise ValueError(f"scan {scan_id!r}: sem {sem.shape} and inst {inst.shape} must be equal (N,)")
    check_unique_instances(sem, inst, scan_id)
    path = prediction_path(seq_root, scan_id, folder)
    try:
        labels = encode_labels(from_learning(sem), inst)
    except ValueError as e:
        raise ValueError(f"{path}: {e}") from e
    return write_label(path, labels)


def read_predictions(seq_root: str | Path, scan_id: str, n_points: int,
                     folder: str | Path | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Read one scan's prediction: ((N,) int64 learning ids, (N,) int64 instance ids).

    Errors name the scan and file: missing file, a count other than ``n_points``, or a
    label id outside the SemanticKITTI learning map.
    """
    path = prediction_path(seq_root, scan_id, folder)
    if not path.is_file():
        raise FileNotFoundError(f"scan {scan_id!r}: prediction file {path} not found "
                                f"(expected one .label per scan with {n_points} labels)")
    labels = read_label(path, n_points)
    sem, inst = decode_labels(labels)
    return to_learning(sem, f"scan {scan_id!r} ({path})"), inst.astype(np.int64)

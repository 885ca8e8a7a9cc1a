"""Label sources: anything that gives a scan's instances and their CLIP tokens.

A label source is a function ``frame -> (instance (N,) int 0..K, tokens (K, D) float32)``.
:func:`label_source` makes one from a folder of pseudo-label / prediction ``NNNNNN.npz``
files (:mod:`sal_lite.lidar.pseudo_io`), a SAL checkpoint (``.pt``) or a callable; every
consumer (zero-shot evaluation, the demo, the reproduction, the prompt command) asks here.
"""
from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Callable

import numpy as np

LabelFn = Callable[[object], tuple[np.ndarray, np.ndarray]]


def cached(fn: LabelFn) -> LabelFn:
    """Memoise a label source by scan (one prediction per scan serves many evaluations). The key is
    the scan id *and* a digest of its points: scans of two sequences share ids (``000000``), and a
    prediction must never be served for another sequence's scan."""
    store: dict[tuple, tuple] = {}

    def source(frame):
        pts = np.ascontiguousarray(frame.points)
        key = (frame.scan_id, pts.shape, hashlib.blake2b(pts.tobytes(), digest_size=16).hexdigest())
        if key not in store:
            store[key] = fn(frame)
        return store[key]
    source.store = store
    return source


def checkpoint_source(ckpt: str | Path, encoder=None, token_head: str = "final") -> LabelFn:
    """Cached label source of a SAL checkpoint. With ``encoder`` its token size must be the
    encoder's (ValueError naming both); without, tokens are unchecked (a GT-trained model has
    token size 0: class-agnostic evaluation only). ``token_head``: :data:`~sal_lite.model.infer.TOKEN_HEADS`."""
    from .infer import load_model, predict_points
    if not Path(ckpt).is_file():
        raise FileNotFoundError(f"checkpoint {ckpt}: not found")
    if encoder is None:
        model, _ = load_model(ckpt, token_head=token_head)
    else:
        try:
            model, _ = load_model(ckpt, token_dim=encoder.dim, token_head=token_head)
        except ValueError as e:
            if "token_dim" not in str(e):                  # not a token-size mismatch
                raise
            raise ValueError(f"{e}; the text encoder {encoder.name!r} embeds D = {encoder.dim} "
                             f"(use the CLIP backend the model was trained with)") from e
    return cached(lambda frame: predict_points(model, frame.points))


def folder_source(folder: str | Path) -> LabelFn:
    """Label source of a folder of ``NNNNNN.npz`` pseudo-label / prediction files."""
    from ..lidar.pseudo_io import read_pseudo
    folder = Path(folder)
    if not folder.is_dir():
        raise FileNotFoundError(f"label source {folder}: not a folder of NNNNNN.npz files")

    def load(frame):
        return read_pseudo(folder / f"{frame.scan_id}.npz", len(frame.points))[:2]
    return load


def label_source(source: str | Path | LabelFn, encoder=None) -> LabelFn:
    """A label source from a folder of ``.npz`` files, a ``.pt`` checkpoint (token size
    checked against ``encoder`` if given) or a callable (returned as is)."""
    if callable(source):
        return source
    path = Path(source)
    if path.suffix == ".pt":
        return checkpoint_source(path, encoder)
    return folder_source(path)

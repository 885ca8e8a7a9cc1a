"""The pseudo-label file format (output of the pseudo-label engine, paper Alg. 1).

One compressed ``.npz`` per scan at ``<out>/sequences/XX/pseudo/NNNNNN.npz``:

=============  ==================  ==================================================
key            dtype / shape       meaning
=============  ==================  ==================================================
``instance``   int32 (N,)          per-point instance id; 0 = unlabelled; ids 1..K are
                                   contiguous (every id in 1..K has >= 1 point)
``tokens``     float32 (K, D)      CLIP image token of each instance: row i-1 = id i
``version``    int64 ()            format version, currently :data:`FORMAT_VERSION` = 1
``settings``   str ()              JSON: backends, refine mode, thresholds, seed,
                                   per-camera statistics (no timings: they go to
                                   ``<out>/logs/pseudo_label_timings.jsonl``)
=============  ==================  ==================================================

N equals the number of points of the scan's ``velodyne/NNNNNN.bin``; K may be 0
(``tokens`` then has shape (0, D)). No class labels are ever stored (paper §3.2).
Files are written atomically (:func:`sal_lite.utils.atomic_write`), so a file that
exists is complete; :func:`read_pseudo` still validates everything it reads. The zip
entries carry a fixed date (:data:`ZIP_DATE`), so the same arrays and settings give the same
bytes; files of older versions (timings in the settings, real entry dates) read the same.
"""
from __future__ import annotations

import json
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from ..utils import atomic_write

FORMAT_VERSION = 1
ZIP_DATE = (1980, 1, 1, 0, 0, 0)       # every zip entry's date: output bytes depend on content only
KEYS = ("instance", "tokens", "version", "settings")


def pseudo_path(out: str | Path, sequence: str, scan_id: str) -> Path:
    """``<out>/sequences/<sequence>/pseudo/<scan_id>.npz``."""
    return Path(out) / "sequences" / sequence / "pseudo" / f"{scan_id}.npz"


def validate_pseudo(instance: np.ndarray, tokens: np.ndarray, where: str,
                    n_points: int | None = None) -> None:
    """Raise ``ValueError`` naming ``where`` unless (instance, tokens) obey the format."""
    if instance.ndim != 1 or not np.issubdtype(instance.dtype, np.integer):
        raise ValueError(f"{where}: instance must be (N,) integer, got {instance.shape} {instance.dtype}")
    if n_points is not None and len(instance) != n_points:
        raise ValueError(f"{where}: instance has {len(instance)} entries, expected {n_points} "
                         f"(one per point of the scan)")
    if tokens.ndim != 2:
        raise ValueError(f"{where}: tokens must be (K, D), got shape {tokens.shape}")
    if len(instance) and instance.min() < 0:
        raise ValueError(f"{where}: negative instance id {int(instance.min())} (0 = unlabelled, ids >= 1)")
    present = np.unique(instance[instance > 0])
    k = len(present)
    if k and present[-1] != k:
        missing = sorted(set(range(1, int(present[-1]) + 1)) - set(present.tolist()))[:5]
        raise ValueError(f"{where}: instance ids are not contiguous 1..K: max id {int(present[-1])} "
                         f"but {k} distinct ids (missing e.g. {missing})")
    if len(tokens) != k:
        raise ValueError(f"{where}: tokens has {len(tokens)} rows, expected K = {k} (one per instance)")
    if not np.isfinite(tokens).all():
        raise ValueError(f"{where}: tokens contain NaN or inf")


def write_pseudo(path: str | Path, instance: np.ndarray, tokens: np.ndarray,
                 settings: dict[str, Any]) -> Path:
    """Validate and write one pseudo-label file atomically; returns the path.

    instance: (N,) int, 0 = unlabelled, ids 1..K contiguous. tokens: (K, D) float.
    settings: JSON-serialisable dict (backends, thresholds, seed), stored with sorted keys.
    The file is an ``.npz`` (zip of ``.npy``, deflated) that :func:`numpy.load` reads.
    """
    path = Path(path)
    instance = np.asarray(instance)
    tokens = np.asarray(tokens, np.float32)
    validate_pseudo(instance, tokens, str(path))
    text = json.dumps(settings, sort_keys=True, default=_json_default)

    arrays = {"instance": instance.astype(np.int32), "tokens": tokens,
              "version": np.int64(FORMAT_VERSION), "settings": np.array(text)}

    def _write(tmp: str) -> None:
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
            for key, arr in arrays.items():
                info = zipfile.ZipInfo(f"{key}.npy", date_time=ZIP_DATE)
                info.compress_type = zipfile.ZIP_DEFLATED
                with z.open(info, "w", force_zip64=True) as f:
                    np.lib.format.write_array(f, np.asanyarray(arr), allow_pickle=False)
    return atomic_write(path, _write)


def read_pseudo(path: str | Path, n_points: int | None = None
                ) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """Read and validate a pseudo-label file -> (instance (N,) int32, tokens (K, D) float32, settings).

    ``n_points`` (the scan's point count) is checked when given. Any problem (missing
    key, truncated zip, wrong version, wrong length, non-contiguous ids, token rows
    != K) raises ``ValueError`` naming the file.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: pseudo-label file not found")
    instance, tokens, version, text = _read_arrays(path)
    if version != FORMAT_VERSION:
        raise ValueError(f"{path}: format version {version}, this reader understands {FORMAT_VERSION}")
    if instance.dtype != np.int32 or tokens.dtype != np.float32:
        raise ValueError(f"{path}: dtypes instance {instance.dtype} / tokens {tokens.dtype}, "
                         f"expected int32 / float32")
    validate_pseudo(instance, tokens, str(path), n_points)
    try:
        settings = json.loads(text)
    except json.JSONDecodeError as e:
        raise ValueError(f"{path}: settings is not valid JSON: {e}") from e
    return instance, tokens, settings


def _read_arrays(path: Path) -> tuple[np.ndarray, np.ndarray, int, str]:
    """(instance, tokens, version, settings text) of a pseudo-label file; ValueError naming
    the file for a missing key, a truncated / non-zip file, object (pickled) arrays, or a
    ``version`` / ``settings`` that is not a single value."""
    try:
        z = np.load(path, allow_pickle=False)
    except (zipfile.BadZipFile, OSError, EOFError, ValueError) as e:
        raise ValueError(f"{path}: not a readable .npz (truncated or corrupt): {_short(e)}") from None
    with z:
        missing = [k for k in KEYS if k not in z.files]
        if missing:
            raise ValueError(f"{path}: missing keys {missing} (has {sorted(z.files)})")
        try:
            instance, tokens, version, settings = (z[k] for k in KEYS)
        except (zipfile.BadZipFile, OSError, EOFError, ValueError) as e:
            raise ValueError(f"{path}: not a readable .npz (truncated, corrupt or pickled "
                             f"arrays): {_short(e)}") from None
    if version.shape != () or settings.shape != () or not np.issubdtype(version.dtype, np.integer):
        raise ValueError(f"{path}: expected a scalar integer 'version' and a scalar 'settings' string, "
                         f"got shapes {version.shape} / {settings.shape}")
    return instance, tokens, int(version), str(settings)


def _short(e: Exception) -> str:
    """An exception's message up to its first full stop (the numpy / zipfile reason)."""
    return " ".join(str(e).split()).split(". ")[0] or type(e).__name__


def _json_default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"settings value of type {type(o).__name__} is not JSON-serialisable")

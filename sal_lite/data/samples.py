"""Where the shipped artefacts are: package assets, the ``data_samples/`` folder, the sample's split.

The one module that locates files relative to the installed package; everything else asks it.

* **assets** (LiteCLIP weights, the two shipped SAL checkpoints, the Table 1 result file) are
  package data: :func:`asset` finds them through :mod:`importlib.resources`, so an installed
  (non-editable) ``sal_lite`` finds them too.
* **data samples** (``data_samples/``, ~31 MB): :func:`samples_root` looks in
  ``$SAL_DATA_SAMPLES``, then next to the package (a source checkout), then inside the installed
  package (``sal_lite/data_samples``: ``setup.py`` copies the folder into every built wheel, so
  ``pip install .`` ships them), then in the current folder and its parents; a user can always pass
  a path instead.
* **the split** of the 16-scan KITTI-like sample (``data_samples/kitti/README.md``): scans
  000000-000011 train, 000012-000015 validation.

Nothing here writes; writing into the package happens only where a command is asked to
(``partial-labels --ship``).
"""
from __future__ import annotations

import os
from importlib import resources
from pathlib import Path

ENV = "SAL_DATA_SAMPLES"
TRAIN_SCANS: tuple[str, ...] = tuple(f"{i:06d}" for i in range(12))        # 000000-000011
VAL_SCANS: tuple[str, ...] = tuple(f"{i:06d}" for i in range(12, 16))      # 000012-000015
#: shipped SAL checkpoints (sal_lite/assets): name -> file
CHECKPOINTS = {"pseudo": "sal_classroom_pseudo.pt", "gt": "sal_classroom_gt.pt"}
#: shipped result files (sal_lite/assets): Table 1 + seeds + the probe, Table 2
TABLE1_FILE = "table1_classroom.json"
TABLE2_FILE = "table2_classroom.json"


def assets_dir() -> Path:
    """The package's ``assets`` folder (package data)."""
    return Path(str(resources.files("sal_lite") / "assets"))


def asset(name: str, must_exist: bool = True) -> Path:
    """``sal_lite/assets/<name>``; FileNotFoundError if absent and ``must_exist``."""
    path = assets_dir() / name
    if must_exist and not path.is_file():
        raise FileNotFoundError(f"shipped asset {path}: not found (is sal_lite installed with its package data?)")
    return path


def checkpoint(which: str = "pseudo") -> Path:
    """A shipped SAL checkpoint: ``"pseudo"`` (Table 1 ``mix``) or ``"gt"``; the path even if absent."""
    if which not in CHECKPOINTS:
        raise ValueError(f"shipped checkpoint must be one of {sorted(CHECKPOINTS)}, got {which!r}")
    return asset(CHECKPOINTS[which], must_exist=False)


def installed_samples() -> Path:
    """``sal_lite/data_samples``: where a built wheel carries the samples (``setup.py``); absent in a checkout."""
    return Path(str(resources.files("sal_lite") / "data_samples"))


def _candidates() -> list[Path]:
    out = [Path(os.environ[ENV])] if os.environ.get(ENV) else []
    out.append(Path(__file__).resolve().parents[2] / "data_samples")      # source checkout
    out.append(installed_samples())                                       # wheel: package data
    cwd = Path.cwd().resolve()
    out += [d / "data_samples" for d in (cwd, *cwd.parents)]
    return out


def samples_root(root: str | Path | None = None) -> Path:
    """The ``data_samples`` folder: ``root`` if given, else the first that exists of
    ``$SAL_DATA_SAMPLES``, ``<checkout>/data_samples``, the installed package's
    ``sal_lite/data_samples``, ``./data_samples`` and the parents'."""
    if root is not None:
        if not Path(root).is_dir():
            raise FileNotFoundError(f"data samples folder {root}: not a directory")
        return Path(root)
    for c in _candidates():
        if (c / "kitti").is_dir():
            return c
    if os.environ.get(ENV):
        raise FileNotFoundError(f"${ENV}={os.environ[ENV]}: no kitti/ sample folder there")
    raise FileNotFoundError("data_samples/ not found next to the sal_lite package, inside it (a wheel built by "
                            "`pip install .` carries it), in the current folder or its parents; set "
                            f"${ENV} to the folder (it holds kitti/, nuscenes/, pseudo/)")


def kitti_sequence(root: str | Path | None = None) -> Path:
    """``data_samples/kitti/sequences/00``: the 16-scan KITTI-like sample."""
    return samples_root(root) / "kitti" / "sequences" / "00"


def pseudo_root(root: str | Path | None = None) -> Path:
    """``data_samples/pseudo/kitti``: the shipped pseudo-labels (``labels_root`` of ``load_samples``)."""
    return samples_root(root) / "pseudo" / "kitti"


def pseudo_dir(root: str | Path | None = None) -> Path:
    """The folder of the shipped per-scan pseudo-label ``.npz`` files."""
    return pseudo_root(root) / "sequences" / "00" / "pseudo"


def real_kitti_scan() -> Path:
    """A real KITTI scan beside the project (``../shared/real`` of the checkout), if a user has
    one; the path may not exist."""
    try:
        base = samples_root().resolve().parents[1]
    except FileNotFoundError:
        base = Path.cwd().parent
    return base / "shared" / "real" / "kitti_raw_scans" / "000000.bin"


def val_frames(seq_dir: str | Path | None = None):
    """The validation scans (000012-000015) of the sample, with GT, without images."""
    from .kitti import load_sequence
    seq = load_sequence(seq_dir or kitti_sequence())
    return [seq.frame(sid, images=False, labels=True) for sid in VAL_SCANS]


def train_frames(seq_dir: str | Path | None = None):
    """The training scans (the first 12) of the sample, with GT, without images."""
    from .kitti import load_sequence
    seq = load_sequence(seq_dir or kitti_sequence())
    return [seq.frame(sid, images=False, labels=True) for sid in TRAIN_SCANS]

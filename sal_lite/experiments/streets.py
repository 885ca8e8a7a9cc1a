"""Rendered streets for the classroom experiments at scale: more training scans than the sample holds.

The shipped sample (``data_samples/kitti``, seed 0) has 12 training scans of one street; the SAL
model trained on them underfits what it never sees (``docs/research_log.md``). Here every
experiment that trains can add streets rendered with their own seeds, KITTI-like rig, the
sample's realism knobs, and pseudo-labelled by the label engine (classroom preset, the default
LiteSAM + LiteCLIP backends, the same code as ``python -m sal_lite pseudo-label``). Nothing is
committed: a street is built once into ``<root>/street<seed>`` (render, then pseudo-labels) and
reused while its ``street.json`` matches; a half-built street is never reused (the marker is
written last, after an atomic rename of the folder).

Seeds (disjoint from the sample, seed 0, from LiteCLIP's 10 000-10 029 and 20 000+, LiteSAM's
30 000-30 047, the bars' 40 000+, 45 000-45 005, 51 234, 52 000-52 001, 61 234, 70 001, 83 117,
90 001-90 004, and from the tests' small seeds): training 60 000-60 015 (Table 2's ``bigtrain`` adds
60 016-60 031, :mod:`.scaling`), validation 62 000-62 001; 31 415, 77 001 and 88 001 are never-tuned
check streets (``table2 --fresh``).
"""
from __future__ import annotations

import json
import shutil
from pathlib import Path

TRAIN_STREETS = tuple(range(60000, 60016))   # 16 streets x 12 scans = 192 extra training scans
VAL_STREETS = (62000, 62001)                # 2 validation streets
SCANS_PER_STREET = 12
VAL_SCAN_IDS = ("000000", "000004", "000008", "000011")   # 4 spread-out scans of each validation street
DEFAULT_ROOT = Path("out/streets")


#: realism knobs of data_samples/kitti (its README), over the synth "samples" preset
SYNTH_KNOBS = dict(calib_rot_deg=0.3, calib_trans_m=0.02, ego_speed_mps=10.0, range_noise_m=0.02, dropout=0.05)


def street_knobs() -> dict:
    """Render knobs of the shipped sample (its README) for the KITTI-like rig."""
    from ..data.synth.render import PRESETS
    return dict(PRESETS["samples"], **SYNTH_KNOBS, azimuth_steps=None, scan_interval_s=0.5, image_scale=1.0,
                shadows=True)


def _marker(seed: int, n_scans: int, clip: str | Path | None = None) -> dict:
    from ..data.synth.render import GENERATOR_VERSION
    m = {"seed": int(seed), "n_scans": int(n_scans), "rig": "kitti", "generator": GENERATOR_VERSION,
         "knobs": street_knobs(), "labels": "pseudo-label --preset classroom (default backends)"}
    return m | ({"clip_checkpoint": str(clip)} if clip else {})


def street(seed: int, root: str | Path = DEFAULT_ROOT, n_scans: int = SCANS_PER_STREET,
           clip: str | Path | None = None) -> Path:
    """``<root>/street<seed>`` with ``data/sequences/00`` (scans, GT, images) and
    ``pseudo/sequences/00/pseudo/*.npz``; built unless a complete one with the same settings exists.
    ``clip``: a LiteCLIP checkpoint for the tokens (default: the shipped one)."""
    from ..data.synth.sequence import generate_sequence
    from ..lidar.engine import get_config
    from ..lidar.runner import run_dataset
    root = Path(root)
    final, want = root / f"street{int(seed)}", _marker(seed, n_scans, clip)
    done = final / "street.json"
    if done.is_file() and json.loads(done.read_text()) == json.loads(json.dumps(want)):
        return final
    tmp = root / f".street{int(seed)}.partial"
    shutil.rmtree(tmp, ignore_errors=True)
    seq = generate_sequence(tmp / "data", rig="kitti", n_scans=n_scans, seed=int(seed), **street_knobs())
    run_dataset(seq, tmp / "pseudo", get_config("classroom", clip_checkpoint=str(clip) if clip else None),
                progress=False)
    shutil.rmtree(final, ignore_errors=True)
    tmp.rename(final)
    (final / "street.json").write_text(json.dumps(want, indent=1))
    return final


def streets(seeds, root: str | Path = DEFAULT_ROOT, n_scans: int = SCANS_PER_STREET, progress: bool = True,
            clip: str | Path | None = None) -> list[Path]:
    """Build (or reuse) several streets; returns their folders in ``seeds`` order."""
    from tqdm import tqdm
    return [street(s, root, n_scans, clip) for s in tqdm(list(seeds), desc="streets", unit="street",
                                                         disable=not progress)]


def sequence_of(street_dir: Path) -> Path:
    return Path(street_dir) / "data" / "sequences" / "00"


def pseudo_root_of(street_dir: Path) -> Path:
    return Path(street_dir) / "pseudo"


def pseudo_dir_of(street_dir: Path) -> Path:
    """The folder of the street's ``NNNNNN.npz`` pseudo-label files."""
    return pseudo_root_of(street_dir) / "sequences" / "00" / "pseudo"


def val_street_frames(root: str | Path = DEFAULT_ROOT, seeds=VAL_STREETS, build: bool = True):
    """Frames (GT, no images) of :data:`VAL_SCAN_IDS` of each validation street, named
    ``<seed>_<scan>`` (label sources cache by scan id; per-scan tables stay unambiguous)."""
    from dataclasses import replace

    from ..data import load_sequence
    out = []
    for s in seeds:
        d = street(s, root) if build else Path(root) / f"street{s}"
        seq = load_sequence(sequence_of(d))
        for sid in VAL_SCAN_IDS:
            out.append(replace(seq.frame(sid, images=False, labels=True), scan_id=f"{s}_{sid}"))
    return out

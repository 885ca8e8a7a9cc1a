"""``python -m sal_lite synth``: write a synthetic SemanticKITTI-layout sequence (docs/design.md §5).

Thin wrapper over :func:`sal_lite.data.synth.generate_sequence`. Example (the shipped sample)::

    python -m sal_lite synth --rig kitti --scans 16 --seed 0 --out data_samples/kitti --preset samples
"""
from __future__ import annotations

import argparse
import time

from .render import PRESETS
from .rigs import RIGS
from ...utils import claim_out_dir, positive_int


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.description = ("Render a procedural street with a KITTI-like (64-beam lidar + front camera) or "
                     "nuScenes-like (32-beam lidar + 6 cameras) rig and write OUT/sequences/00 in "
                     "SemanticKITTI layout, with per-pixel 2D ground truth and per-scan metadata. "
                     "Realism knobs default to --preset; any flag given overrides it.")
    p.add_argument("--rig", choices=sorted(RIGS), default="kitti", help="sensor rig")
    p.add_argument("--scans", type=positive_int, default=4, help="number of scans (consecutive, see --interval)")
    p.add_argument("--seed", type=int, default=0, help="street / noise seed; same seed -> identical files")
    p.add_argument("--out", required=True, help="output folder (gets sequences/00/); refused if it holds other files, "
                                                "or synth output made with other flags")
    p.add_argument("--overwrite", action="store_true",
                   help="write into an --out that holds other files (files of the same names are replaced, others kept)")
    p.add_argument("--preset", choices=sorted(PRESETS), default="samples",
                   help="realism settings: 'samples' = the shipped data_samples (0.3 deg, 2 cm, rolling shutter, "
                        "2 cm noise, 5 %% dropout), 'ideal' = no error, no noise, no rolling shutter")
    g = p.add_argument_group("realism knobs (recorded in meta/NNNNNN.json; default: from --preset)")
    g.add_argument("--calib-rot-deg", type=float, help="rotation error of the written camera-lidar calibration, deg")
    g.add_argument("--calib-trans-m", type=float, help="translation error of the calibration, metres")
    g.add_argument("--rolling-shutter", choices=("on", "off"),
                   help="on: points time-stamped across the sweep; off: whole sweep cast from one pose")
    g.add_argument("--ego-speed", type=float, help="ego speed, m/s")
    g.add_argument("--range-noise", type=float, help="Gaussian range noise sigma, metres")
    g.add_argument("--dropout", type=float, help="fraction of lidar rays randomly lost")
    g.add_argument("--azimuth-steps", type=int, default=None, help="lidar columns per revolution (default 1024)")
    g.add_argument("--interval", type=float, default=0.5, help="time between written scans, seconds")
    g.add_argument("--image-scale", type=float, default=1.0, help="scale of the images (and intrinsics)")
    g.add_argument("--no-shadows", action="store_true", help="skip the shadow rays")


def knobs_from_args(args: argparse.Namespace) -> dict:
    """The keyword arguments of ``render_frame_gt``: the preset, overridden by the flags given."""
    knobs = dict(PRESETS[args.preset])
    for flag, key in (("calib_rot_deg", "calib_rot_deg"), ("calib_trans_m", "calib_trans_m"),
                      ("ego_speed", "ego_speed_mps"), ("range_noise", "range_noise_m"), ("dropout", "dropout")):
        if getattr(args, flag) is not None:
            knobs[key] = getattr(args, flag)
    if args.rolling_shutter is not None:
        knobs["rolling_shutter"] = args.rolling_shutter == "on"
    knobs.update(azimuth_steps=args.azimuth_steps, scan_interval_s=args.interval,
                 image_scale=args.image_scale, shadows=not args.no_shadows)
    return knobs


def run(args: argparse.Namespace) -> int:
    from .sequence import generate_sequence
    knobs = knobs_from_args(args)
    claim_out_dir(args.out, "synth", args.overwrite,                # before rendering
                  settings={"rig": args.rig, "scans": args.scans, "seed": args.seed, **knobs})
    t0 = time.perf_counter()
    root = generate_sequence(args.out, rig=args.rig, n_scans=args.scans, seed=args.seed, progress=True, **knobs)
    print(f"wrote {args.scans} {args.rig} scan(s) to {root} in {time.perf_counter() - t0:.1f} s")
    return 0

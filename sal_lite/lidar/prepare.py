"""The frame the engine labels: motion compensation, then the calibration refinement (ours; issue #40).

Both are off in the paper preset (``EngineConfig.deskew``, ``EngineConfig.calib_refine``); both need the
scan's sequence (its poses and times, its other scans), so :func:`sal_lite.lidar.engine.pseudo_label_scan`
asks for it when either is on. Point order and count never change: the labels stay the scan's.
"""
from __future__ import annotations

import logging

log = logging.getLogger(__name__)


def deskewed(frame, seq, config, cache: dict):
    """The frame motion-compensated to the camera instant when ``config.deskew``
    (:mod:`sal_lite.lidar.motion`); a sequence without poses or times is warned about once per ``cache``."""
    if not config.deskew:
        return frame
    from .motion import deskew, ego_velocity
    v = ego_velocity(seq, frame.scan_id)
    warned = cache.setdefault("deskew_warned", set())
    if v is None and str(seq.root) not in warned:
        warned.add(str(seq.root))
        log.warning("%s: deskew is on, but the sequence has no poses.txt with times (times.txt or meta t_ref_s) "
                    "for every scan: its sweeps are not motion-compensated", seq.root)
    return deskew(frame, v)


def sequence_calibration(seq, config, cache: dict) -> dict:
    """The per-camera rotation corrections of a sequence (``config.calib_refine``; {} for "none"), computed
    once per ``cache`` (the runner keeps one per worker) from all its scans, motion-compensated first when
    ``config.deskew`` (:func:`sal_lite.lidar.calibration.refine_sequence`): every shard and worker of a run
    applies the same correction."""
    if config.calib_refine == "none":
        return {}
    calib = cache.setdefault("calib", {})
    key = (str(seq.root), config.deskew, config.cameras)
    if key not in calib:
        from .calibration import refine_sequence
        calib[key] = refine_sequence(seq, cameras=config.cameras, prepare=lambda f: deskewed(f, seq, config, cache))
        log.info("calibration refinement of %s: %s", seq.root, {k: v["angles_deg"] for k, v in calib[key].items()})
    return calib[key]


def prepare_frame(frame, seq, config, cache: dict | None = None):
    """(the frame the engine labels, the calibration corrections applied: {} for none)."""
    cache = {} if cache is None else cache
    frame = deskewed(frame, seq, config, cache)
    calib = sequence_calibration(seq, config, cache)
    if calib:
        from .calibration import apply_corrections
        frame = apply_corrections(frame, calib)
    return frame, calib

"""Where the teacher's stuff loses its label, on rendered streets (issue #40; ours, not in the paper).

Every scan of the streets is pseudo-labelled again by the engine with its trace
(:func:`sal_lite.lidar.attribution.trace_scan`, the classroom preset and the default backends, as the
streets were built: :func:`sal_lite.experiments.streets.street`); each GT point in view gets the cause
that lost it (:data:`sal_lite.lidar.attribution.CAUSES`), summed per class. ``masks="gt2d"`` replaces
the mask generator by the rendered 2D ground truth (one mask per object, one per stuff class:
:func:`sal_lite.lidar.unproject.gt_image_masks`): what is left lost then is the engine's own doing::

    python -c "from sal_lite.experiments.stuff_attribution import *; print(attribution_table(attribution_on_streets([67301])))"
"""
from __future__ import annotations

from dataclasses import replace as dc_replace
from pathlib import Path
from typing import Sequence

import numpy as np

from ..data.labels import STUFF_IDS, class_name
from ..lidar.attribution import CAUSES, attribute, attribution_counts, trace_scan

MASK_SOURCES = ("engine", "gt2d")


def _gt2d_generate(seq_root: Path, sid: str, cam: str):
    from ..data.synth import load_gt2d
    from ..lidar.unproject import gt_image_masks
    sem, inst = load_gt2d(seq_root, sid, cam)
    return lambda image: gt_image_masks(sem, inst)


def pixel_classes(frame, seq_root: Path) -> np.ndarray:
    """(N,) learning class of the rendered 2D ground truth at the pixel each point projects to
    (the last camera that sees it); -1 for points in no camera."""
    from ..data.frame import project_points
    from ..data.labels import to_learning
    from ..data.synth import load_gt2d
    out = np.full(len(frame.points), -1, np.int64)
    for cam in frame.cameras:
        pr = project_points(frame.xyz, cam)
        idx = np.flatnonzero(pr.valid)
        sem2d = to_learning(load_gt2d(seq_root, frame.scan_id, cam.name)[0], f"gt2d {cam.name}/{frame.scan_id}")
        out[idx] = sem2d[np.floor(pr.uv[idx, 1]).astype(np.int64), np.floor(pr.uv[idx, 0]).astype(np.int64)]
    return out


def attribution_on_streets(seeds: Sequence[int], root: str | Path = "out/streets", masks: str = "engine",
                           config=None, stages=None, progress: bool = True, check_files: bool = True) -> dict:
    """:func:`attribution_on_scans` over every scan of the streets ``seeds`` (built under ``root`` on first
    use); ``check_files``: with ``masks="engine"`` and the default config, check that the traced labels
    equal the streets' pseudo-label files (the trace changes nothing)."""
    from ..data import load_sequence
    from .streets import pseudo_dir_of, sequence_of, street
    jobs = []
    for sd in seeds:
        d = street(int(sd), root)
        seq = load_sequence(sequence_of(d))
        jobs += [(seq, sid, pseudo_dir_of(d) / f"{sid}.npz" if check_files else None) for sid in seq.scan_ids]
    return attribution_on_scans(jobs, masks, config, stages, progress)


def attribution_on_scans(jobs: Sequence[tuple], masks: str = "engine", config=None, stages=None,
                         progress: bool = True) -> dict:
    """Cause counts of every GT point in view, per class, pooled over ``jobs`` = [(sequence, scan id,
    pseudo-label file or None)], each scan labelled again by the engine with its trace, prepared as the
    engine prepares it (:mod:`sal_lite.lidar.prepare`).

    masks: "engine" (the configured mask generator) or "gt2d" (the rendered 2D ground truth);
    config: the engine config (default: the classroom preset); a job's pseudo-label file (only read
    with the default config and ``masks="engine"``) must equal the traced labels. The cause
    ``pixel_class`` is given where the sequence has 2D ground truth (``gt2d/``).
    Returns ``{"counts": {class name: {cause: points}}, "coverage": {stuff class present: share kept},
    "coverage_mean": mean over those, "scans": n, "masks": masks, "teacher_pq": {...}}``; ``teacher_pq``:
    the labels' class-agnostic PQ ×100 in the frustum (semantic oracle, stuff merged, 50-point minimum, as
    every Table 1 number), over the classes present, and its means over the thing / stuff classes present.
    """
    from tqdm import tqdm

    from ..data.frame import frustum_mask
    from ..evaluate.oracle import evaluate_class_agnostic, gt_learning
    from ..lidar.engine import build_stages, get_config
    from ..lidar.pseudo_io import read_pseudo
    if masks not in MASK_SOURCES:
        raise ValueError(f"masks must be one of {MASK_SOURCES}, got {masks!r}")
    check = masks == "engine" and config is None
    config = config or get_config("classroom")
    stages = stages or build_stages(config)
    total = np.zeros((20, len(CAUSES)), np.int64)
    calib: dict = {}
    preds, gts, views = [], [], []
    for seq, sid, pseudo_file in tqdm(jobs, desc="attribution", unit="scan", disable=not progress):
        frame = seq.frame(sid, images=True, labels=True)
        if frame.labels is None:
            raise ValueError(f"{seq.root}: scan {sid} has no labels/{sid}.label (the attribution needs the GT)")
        in_view = frustum_mask(frame)                 # the given calibration's view, whatever the engine does
        st = stages
        if masks == "gt2d":
            (cam,) = [c.name for c in frame.cameras]
            st = dc_replace(stages, generate=_gt2d_generate(seq.root, sid, cam))
        res, trace = trace_scan(frame, st, config, sequence=seq, cache=calib)
        if check and pseudo_file is not None:
            stored = read_pseudo(pseudo_file, len(frame.points))[0]
            if not np.array_equal(stored, res.instance):
                raise RuntimeError(f"{pseudo_file}: the traced pseudo-labels differ from this file "
                                   f"(built with other weights or settings? rebuild it)")
        sem = gt_learning(frame.labels, sid)[0]
        pix = pixel_classes(trace["frame"], seq.root) if (Path(seq.root) / "gt2d").is_dir() else None
        total += attribution_counts(attribute(res.instance, trace, sem, in_view, pix), sem)
        preds.append(res.instance)
        gts.append(frame.labels)
        views.append(in_view)
    out = summarise(total, len(jobs), masks)
    r = evaluate_class_agnostic(preds, gts, masks=views, merge_stuff=True, min_points=50)
    out["teacher_pq"] = {"frustum_present": round(100 * r.pq_present, 2), "things": round(100 * r.pq_things_present, 2),
                         "stuff": round(100 * r.pq_stuff_present, 2)}
    return out


def summarise(total: np.ndarray, scans: int, masks: str) -> dict:
    """The result dict of :func:`attribution_on_streets` from (20, causes) counts."""
    counts = {class_name(c): dict(zip(CAUSES, (int(x) for x in total[c]))) for c in range(1, 20) if total[c].sum()}
    cov = {class_name(c): float(total[c, 0] / total[c].sum()) for c in STUFF_IDS if total[c].sum()}
    return {"counts": counts, "coverage": cov, "coverage_mean": float(np.mean(list(cov.values()))) if cov else 0.0,
            "scans": int(scans), "masks": masks}


def attribution_table(result: dict, classes: Sequence[str] | None = None) -> str:
    """Markdown table: per class, its points in view and the share of each cause (%)."""
    counts = result["counts"]
    classes = [c for c in (classes or [class_name(i) for i in STUFF_IDS]) if c in counts]
    head = "| class | points | " + " | ".join(CAUSES) + " |"
    rows = [head, "|" + "---|" * (len(CAUSES) + 2)]
    for c in classes:
        n = sum(counts[c].values())
        rows.append(f"| {c} | {n} | " + " | ".join(f"{100 * counts[c][k] / n:.0f}" for k in CAUSES) + " |")
    rows.append(f"\nin-view stuff coverage (share kept), mean over the {len(result['coverage'])} stuff classes "
                f"present: {result['coverage_mean']:.2f} ({result['scans']} scans, masks: {result['masks']})")
    if "teacher_pq" in result:
        t = result["teacher_pq"]
        rows.append(f"teacher PQ in the frustum (classes present): {t['frustum_present']:.1f}; things "
                    f"{t['things']:.1f}, stuff {t['stuff']:.1f}")
    return "\n".join(rows)


def coverage_table(results: dict[str, dict]) -> str:
    """Markdown table: per stuff class present, the share kept (%) under each named result, then the
    class mean and the teacher PQ (frustum, classes present; things / stuff)."""
    names = list(results)
    classes = [class_name(i) for i in STUFF_IDS if any(class_name(i) in r["coverage"] for r in results.values())]
    rows = ["| class | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    for c in classes:
        rows.append(f"| {c} | " + " | ".join(f"{100 * r['coverage'][c]:.0f}" if c in r["coverage"] else "–"
                                              for r in results.values()) + " |")
    rows.append("| **stuff mean** | " + " | ".join(f"**{100 * r['coverage_mean']:.0f}**" for r in results.values()) + " |")
    rows.append("| teacher PQ (things / stuff) | " + " | ".join(
        f"{r['teacher_pq']['frustum_present']:.1f} ({r['teacher_pq']['things']:.1f} / {r['teacher_pq']['stuff']:.1f})"
        for r in results.values()) + " |")
    return "\n".join(rows)


NOT_CAR = 19        # kitti_object_attribution: the class of every point outside the boxes


def kitti_object_attribution(folder: str | Path, classes: Sequence[str] = ("Car",), config=None) -> dict:
    """The attribution on a KITTI 3D-object frame (``velodyne.bin``, ``image_2.png``, ``calib.txt``,
    ``label_2.txt``, e.g. ``../shared/real/kitti_000008``): its only GT are the labelled boxes, so the
    points inside boxes of ``classes`` count as class car (learning id 1) and every other point as one
    class "not a car" (so a car point is kept when its segment is mostly car points); only the car
    points are counted. One frame has no sequence, so ``deskew`` / ``calib_refine`` must be off.
    Returns ``{"counts": {"car": {cause: points}}, "codes": (N,) causes (-1: not counted), "frame"}``."""
    from ..data import load_kitti_object_frame
    from ..data.frame import frustum_mask
    from ..lidar.engine import build_stages, get_config
    frame, objs = load_kitti_object_frame(folder)
    config = config or get_config("classroom")
    cam = frame.cameras[0]
    xyz_cam = frame.xyz @ cam.T_cam_lidar[:3, :3].T + cam.T_cam_lidar[:3, 3]
    sem = np.full(len(frame.points), NOT_CAR, np.int64)
    for o in objs:
        if o.type in classes:
            sem[o.contains(xyz_cam)] = 1
    res, trace = trace_scan(frame, build_stages(config), config)
    codes = attribute(res.instance, trace, sem, frustum_mask(frame))
    counts = attribution_counts(codes, sem)
    return {"counts": {"car": dict(zip(CAUSES, (int(x) for x in counts[1])))}, "codes": codes, "frame": frame,
            "instance": res.instance}

"""2D mask quality and speed per mask backend: LiteSAM beside the classical hierarchy (paper §3.2, App. A.1).

``python -m sal_lite bench masks [--streets 6] [--sample-scans 12 13 14 15] [--json]``

Output in the shared bench shape (:func:`sal_lite.benchmarks.report`): ``figures`` = the first
backend's recall@0.5 of objects >= 2000 px, fragments and seconds per image on each image set,
``baseline`` = the same for the last backend, ``ratio`` = mean time ratio first / last,
``details`` = every number below.

For each backend (default ``litesam`` and its baseline ``classical``, same images, same
process): the automatic masks of every image (timed), flattened by area (NMS IoU 0.01,
the paper's flattening), scored against the GT instance masks (:mod:`sal_lite.masks.quality`):

* ``recall50`` of GT thing instances (SemanticKITTI things) by size bin (< 500, 500–2000,
  ≥ 2000 px): best IoU of a flattened mask > 0.5;
* ``fragments``: flattened masks lying mostly (> 50 %) on the object, per object;
* ``mean_best_iou``; masks per image raw → flattened; seconds per image; the process's
  peak resident memory;
* the same recall for objects outside the vocabulary (trash bins, hydrants, cones,
  benches, mailboxes; label 99 with an instance id), reported separately.

Two image sets: **held-out renders** (KITTI-like camera of streets
:data:`~sal_lite.masks.litesam_data.EVAL_SEED0` + i, scans 0 and 8, never used for
training) and the shipped **data_samples** validation scans.
"""
from __future__ import annotations

import argparse
import resource
import time
from pathlib import Path

import numpy as np

from . import report
from ..masks import flatten_masks, get_mask_generator
from ..masks.litesam_data import EVAL_SEED0
from ..masks.quality import gt_thing_masks, object_scores

BINS = {"small (<500 px)": (0, 500), "medium (500-2000 px)": (500, 2000), "large (>=2000 px)": (2000, np.inf)}


def oov_masks(sem: np.ndarray, inst: np.ndarray, min_px: int = 100) -> list[np.ndarray]:
    """(H, W) bool masks of out-of-vocabulary objects (label 99 with an instance id), >= ``min_px``."""
    m = (sem == 99) & (inst > 0)
    return [inst == i for i in np.unique(inst[m]) if (m & (inst == i)).sum() >= min_px]


def heldout_images(streets: int, seed0: int = EVAL_SEED0, scans=(0, 8)):
    """[(name, image, sem, inst)] KITTI-like camera views of held-out streets (full resolution)."""
    from ..data.synth.render import render_camera_views
    out = []
    for i in range(streets):
        for k in scans:
            v = render_camera_views("kitti", seed0 + i, k)[0]
            out.append((f"seed {seed0 + i} scan {k}", v["image"], v["sem"], v["inst"]))
    return out


def sample_images(scans) -> list:
    """[(name, image, sem, inst)] of the shipped KITTI-like samples (2D ground truth in gt2d/)."""
    from ..data.kitti import read_image
    from ..data.samples import kitti_sequence
    from ..data.synth import load_gt2d
    SAMPLES = kitti_sequence()
    out = []
    for s in scans:
        sid = f"{int(s):06d}"
        sem, inst = load_gt2d(SAMPLES, sid, "image_2")
        out.append((f"sample {sid}", read_image(SAMPLES / "image_2" / f"{sid}.png"), sem, inst))
    return out


def score_backend(gen, images) -> dict:
    """Run one generator over ``images``; quality and time summary (see the module docstring)."""
    per, oov, raw_n, flat_n, secs = [], [], [], [], []
    for _, img, sem, inst in images:
        t0 = time.perf_counter()
        masks = gen.generate(img)
        secs.append(time.perf_counter() - t0)
        flat = flatten_masks(masks, sort_by="area")
        raw_n.append(len(masks))
        flat_n.append(len(flat))
        per.append(object_scores(flat, gt_thing_masks(sem, inst)))
        oov.append(object_scores(flat, oov_masks(sem, inst)))
    return {"images": len(images), "seconds_per_image": float(np.mean(secs)),
            "masks_raw": float(np.mean(raw_n)), "masks_flat": float(np.mean(flat_n)),
            "things": _summary(per), "out_of_vocabulary": _summary(oov)}


def _summary(per: list[dict]) -> dict:
    cat = {k: np.concatenate([p[k] for p in per]) if per else np.zeros(0)
           for k in ("best_iou", "fragments", "size")}
    out = {"objects": int(cat["size"].size),
           "mean_best_iou": float(cat["best_iou"].mean()) if cat["size"].size else float("nan"),
           "fragments": float(cat["fragments"].mean()) if cat["size"].size else float("nan")}
    for name, (lo, hi) in BINS.items():
        sel = (cat["size"] >= lo) & (cat["size"] < hi)
        out[f"recall50 {name}"] = float((cat["best_iou"][sel] > 0.5).mean()) if sel.any() else float("nan")
        out[f"n {name}"] = int(sel.sum())
    large = cat["size"] >= 2000
    out["fragments large"] = float(cat["fragments"][large].mean()) if large.any() else float("nan")
    return out


def click_iou(model, images, min_px: int = 2000) -> dict:
    """Single-click quality: one click per GT thing of >= ``min_px`` px, at its most interior
    pixel (largest distance to the boundary); IoU of LiteSAM's *whole* output and of the best
    of its three outputs with the object (docs/design.md §7 reports the same for a probe model)."""
    import cv2
    import torch

    from ..masks.litesam import prepare_image, upsample_logits
    whole, best = [], []
    with torch.no_grad():
        for _, img, sem, inst in images:
            gts = [g for g in gt_thing_masks(sem, inst) if g.sum() >= min_px]
            if not gts:
                continue
            x, _ = prepare_image(img, model.cfg.input_scale)
            state = model.encode(x)
            pts = []
            for g in gts:
                d = cv2.distanceTransform(g.astype(np.uint8), cv2.DIST_L2, 3)
                y, xx = np.unravel_index(int(np.argmax(d)), d.shape)
                pts.append([xx + 0.5, y + 0.5])
            z, _ = model.decode(state, torch.tensor([pts], dtype=torch.float32), img.shape[:2])
            m = (upsample_logits(z[0], state["stride"], img.shape[:2]) > 0).numpy()     # (G, 3, H, W)
            for g, mk in zip(gts, m):
                ious = [(mk[l] & g).sum() / max((mk[l] | g).sum(), 1) for l in range(3)]
                whole.append(ious[2])
                best.append(max(ious))
    w, b = np.array(whole), np.array(best)
    return {"objects": int(w.size), "whole_iou_gt_0.5": float((w > 0.5).mean()) if w.size else float("nan"),
            "best_of_3_iou_gt_0.5": float((b > 0.5).mean()) if b.size else float("nan"),
            "mean_whole_iou": float(w.mean()) if w.size else float("nan")}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--backends", nargs="+", default=["litesam", "classical"],
                        help="mask backends; the last one is the baseline of the time ratio")
    parser.add_argument("--preset", default="classroom", help="mask generator preset of every backend")
    parser.add_argument("--streets", type=int, default=6, help="held-out streets (2 scans each)")
    parser.add_argument("--sample-scans", type=int, nargs="*", default=[12, 13, 14, 15],
                        help="data_samples/kitti scans (the validation split)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def run(args: argparse.Namespace) -> int:
    if args.streets < 0:
        raise ValueError(f"--streets: expected >= 0, got {args.streets}")
    sets = {"heldout": heldout_images(args.streets), "samples": sample_images(args.sample_scans)}
    res = {"torch_threads": __import__("torch").get_num_threads(), "preset": args.preset,
           "baseline": args.backends[-1], "results": {}}
    for b in args.backends:
        gen = get_mask_generator(b, preset=args.preset)
        res["results"][b] = {name: score_backend(gen, imgs) for name, imgs in sets.items() if imgs}
        if hasattr(gen, "model"):
            res.setdefault("single_click", {})[b] = {n: click_iou(gen.model, imgs) for n, imgs in sets.items() if imgs}
    res["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    base_name, ours_name = args.backends[-1], args.backends[0]
    base, ours = res["results"][base_name], res["results"][ours_name]
    key = "recall50 large (>=2000 px)"
    fig = lambda r: {f"{n} {k}": v for n, x in r.items() for k, v in
                     (("recall50_large", x["things"][key]), ("fragments", x["things"]["fragments"]),
                      ("seconds_per_image", x["seconds_per_image"]))}
    ratio = np.mean([ours[n]["seconds_per_image"] / base[n]["seconds_per_image"] for n in ours])
    if not args.json:
        print(format_results(res))
    report("masks", fig(ours), fig(base), ratio, args.json, details=res)
    return 0


def format_results(res: dict) -> str:
    """A text table: one row per (image set, backend)."""
    cols = ["recall50 large (>=2000 px)", "recall50 medium (500-2000 px)", "recall50 small (<500 px)",
            "fragments", "mean_best_iou"]
    lines = [f"{'set':8s} {'backend':10s} {'s/img':>6s} {'raw->flat':>10s} " + " ".join(f"{c[:18]:>18s}" for c in cols)
             + f" {'OOV recall50':>12s}"]
    for b, sets in res["results"].items():
        for name, r in sets.items():
            t = r["things"]
            o = r["out_of_vocabulary"]
            oov = np.nanmean([o[k] for k in o if k.startswith("recall50")]) if o["objects"] else float("nan")
            lines.append(f"{name:8s} {b:10s} {r['seconds_per_image']:6.2f} {r['masks_raw']:4.0f}->{r['masks_flat']:<4.0f} "
                         + " ".join(f"{t[c]:18.2f}" for c in cols) + f" {oov:12.2f}")
    for b, sets in res.get("single_click", {}).items():
        for name, r in sets.items():
            lines.append(f"{name:8s} {b:10s} single click on {r['objects']} objects >= 2000 px: IoU > 0.5 for "
                         f"{r['whole_iou_gt_0.5']:.2f} (whole mask), {r['best_of_3_iou_gt_0.5']:.2f} (best of 3)")
    lines.append(f"peak RSS {res['peak_rss_mb']:.0f} MB; torch threads {res['torch_threads']}")
    return "\n".join(lines)

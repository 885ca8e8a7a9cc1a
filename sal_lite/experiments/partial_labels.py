"""Paper Table 1 on the classroom preset: training with partial (frustum) pseudo-labels.

Variants (paper §3.4, App. A.4, Table 1 ``tab:ablation_franken_frustum``), all trained by
:func:`train_variant` (the library call behind the ``train`` command; :func:`cli_command`
gives the equivalent command line) with the same preset, steps and seed: ``naive``
(unlabelled points kept as background), ``filter`` (frustum filter), ``franken``
(+ FrankenFrustum, same-scan copies), ``mix`` (+ copies from other scans; the shipped
``sal_classroom_pseudo.pt``) and ``gt`` (GT labels, full cloud; the shipped
``sal_classroom_gt.pt``). Each is evaluated with class-agnostic PQ (semantic oracle, stuff
merged, segments ≥ 50 points) on the validation scans, full cloud, beside the pseudo-labels
themselves (frustum only). ``mix_notoken`` (``mix`` without L_token / L_token_aux) and ``mix``
are then linearly probed with GT labels (paper Table 3, :mod:`sal_lite.experiments.linear_probe`).
``sal_lite reproduce`` trains the same variants with the same function on its own data.

    python -m sal_lite table1 --jobs 2 --out-dir runs/table1          # trains (2 at a time), evaluates, probes
    python -m sal_lite table1 --evaluate-only --out-dir runs/table1   # re-evaluates runs/table1/*.pt
    python -m sal_lite table1 --evaluate-only --ship                   # ... and ships into sal_lite/assets

Writes ``<out-dir>/table1.json`` (:mod:`sal_lite.experiments.results` layout, tables
``partial_labels`` and ``linear_probe``); ``--ship`` also copies it and the two shipped
checkpoints (optimizer state stripped) with their loss logs to ``sal_lite/assets``.
"""
from __future__ import annotations

import json
import shutil
import time
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
import torch

from ..data import frustum_mask, samples
from ..data.samples import train_frames, val_frames
from ..evaluate import evaluate_class_agnostic
from ..lidar.pseudo_io import read_pseudo
from ..model.sources import checkpoint_source
from ..utils import atomic_write, load_checkpoint
from .results import Results, Row, Table, read_results, results, write_results
from .streets import SCANS_PER_STREET

TRAIN_IDS = len(samples.TRAIN_SCANS)                # the first 12 scans of a sequence train
SEED = 0
NO_TOKEN = (2.0, 5.0, 5.0, 0.0, 0.0)                # loss weights without L_token, L_token_aux (Table 3)
FF_TARGETS = 0                                      # targets per stitched cloud, 0 = all. Paper Table 1, FrankenFrustum rows:
                                                    # "300 / 100" queries / instances; ours uncapped (our assumption): with
                                                    # targets from 10 points a stitched cloud of the sample holds 144-175
                                                    # (notebook 05, section 5), and the cap would drop the small ones again.
                                                    # Table 2's *_sparse rows cap at PAPER_FF_TARGETS
PAPER_FF_TARGETS = 100
FF_P = 1.0                                          # our assumption (the paper is silent): FrankenFrustum on every
                                                    # partially labelled step (docs/research_log.md)
#: variant -> (training labels, TrainConfig overrides of the preset); the one definition used by
#: this module, ``sal_lite reproduce`` and :func:`cli_command` (the equivalent ``train`` call)
VARIANTS = {
    "naive": ("pseudo", dict(frustum_filter=False, franken_p=0.0)),    # unlabelled points kept as background
    "filter": ("pseudo", dict(franken_p=0.0)),                          # frustum filter (paper §3.4)
    "franken": ("pseudo", dict(franken_p=FF_P, franken_mix_p=0.0, max_targets=FF_TARGETS)),  # + FrankenFrustum, same scan
    "mix": ("pseudo", dict(franken_p=FF_P, franken_mix_p=0.5, max_targets=FF_TARGETS)),      # + copies from other scans
    "gt": ("gt", dict(franken_p=0.0)),                                  # GT labels, full cloud
    "mix_notoken": ("pseudo", dict(franken_p=FF_P, franken_mix_p=0.5, max_targets=FF_TARGETS,
                                   loss_weights=NO_TOKEN)),             # Table 3 baseline
    # controls (not paper rows): perfect labels, but only inside the camera frustum, as pseudo-labels are
    "gtf_filter": ("gt-frustum", dict(franken_p=0.0)),
    "gtf_mix": ("gt-frustum", dict(franken_p=FF_P, franken_mix_p=0.5, max_targets=FF_TARGETS)),
}
CONTROLS = ("gtf_filter", "gtf_mix")                                 # the GT-frustum controls of notebook 05
TABLE1_ROWS = ("naive", "filter", "franken", "mix", "gt")          # the variants of paper Table 1
SHIPPED = {"mix": "sal_classroom_pseudo", "gt": "sal_classroom_gt"}   # variant -> shipped file stem
#: ours (not in the paper): variants whose final-layer token head is refitted to their own queries after
#: training (``refit-tokens``, :mod:`sal_lite.model.token_refit`); segments and the paper's head are kept
REFIT = ("mix",)
METRIC = ("class-agnostic PQ x100, semantic oracle, stuff merged, min 50 points; "
          "pq_all = mean over 19 classes, pq_present = mean over classes present in GT")
_EVAL_KEYS = ("full", "frustum", "per_scan_full", "class_full", "outside", "class_outside", "thing_spans", "sample")
SCALE_EPOCHS = 10                                   # 10 epochs x 204 scans / batch 2 = 1020 steps (classroom at scale)


def variant_preset(name: str, preset: str = "classroom", epochs: int | None = None, seed: int = SEED,
                   queries: int | None = None, extra: dict | None = None):
    """The preset a Table-1 variant trains with (``epochs`` also moves the lr drop to 3/4;
    ``queries``: another number of decoder queries, paper Table 2; ``extra``: more TrainConfig
    overrides, over the variant's, of the keys in :data:`EXTRA_FLAGS`)."""
    from dataclasses import replace

    from ..model.presets import get_preset
    _, over = VARIANTS[name]
    p = get_preset(preset)
    over = dict(over, **_check_extra(extra), seed=seed,
                **({"epochs": epochs, "lr_drop": max(1, 3 * epochs // 4)} if epochs else {}))
    p = replace(p, model=replace(p.model, num_queries=queries)) if queries else p
    return replace(p, train=replace(p.train, **over))


#: TrainConfig overrides a Table 2 row may add to its variant (``extra``) -> the ``train`` flag that sets them
EXTRA_FLAGS = {"max_targets": "--max-targets", "min_target_points": "--min-target-points",
               "loss_points": "--loss-points"}


def _check_extra(extra: dict | None) -> dict:
    bad = sorted(set(extra or {}) - set(EXTRA_FLAGS))
    if bad:
        raise ValueError(f"extra overrides {bad} have no train flag; expected some of {sorted(EXTRA_FLAGS)}")
    return dict(extra or {})


def cli_command(name: str, out: str | Path, data: str | Path = "data_samples/kitti/sequences/00",
                labels_root: str | Path = "data_samples/pseudo/kitti", preset: str = "classroom",
                streets: tuple = (), epochs: int | None = None, seed: int = SEED,
                queries: int | None = None, extra: dict | None = None) -> list[str]:
    """The ``python -m sal_lite train`` arguments that train variant ``name`` (same preset; ``extra``:
    see :func:`variant_preset`)."""
    labels, over = VARIANTS[name]
    over = dict(over, **_check_extra(extra))
    cmd = ["train", "--preset", preset, "--data", str(data), "--limit", str(TRAIN_IDS), "--seed", str(seed),
           "--threads", "1", "--labels", labels]
    cmd += ["--streets", *map(str, streets)] if streets else []
    cmd += ["--epochs", str(epochs), "--lr-drop", str(max(1, 3 * epochs // 4))] if epochs else []
    cmd += ["--labels-root", str(labels_root)] if labels == "pseudo" else []
    cmd += ["--no-frustum-filter"] if over.get("frustum_filter") is False else []
    franken = "off" if over.get("franken_p", 0.5) == 0 else ("same" if over.get("franken_mix_p") == 0 else "mix")
    cmd += ["--franken", franken]
    from ..model.train import FRANKEN
    if franken != "off" and over.get("franken_p", FRANKEN[franken]["franken_p"]) != FRANKEN[franken]["franken_p"]:
        cmd += ["--franken-p", str(over["franken_p"])]
    cmd += ["--loss-weights", *map(str, over["loss_weights"])] if "loss_weights" in over else []
    cmd += [a for k in EXTRA_FLAGS if k in over for a in (EXTRA_FLAGS[k], str(over[k]))]
    cmd += ["--queries", str(queries)] if queries else []
    return cmd + ["--out", str(out)]


def scale_streets(root: str | Path | None = None) -> tuple[Path, ...]:
    """The folders of the 16 rendered training streets of the classroom recipe (not built here)."""
    from .streets import DEFAULT_ROOT, TRAIN_STREETS
    return tuple(Path(root or DEFAULT_ROOT) / f"street{s}" for s in TRAIN_STREETS)


def train_variant(name: str, seq_dir: str | Path, pseudo_root: str | Path | None, out: str | Path,
                  preset: str = "classroom", epochs: int | None = None, progress: bool = False,
                  streets: tuple = (), seed: int = SEED, queries: int | None = None, extra: dict | None = None,
                  refit: bool = False) -> dict:
    """Train one variant on the first 12 scans of ``seq_dir`` plus every scan of the rendered
    ``streets`` folders (:mod:`sal_lite.experiments.streets`; in this process; the one code
    path of this module, :mod:`.scaling` and ``reproduce``) with training ``seed`` (and
    ``queries`` decoder queries, default the preset's; ``extra``: see :func:`variant_preset`); ``refit``
    (ours): then refit its token head in place (:mod:`sal_lite.model.token_refit`; Table 1 asks it for the
    :data:`REFIT` variants, whose tokens the zero-shot tables read). Returns wall seconds, steps, scans and
    final loss (and ``refit_s``)."""
    from ..model.data import load_samples, load_street
    from ..model.train import train
    labels, _ = VARIANTS[name]
    data = load_samples(seq_dir, labels, pseudo_root if labels == "pseudo" else None, limit=TRAIN_IDS)
    for st in streets:
        data += load_street(st, labels)
    t0 = time.perf_counter()
    rows = train(variant_preset(name, preset, epochs, seed, queries, extra), data, out, progress=progress)
    res = {"wall_s": round(time.perf_counter() - t0, 1), "steps": len(rows), "scans": len(data),
           "final_loss": rows[-1].get("loss")}
    if refit:                                              # ours: the token-head refit, in place
        from ..model.token_refit import refit_token_head
        res["refit_s"] = refit_token_head(out, data, out, progress=progress)["wall_s"]
    return res


def refit_cli_command(out: str | Path, data: str | Path = "data_samples/kitti/sequences/00",
                      labels_root: str | Path = "data_samples/pseudo/kitti", streets: tuple = ()) -> list[str]:
    """The ``python -m sal_lite refit-tokens`` arguments that :func:`train_variant` runs with ``refit``
    after training into ``out`` (in place; its defaults: 8 rotations, 3000 head and 6000 namer steps, seed 0)."""
    return ["refit-tokens", "--ckpt", str(out), "--data", str(data), "--labels-root", str(labels_root),
            "--limit", str(TRAIN_IDS), *(["--streets", *map(str, streets)] if streets else []),
            "--threads", "1", "--out", str(out), "--overwrite"]


def table1_command(name: str, out: str | Path, streets: tuple = (), epochs: int | None = None,
                   seed: int = SEED) -> str:
    """The shell line that makes Table 1's variant ``name`` at ``out`` as ``table1`` does: the ``train``
    command (:func:`cli_command`) and, for the :data:`REFIT` variants, the ``refit-tokens`` after it."""
    cmd = "python -m sal_lite " + " ".join(cli_command(name, out, streets=streets, epochs=epochs, seed=seed))
    if name in REFIT:
        cmd += "; python -m sal_lite " + " ".join(refit_cli_command(out, streets=streets))
    return cmd


def _worker(job: dict) -> tuple[str, dict]:
    """One training of :func:`run_jobs`: ``job`` = its run key plus :func:`train_variant`'s arguments."""
    torch.set_num_threads(1)
    job = dict(job)
    key = job.pop("key")
    r = train_variant(**job)
    print(f"trained {key}: {r['steps']} steps in {r['wall_s']:.0f} s", flush=True)
    return key, r


def run_jobs(todo: list[dict], jobs: int = 2) -> dict[str, dict]:
    """Run trainings (:func:`_worker` jobs), ``jobs`` at a time in separate processes with one torch
    thread each; returns {run key: train_variant result}."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor
    if jobs <= 1:
        return dict(map(_worker, todo))
    with ProcessPoolExecutor(jobs, mp_context=mp.get_context("spawn")) as ex:
        return dict(ex.map(_worker, todo))


#: the Table 1 rows trained with more than one seed when asked (``table1 --seeds``): the headline rows
SEEDED = ("mix", "gt")


def run_key(name: str, seed: int = SEED) -> str:
    """``runs.json`` key of a training: the variant, with ``@<seed>`` unless it is the shipped seed."""
    return name if seed == SEED else f"{name}@{seed}"


def seed_checkpoint(out_dir: str | Path, name: str, seed: int = SEED) -> Path:
    """Where :func:`train_variants` writes variant ``name`` trained with ``seed``: ``out_dir/<name>.pt``
    for the shipped seed, ``out_dir/seeds/<name>_s<seed>.pt`` for the others."""
    return Path(out_dir) / (f"{name}.pt" if seed == SEED else f"seeds/{name}_s{seed}.pt")


def train_variants(names, seq_dir, pseudo_root, out_dir: Path, preset: str = "classroom",
                   epochs: int | None = None, jobs: int = 2, streets: tuple = (),
                   extra_seeds: Sequence[int] = ()) -> dict[str, dict]:
    """Train several variants, ``jobs`` at a time (separate processes, one torch thread each);
    checkpoints ``out_dir/<name>.pt``, and for each of ``extra_seeds`` the :data:`SEEDED` variants
    among ``names`` again with that seed (:func:`seed_checkpoint`). Returns {:func:`run_key`:
    train_variant result}."""
    (Path(out_dir) / "seeds").mkdir(parents=True, exist_ok=True)
    runs = [(n, SEED) for n in names] + [(n, k) for k in extra_seeds if k != SEED for n in names if n in SEEDED]
    todo = [dict(key=run_key(n, k), name=n, seq_dir=str(seq_dir), pseudo_root=str(pseudo_root) if pseudo_root else None,
                 out=str(seed_checkpoint(out_dir, n, k)), preset=preset, epochs=epochs,
                 streets=tuple(str(x) for x in streets), seed=k, refit=n in REFIT) for n, k in runs]
    return run_jobs(todo, jobs)


def load_result(path: str | Path | None = None) -> Results:
    """The shipped (or a given) Table 1 result file."""
    return read_results(path or samples.asset(samples.TABLE1_FILE))


def shipped_variants(res: Results) -> dict[str, str]:
    """{shipped file stem: Table 1 variant} of a result file."""
    return {stem: v["variant"] for stem, v in res.meta.get("shipped", {}).items()}


def car_coverage(val: list | None = None, train: list | None = None) -> dict[str, dict]:
    """How whole the cars are (:mod:`sal_lite.evaluate.fragments`, camera frustum): the shipped
    pseudo-labels on the train and val scans, and both shipped models on the val scans."""
    from ..evaluate.fragments import coverage_summary, object_coverage
    val, train = val or val_frames(), train or train_frames()
    pseudo = samples.pseudo_dir()

    def cars(preds, frames):
        return coverage_summary(np.concatenate([object_coverage(p, f.labels, mask=frustum_mask(f))
                                                for p, f in zip(preds, frames)]))

    def labels(frames):
        return [read_pseudo(pseudo / f"{f.scan_id}.npz", len(f.points))[0] for f in frames]
    return {f"pseudo-labels ({len(train)} train scans)": cars(labels(train), train),
            f"pseudo-labels ({len(val)} val scans)": cars(labels(val), val),
            "pseudo-trained (val)": cars(predict_frames(samples.checkpoint("pseudo"), val), val),
            "GT-trained (val)": cars(predict_frames(samples.checkpoint("gt"), val), val)}


def non_target_share(instances: Sequence[np.ndarray], gt_sem: Sequence[np.ndarray],
                     min_points: int = 50) -> dict[int, tuple[int, float]]:
    """Per GT class (learning id): (labelled points, share of them in segments of fewer than
    ``min_points`` points) — the points a training cloud holds in segments that are no target of
    the loss (``TrainConfig.min_target_points``). instances: per scan (N,) segment ids, 0 =
    unlabelled; gt_sem: per scan (N,) learning ids. Classes with no labelled point are left out."""
    total, small = np.zeros(32, np.int64), np.zeros(32, np.int64)
    for inst, sem in zip(instances, gt_sem):
        inst, sem = np.asarray(inst, np.int64), np.asarray(sem, np.int64)
        if inst.shape != sem.shape:
            raise ValueError(f"segment ids {inst.shape} and GT classes {sem.shape} differ in length")
        lab = inst > 0
        tiny = lab & (np.bincount(inst)[inst] < min_points)
        total += np.bincount(sem[lab], minlength=32)[:32]
        small += np.bincount(sem[tiny], minlength=32)[:32]
    return {c: (int(total[c]), float(small[c] / total[c])) for c in range(32) if total[c]}


def _agnostic(preds: list[np.ndarray], frames, masks=None):
    """The class-agnostic evaluation of every Table 1 number (semantic oracle, stuff merged, min 50 points)."""
    return evaluate_class_agnostic(preds, [f.labels for f in frames], masks=masks, merge_stuff=True, min_points=50)


def _pq(r) -> dict:
    return {"pq_all": round(100 * r.pq, 2), "pq_present": round(100 * r.pq_present, 2)}


def _class_pq(r) -> dict[str, float]:
    return {n: round(100 * float(q), 2) for n, q, ok in zip(r.class_names, r.class_pq, r.present) if ok}


def pq_dict(preds: list[np.ndarray], frames, masks=None) -> dict:
    """Class-agnostic PQ (×100, semantic oracle, stuff merged, min 50 points): all-19-class and
    present-class means."""
    return _pq(_agnostic(preds, frames, masks))


def predict_frames(ckpt: str | Path, frames) -> list[np.ndarray]:
    """(N,) instance ids the checkpoint predicts for each frame (tokens unchecked)."""
    source = checkpoint_source(ckpt)
    return [source(f)[0] for f in frames]


def evaluate_ckpt(ckpt: str | Path, frames) -> dict:
    """Full-cloud and frustum PQ of a checkpoint on ``frames``, plus per-scan full-cloud PQ."""
    return evaluate_preds(predict_frames(ckpt, frames), frames)


def class_pq(preds: list[np.ndarray], frames) -> dict[str, float]:
    """Full-cloud class-agnostic PQ ×100 per GT class present (semantic oracle, stuff merged, min 50
    points), keyed by class name: where a variant wins or loses (things vs stuff)."""
    return _class_pq(_agnostic(preds, frames))


#: azimuth sectors about the sensor for :func:`sector_pq`, degrees counter-clockwise from +x (forward), as
#: (start, end): the camera looks forward (KITTI: about ±40°); the car drives on the right, so +y is the far side
SECTORS = {"front": (-45.0, 45.0), "left": (45.0, 135.0), "back": (135.0, 225.0), "right": (225.0, 315.0)}


def sector_pq(preds: list[np.ndarray], frames, sectors: dict | None = None) -> dict[str, float]:
    """Class-agnostic PQ ×100 (present-class mean; semantic oracle, stuff merged, min 50 points) of the
    points in each azimuth sector about the sensor (:data:`SECTORS`: front, left, back, right), each
    evaluated as if the scan held only those points: where around the sensor a model fails. Inside the
    frustum the strips of a street (road, kerb, sidewalk, facades) run along the line of sight; beside
    the sensor they run across it, which a stitched training cloud never shows (notebook 05)."""
    az = [np.degrees(np.arctan2(f.points[:, 1], f.points[:, 0])) for f in frames]
    return {name: _pq(_agnostic(preds, frames, [np.mod(a - lo, 360.0) < hi - lo for a in az]))["pq_present"]
            for name, (lo, hi) in (sectors or SECTORS).items()}


def _oracle_segments(preds: list[np.ndarray], frames, min_points: int):
    """Every predicted segment of at least ``min_points`` points: yields (frame, point mask, the
    semantic oracle's class for it, GT learning classes, GT instance ids) — what :func:`stuff_widths`
    and :func:`thing_spans` measure."""
    from ..evaluate.oracle import gt_learning, semantic_oracle
    for p, f in zip(preds, frames):
        p = np.asarray(p)
        sem, inst = gt_learning(f.labels, f.scan_id)
        cls = semantic_oracle(p, sem)
        for i in np.unique(p[p > 0]):
            m = p == i
            if m.sum() >= min_points:
                yield f, m, int(cls[m][0]), sem, inst


def stuff_widths(preds: list[np.ndarray], frames, min_points: int = 200) -> np.ndarray:
    """Azimuth width (degrees, about the sensor's z axis) of every predicted segment of at least
    ``min_points`` points that the semantic oracle names a stuff class: how far around the scan one
    stuff segment reaches (a road or building of a full scan spans most of 360°; a FrankenFrustum
    training cloud never holds a segment wider than one camera frustum). Rounded to 0.1°: the last
    digits of numpy's arctan2 differ between CPUs' vector units (a road of the sample measured
    179.99999 on one machine, above 180 on another)."""
    from ..data.labels import STUFF_IDS
    from ..model.augment import azimuth_extent
    return np.round([np.degrees(azimuth_extent(f.points[m, :3])[1])
                     for f, m, c, _, _ in _oracle_segments(preds, frames, min_points) if c in STUFF_IDS], 1
                    ).astype(np.float64)


def stuff_purity(preds: list[np.ndarray], frames, min_points: int = 200) -> dict:
    """How cleanly predicted stuff segments follow the classes: over every predicted segment of at
    least ``min_points`` points that the semantic oracle names a stuff class, ``segments_per_scan``,
    ``purity`` (mean share of its points in that class) and ``mixed`` (share of them holding a
    second class on ≥ 10 % of their points). With stuff merged, a segment that takes in part of
    the sidewalk next to a road gives those points to the road: many impure pieces cost PQ where
    few clean ones would not."""
    from ..data.labels import STUFF_IDS
    shares = [np.sort(np.bincount(sem[m], minlength=2))[::-1][:2] / m.sum()      # (own class, the next one)
              for _, m, c, sem, _ in _oracle_segments(preds, frames, min_points) if c in STUFF_IDS]
    if not shares:
        return {"segments_per_scan": 0.0, "purity": float("nan"), "mixed": float("nan")}
    sh = np.asarray(shares)
    return {"segments_per_scan": round(len(sh) / len(frames), 1), "purity": round(float(sh[:, 0].mean()), 3),
            "mixed": round(float(np.mean(sh[:, 1] >= 0.1)), 3)}


#: range bins (metres from the sensor, in the ground plane) of :func:`stuff_by_range`
RANGE_BINS = (0.0, 5.0, 10.0, 20.0, 40.0, np.inf)


def stuff_by_range(preds: list[np.ndarray], frames, masks: list[np.ndarray] | None = None,
                   bins: Sequence[float] = RANGE_BINS) -> dict[str, list[dict]]:
    """Where the GT stuff points go, by distance from the sensor, inside the camera frustum and
    outside it: for each range bin, ``points`` (GT stuff points there) and the shares ``unsegmented``
    (in no predicted segment), ``own`` (in a segment the semantic oracle names their class) and
    ``other`` (in a segment named another class). A single front camera sees no ground within a
    few metres of the car, so the frustum's labels start there; the ring closer than that holds a
    large share of the scan's stuff, and a model trained on frustum labels alone leaves much of it
    unsegmented. ``masks``: the frustum masks (default :func:`sal_lite.data.frustum_mask`)."""
    from ..data.labels import STUFF_IDS
    from ..evaluate.oracle import gt_learning, semantic_oracle
    edges = np.asarray(bins, np.float64)
    tally = {w: np.zeros((len(edges) - 1, 3)) for w in ("frustum", "outside")}
    for i, (p, f) in enumerate(zip(preds, frames)):
        p = np.asarray(p)
        sem, _ = gt_learning(f.labels, f.scan_id)
        cls = semantic_oracle(p, sem)
        fr = np.asarray(masks[i] if masks is not None else frustum_mask(f), bool)
        b = np.digitize(np.linalg.norm(np.asarray(f.points)[:, :2], axis=1), edges) - 1
        st = np.isin(sem, list(STUFF_IDS))
        kind = np.where(p == 0, 0, np.where(cls == sem, 1, 2))            # unsegmented / own class / another
        for where, m in (("frustum", fr), ("outside", ~fr)):
            q = st & m & (b >= 0) & (b < len(edges) - 1)
            np.add.at(tally[where], (b[q], kind[q]), 1)
    out = {}
    for where, t in tally.items():
        rows = []
        for j in range(len(edges) - 1):
            n = t[j].sum()
            sh = t[j] / n if n else np.full(3, np.nan)
            hi = "inf" if np.isinf(edges[j + 1]) else f"{edges[j + 1]:g}"
            rows.append({"range": f"{edges[j]:g}-{hi} m", "points": int(n), "unsegmented": round(float(sh[0]), 3),
                         "own": round(float(sh[1]), 3), "other": round(float(sh[2]), 3)})
        out[where] = rows
    return out


def thing_spans(preds: list[np.ndarray], frames, min_points: int = 50, min_overlap: int = 20) -> dict:
    """How predicted segments that the semantic oracle names a thing class cover the scene: their
    azimuth widths about the sensor and how many GT instances of that class each one takes in (an
    instance counts with at least ``min_overlap`` of the segment's points). A model that merges
    look-alike objects all around the cloud into one segment (what a model trained on one frustum
    wedge does) shows wide segments holding several instances. Returns ``segments``,
    ``median_width_deg``, ``wider_than_30_deg`` (share) and ``merged`` (share holding ≥ 2 instances),
    and ``instances_per_segment`` (mean); segments of fewer than ``min_points`` points are skipped."""
    from ..data.labels import THING_IDS
    from ..model.augment import azimuth_extent
    widths, held = [], []
    for f, m, c, sem, inst in _oracle_segments(preds, frames, min_points):
        if c not in THING_IDS:
            continue
        widths.append(np.degrees(azimuth_extent(f.points[m, :3])[1]))
        _, n = np.unique(inst[m][sem[m] == c], return_counts=True)
        held.append(int((n >= min_overlap).sum()))
    if not widths:
        return {"segments": 0, "median_width_deg": 0.0, "wider_than_30_deg": 0.0, "merged": 0.0,
                "instances_per_segment": 0.0}
    w, h = np.asarray(widths), np.asarray(held)
    return {"segments": len(w), "median_width_deg": round(float(np.median(w)), 1),
            "wider_than_30_deg": round(float(np.mean(w > 30)), 2), "merged": round(float(np.mean(h >= 2)), 2),
            "instances_per_segment": round(float(h.mean()), 2)}


def evaluate_preds(preds: list[np.ndarray], frames) -> dict:
    """Full-cloud and frustum PQ of per-frame instance ids, per-scan full-cloud PQ, per-class
    full-cloud PQ, PQ (and per class) outside the camera frustum, and how thing-named segments span
    the cloud (:func:`thing_spans`)."""
    fr = [frustum_mask(f) for f in frames]
    per = {f.scan_id: pq_dict([p], [f]) for p, f in zip(preds, frames)}
    full = _agnostic(preds, frames)                                 # one evaluation: the means and the per-class values
    out = _agnostic(preds, frames, [~m for m in fr])                # the points no camera sees
    return {"full": _pq(full), "frustum": pq_dict(preds, frames, fr), "per_scan_full": per,
            "class_full": _class_pq(full), "outside": _pq(out), "class_outside": _class_pq(out),
            "thing_spans": thing_spans(preds, frames)}


def evaluate_pseudo(frames, pseudo: str | Path | None = None, streets_root: str | Path | None = None) -> dict:
    """The pseudo-labels themselves, frustum (their coverage) and full cloud: a sample frame's from
    ``pseudo`` (default: the shipped folder), a validation street's (scan id ``<seed>_<scan>``,
    :func:`.streets.val_street_frames`) from that street under ``streets_root``."""
    from .streets import DEFAULT_ROOT, pseudo_dir_of
    base = Path(pseudo) if pseudo else samples.pseudo_dir()

    def path(f):
        if "_" not in f.scan_id:
            return base / f"{f.scan_id}.npz"
        seed, sid = f.scan_id.split("_")
        return pseudo_dir_of(Path(streets_root or DEFAULT_ROOT) / f"street{seed}") / f"{sid}.npz"
    preds = [read_pseudo(path(f), len(f.points))[0] for f in frames]
    return {"frustum": pq_dict(preds, frames, [frustum_mask(f) for f in frames]), "full": pq_dict(preds, frames)}


def flat(d: dict, prefix: str = "") -> dict[str, float]:
    """{"full": {"pq_all": x}} -> {"full/pq_all": x}."""
    out = {}
    for k, v in d.items():
        out |= flat(v, f"{prefix}{k}/") if isinstance(v, dict) else {f"{prefix}{k}": v}
    return out


def variant_row(name: str, entry: dict) -> Row:
    """A Table 1 row from :func:`evaluate_ckpt` output merged with training info (command, wall_s, ...)."""
    return Row(name, flat({k: entry[k] for k in _EVAL_KEYS if k in entry}),
               {k: v for k, v in entry.items() if k not in _EVAL_KEYS})


def table(rows: list[Row]) -> Table:
    return Table("partial_labels", "Table 1", METRIC, tuple(rows))


def ship(out_dir: Path) -> dict:
    """Copy the shipped variants (``mix`` / ``gt``, model weights only) with their logs into
    sal_lite/assets; returns {stem: {"variant", "mb"}}."""
    sizes, assets = {}, samples.assets_dir()
    for name, stem in SHIPPED.items():
        ck = load_checkpoint(out_dir / f"{name}.pt", "SAL training checkpoint")
        small = {k: ck[k] for k in ("model", "preset", "token_dim", "epoch", "token_refit") if k in ck}
        atomic_write(assets / f"{stem}.pt", lambda tmp: torch.save(small, tmp))
        shutil.copyfile(out_dir / f"{name}.log.json", assets / f"{stem}.log.json")
        sizes[stem] = {"variant": name, "mb": round((assets / f"{stem}.pt").stat().st_size / 1e6, 2)}
    return sizes


def _mean_std(xs: Sequence[float]) -> tuple[float, float]:
    """Mean and sample standard deviation (ddof 1), rounded to 0.01."""
    a = np.asarray(xs, dtype=np.float64)
    return round(float(a.mean()), 2), round(float(a.std(ddof=1)), 2) if len(a) > 1 else float("nan")


def seed_rows(out_dir: str | Path, seeds: Sequence[int], frames, sample_val, streets: tuple = (),
              epochs: int | None = None) -> list[Row]:
    """Rows of the ``seeds`` table: for each :data:`SEEDED` variant whose checkpoints exist for all
    ``seeds`` (:func:`seed_checkpoint`), the mean and standard deviation over the seeds of its
    Table 1 metrics (``full/pq_all``, ``frustum/pq_all`` … on ``frames``; row
    ``partial_labels:<variant>``, std under ``"<metric> std"``), and for ``mix`` also of its
    zero-shot PQ on the sample's validation scans (rows ``zero_shot:SAL/frustum``,
    ``zero_shot:SAL/full``, metrics ``semantic_kitti/pq``, ``super/pq``; the lifted baseline
    has no training seed). ``info``: the seeds, each seed's value and training command, and (Table 1
    rows) each run's training Dice loss over its last 100 steps, from the log beside the checkpoint."""
    from ..model.train import log_paths
    from ..tokens import get_encoder
    from . import zero_shot
    out_dir, rows = Path(out_dir), []
    per_seed: dict[str, dict[str, list[float]]] = {}
    commands: dict[str, list[str]] = {}
    fit: dict[str, list[float | None]] = {}

    def last_dice(ckpt: Path) -> float | None:     # how well the run fitted: its Dice loss over the last 100 steps
        path = log_paths(ckpt)[1]
        rows_ = json.loads(path.read_text()) if path.is_file() else []
        return round(float(np.mean([r["dice"] for r in rows_[-100:]])), 3) if rows_ else None
    for name in SEEDED:
        ckpts = [seed_checkpoint(out_dir, name, k) for k in seeds]
        if not all(c.is_file() for c in ckpts):
            continue
        commands[f"partial_labels:{name}"] = [table1_command(name, c, streets, epochs, k) for c, k in zip(ckpts, seeds)]
        fit[f"partial_labels:{name}"] = [last_dice(c) for c in ckpts]
        vals = per_seed.setdefault(f"partial_labels:{name}", {})
        for c in ckpts:
            ev = evaluate_preds(predict_frames(c, frames), frames)
            for where in ("full", "frustum"):
                for m in ("pq_all", "pq_present"):
                    vals.setdefault(f"{where}/{m}", []).append(ev[where][m])
        if name == "mix":
            from ..model.sources import checkpoint_source
            enc = get_encoder()
            for c in ckpts:                                # SAL: the shipped tokens (refitted, ours); paper loss: the
                srcs = {"SAL": checkpoint_source(c, enc),  # shared head the paper's L_token trained
                        zero_shot.PAPER_LOSS: checkpoint_source(c, enc, token_head="shared")}
                zs, _ = zero_shot.zero_shot(samples.kitti_sequence(), srcs, enc, [f.scan_id for f in sample_val])
                for method in srcs:
                    for where in ("frustum", "full"):
                        key = f"zero_shot:{method}/{where}"
                        commands[key] = commands[f"partial_labels:{name}"]
                        for m in ("semantic_kitti/pq", "super/pq"):
                            per_seed.setdefault(key, {}).setdefault(m, []).append(
                                round(zs.value(f"{method}/{where}", m), 2))
    for key, vals in per_seed.items():
        values = {}
        for m, xs in vals.items():
            values[m], values[f"{m} std"] = _mean_std(xs)
        info = {"seeds": list(seeds), "per_seed": vals, "commands": commands[key]}
        if key in fit:
            info["train_dice_loss_last100"] = fit[key]
        rows.append(Row(key, values, info))
    return rows


def seed_table(rows: Sequence[Row]) -> Table:
    return Table("seeds", "Table 1 / Table 4 rows over seeds", "mean and standard deviation (ddof 1) over training "
                 "seeds of the named table's metric, percent", tuple(rows))


def run_table1(out_dir: Path, names=tuple(VARIANTS), jobs: int = 2, evaluate_only: bool = False,
               ship_assets: bool = False, scale: bool = True, streets_root: str | Path | None = None,
               seeds: Sequence[int] = (SEED,)) -> Results:
    """Train (unless ``evaluate_only``) and evaluate the variants; probe ``mix`` / ``mix_notoken``
    (Table 3); write ``out_dir/table1.json`` (and ship if asked). ``seeds`` beyond the shipped
    :data:`SEED`: also train the :data:`SEEDED` variants with them and add table ``seeds``
    (:func:`seed_rows`: mean ± std of Table 1's and zero-shot's headline rows).

    ``scale`` (the classroom recipe): train on the sample's 12 scans plus the 192 scans of the 16
    rendered training streets for :data:`SCALE_EPOCHS` epochs, and validate on the sample's 4
    validation scans plus 4 scans of each of 2 validation streets (:mod:`.streets`, built under
    ``streets_root``, default ``out/streets``). ``scale=False``: the sample alone (12 / 4 scans)."""
    from .linear_probe import probe_pair, probe_table
    from .paper import ORDERINGS, TABLE3
    from .report import ordering_rows, text_table
    from .streets import DEFAULT_ROOT, TRAIN_STREETS, VAL_STREETS, streets, val_street_frames
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    root = Path(streets_root or DEFAULT_ROOT)
    train_st = tuple(streets(TRAIN_STREETS, root)) if scale and not evaluate_only else ()
    epochs = SCALE_EPOCHS if scale else None
    runs_path = out_dir / "runs.json"
    new = {} if evaluate_only else train_variants(names, samples.kitti_sequence(), samples.pseudo_root(), out_dir,
                                                  epochs=epochs, jobs=jobs, streets=train_st, extra_seeds=seeds)
    runs = (json.loads(runs_path.read_text()) if runs_path.is_file() else {}) | new   # read after training: another run may have written
    if new:
        atomic_write(runs_path, json.dumps(runs, indent=1).encode())
    torch.set_num_threads(1)
    sample_val = val_frames()
    frames = sample_val + (val_street_frames(root) if scale else [])
    rows = [Row("pseudo_labels", flat(evaluate_pseudo(frames, streets_root=root) | {"sample": evaluate_pseudo(sample_val)}))]
    st_cmd = scale_streets(root) if scale else ()
    for name in VARIANTS:
        if (out_dir / f"{name}.pt").is_file():
            cmd = table1_command(name, out_dir / f"{name}.pt", st_cmd, epochs)
            preds = predict_frames(out_dir / f"{name}.pt", frames)
            ev = evaluate_preds(preds, frames)
            sample_ev = {k: v for k, v in evaluate_preds(preds[:len(sample_val)], sample_val).items()
                         if k != "per_scan_full"}
            rows.append(variant_row(name, {"command": cmd, **runs.get(name, {}), **ev, "sample": sample_ev}))
            print(f"{name:12s} full PQ {rows[-1]['full/pq_all']:.1f} frustum {rows[-1]['frustum/pq_all']:.1f} "
                  f"(sample val: {rows[-1]['sample/full/pq_all']:.1f} / {rows[-1]['sample/frustum/pq_all']:.1f})")
    t1 = table(rows)
    meta = {"preset": "classroom", "seed": SEED, "train_scans": TRAIN_IDS + (len(TRAIN_STREETS) * SCANS_PER_STREET
                                                                             if scale else 0),
            "val_scans": [f.scan_id for f in frames], "epochs": epochs,
            "train_streets": list(TRAIN_STREETS) if scale else [], "val_streets": list(VAL_STREETS) if scale else [],
            "sample_val_scans": list(samples.VAL_SCANS)}
    tables = [t1]
    if all(k in t1 for k in TABLE1_ROWS):
        meta["pseudo_over_gt"] = round(t1.value("mix", "full/pq_present") / max(t1.value("gt", "full/pq_present"), 1e-9), 3)
    if "mix" in t1 and "mix_notoken" in t1:
        probe = probe_pair(out_dir, train_frames(), sample_val)
        tables.append(probe)
        meta["probe_command"] = f"python -m sal_lite probe --ckpt {out_dir}/mix.pt {out_dir}/mix_notoken.pt"
        print(probe_table(probe, TABLE3))
    if len(set(seeds)) > 1:
        srows = seed_rows(out_dir, sorted(set(seeds)), frames, sample_val, st_cmd, epochs)
        if srows:
            tables.append(seed_table(srows))
            meta["seeds"] = sorted(set(seeds))
            for r in srows:
                print(f"{r.variant:24s} " + "  ".join(f"{m} {r.values[m]:.1f} ± {r.values[m + ' std']:.1f}"
                                                      for m in r.values if not m.endswith(" std") and "pq_all" not in m))
    path = out_dir / "table1.json"
    if ship_assets and all(k in t1 for k in SHIPPED):
        meta["shipped"] = ship(out_dir)
    res = results(*tables, meta=meta)
    write_results(path, res)
    if ship_assets:
        shutil.copyfile(path, samples.assets_dir() / samples.TABLE1_FILE)
    print(json.dumps({k: meta[k] for k in ("pseudo_over_gt", "shipped") if k in meta}, indent=1))
    print("orderings (seed spread where measured; notebook 08):\n" + text_table(ordering_rows(
        res, [o for o in ORDERINGS if o.group.startswith("partial labels")])))
    return res


def convert_legacy(old: dict) -> Results:
    """The layout this experiment wrote before schema 1 (variant -> {"full": {"pq_all": ...},
    ...}, "pseudo_labels", "probe", "paper_table1_pq", ...) -> :class:`Results` with tables
    ``partial_labels`` and ``linear_probe``; values unchanged (they were percent already), the
    paper's numbers dropped (they live in :mod:`sal_lite.experiments.paper`)."""
    from .linear_probe import PROBED, probe_row, probe_table_of
    rows = [Row("pseudo_labels", flat(old["pseudo_labels"]))] + [variant_row(n, old[n]) for n in VARIANTS if n in old]
    meta = {k: old[k] for k in ("preset", "seed", "train_scans", "val_scans", "orderings", "pseudo_over_gt",
                                "shipped") if k in old}
    tables = [table(rows)]
    if "probe" in old:
        tables.append(probe_table_of([probe_row(k, old["probe"][k]) for k in PROBED]))
        meta["probe_command"] = old["probe"].get("command")
    return results(*tables, meta=meta)


def convert_legacy_file(path: str | Path, out: str | Path | None = None) -> Path:
    """Convert a pre-schema Table 1 JSON file (in place unless ``out``); returns the path written."""
    res = convert_legacy(json.loads(Path(path).read_text()))
    return write_results(out or path, res)


def _full_split(r) -> dict:
    """evaluate_on_street's full-cloud numbers of one class-agnostic evaluation ``r``: PQ over all classes and
    over the present ones, the present classes' PQ, and the evaluator's thing / stuff means over them."""
    return {"full": round(100 * r.pq, 2), "full_present": round(100 * r.pq_present, 2), "class_full": _class_pq(r),
            "full_things": round(100 * r.pq_things_present, 2), "full_stuff": round(100 * r.pq_stuff_present, 2)}


def street_frames(seed: int | Sequence[int], root: str | Path = "out/fresh", with_label_files: bool = False):
    """Every scan (GT, no images) of a rendered street (:func:`sal_lite.experiments.streets.street`,
    built under ``root`` on the first call), or of several streets (``seed`` a list; scans then named
    ``<seed>_<scan>``). ``with_label_files``: also each scan's pseudo-label file. The frames of
    :func:`evaluate_on_street`, for any other measurement on the same scans::

        python -c "from sal_lite.experiments import partial_labels as t; f = t.street_frames([62002, 62003],
        'out/streets'); print(t.stuff_by_range(t.predict_frames('runs/x.pt', f), f))"
    """
    from dataclasses import replace

    from ..data import load_sequence
    from .streets import pseudo_dir_of, sequence_of, street
    seeds = [int(seed)] if np.ndim(seed) == 0 else [int(x) for x in seed]
    frames, label_files = [], []
    for sd in seeds:
        d = street(sd, root)
        seq = load_sequence(sequence_of(d))
        for sid in seq.scan_ids:
            f = seq.frame(sid, images=False, labels=True)
            frames.append(f if len(seeds) == 1 else replace(f, scan_id=f"{sd}_{sid}"))
            label_files.append(pseudo_dir_of(d) / f"{sid}.npz")
    return (frames, label_files) if with_label_files else frames


def evaluate_on_street(seed: int | Sequence[int], root: str | Path = "out/fresh", ckpts: dict | None = None) -> dict:
    """Both shipped checkpoints (or ``ckpts`` {name: path}) and the street's own pseudo-labels on every
    scan of a freshly rendered street (:func:`sal_lite.experiments.streets.street`), or of several
    streets pooled into one evaluation (``seed`` a list; scans named ``<seed>_<scan>``): full-cloud and
    frustum PQ, over all classes and (``*_present``) over the classes present, and full-cloud PQ per class
    present (``class_full``) and its means over the thing / stuff classes present (``full_things`` /
    ``full_stuff``) (the issue's check "on a street nobody tuned on")::

        python -c "from sal_lite.experiments.partial_labels import evaluate_on_street as e; print(e(77001))"
    """
    frames, label_files = street_frames(seed, root, with_label_files=True)
    ckpts = ckpts or {"pseudo-trained": samples.checkpoint("pseudo"), "GT-trained": samples.checkpoint("gt")}
    out, masks = {}, [frustum_mask(f) for f in frames]
    for name, ck in ckpts.items():
        preds = predict_frames(ck, frames)
        full, fr = _agnostic(preds, frames), pq_dict(preds, frames, masks)
        out[name] = {**_full_split(full), "frustum": fr["pq_all"], "frustum_present": fr["pq_present"]}
    labels = [read_pseudo(p, len(f.points))[0] for p, f in zip(label_files, frames)]
    fr = pq_dict(labels, frames, masks)
    out["pseudo-labels"] = {"frustum": fr["pq_all"], "frustum_present": fr["pq_present"]}
    return out


#: the any-text queries of the naming check (the synthetic world's out-of-vocabulary objects)
QUERY_NAMES = ("trash bin", "traffic cone", "bench", "fire hydrant", "mailbox", "tram")


def zero_shot_on_streets(seeds: Sequence[int], ckpts: Mapping[str, str], root: str = "out/streets",
                         query_min_points: int = 20) -> dict[str, dict]:
    """Naming on every scan of freshly rendered streets, pooled (scans named ``<seed>_<scan>``;
    built on first use, :func:`sal_lite.experiments.partial_labels.street_frames`): for each SAL
    checkpoint of ``ckpts`` {name: path} and the lifted baseline (``lifted``, the streets'
    pseudo-labels with their image tokens), class-agnostic PQ (``agnostic/<full|frustum>``), zero-shot
    PQ and thing PQ (``<semantic_kitti|super>/<full|frustum>[/things]``), all ×100 over the classes
    present, the naming efficiency ``efficiency/<full|frustum>`` (zero-shot ÷ class-agnostic PQ of the
    same segments) and any-text queries against "other" on the full cloud (``queries``: pooled
    precision / recall over :data:`QUERY_NAMES`, hit = IoU > 0.5, both ≥ ``query_min_points``)::

        python -c "from sal_lite.experiments.partial_labels import zero_shot_on_streets as z; print(z([66101, 66102],
        {'SAL': 'sal_lite/assets/sal_classroom_pseudo.pt'}))"
    """
    from ..data import frustum_mask
    from ..lidar.pseudo_io import read_pseudo
    from ..model.sources import checkpoint_source
    from ..prompt.lps import evaluate_segmenter
    from ..prompt.query import QueryPR, instance_pr, named_instances, query
    from ..prompt.zeroshot import zero_shot_segment
    from ..tokens import get_encoder
    enc = get_encoder()
    frames, files = street_frames(list(seeds), root, with_label_files=True)
    masks = [frustum_mask(f) for f in frames]
    sources = {"lifted": [read_pseudo(p, len(f.points))[:2] for p, f in zip(files, frames)]}
    for name, ck in ckpts.items():
        src = checkpoint_source(ck, enc)
        sources[name] = [src(f) for f in frames]
    out = {}
    for name, preds in sources.items():
        by_scan = {f.scan_id: p for f, p in zip(frames, preds)}
        inst = [p[0] for p in preds]
        r = {"agnostic/full": pq_dict(inst, frames)["pq_present"],
             "agnostic/frustum": pq_dict(inst, frames, masks)["pq_present"]}
        for vocab in ("semantic_kitti", "super"):
            for where in ("full", "frustum"):
                res = evaluate_segmenter(frames, lambda f: zero_shot_segment(*by_scan[f.scan_id], enc, vocab),
                                         vocab, where == "frustum")
                r[f"{vocab}/{where}"] = 100 * res.pq_present
                r[f"{vocab}/{where}/things"] = 100 * res.pq_things_present
        for where in ("full", "frustum"):
            r[f"efficiency/{where}"] = r[f"semantic_kitti/{where}"] / r[f"agnostic/{where}"]
        pooled, per = QueryPR("pooled"), {}
        for n in QUERY_NAMES:
            q = QueryPR(n)
            for f, (i, t) in zip(frames, preds):
                hit = query(t, [n], enc) == 0 if len(t) else np.zeros(0, bool)
                q.add(instance_pr(i, hit, f.inst, named_instances(f.meta, n), n, query_min_points))
            per[n] = {"tp": q.tp, "fp": q.fp, "fn": q.fn}
            pooled.add(q)
        r["queries"] = {"precision": pooled.precision, "recall": pooled.recall, "per_name": per}
        out[name] = r
    return out

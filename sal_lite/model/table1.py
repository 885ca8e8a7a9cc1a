"""Paper Table 1 on the classroom preset: how to train with partial (frustum) pseudo-labels.

Variants (paper §3.4, App. A.2.1, Table 1), all trained by :func:`train_variant` (the library
call behind the ``train`` command; :func:`cli_command` gives the equivalent command line) with
the same preset, steps and seed: ``naive`` (unlabelled points kept as background), ``filter`` (frustum
filter), ``franken`` (+ FrankenFrustum, same-scan copies), ``mix`` (+ copies from other scans;
the shipped ``sal_classroom_pseudo.pt``) and ``gt`` (GT labels, full cloud; the shipped
``sal_classroom_gt.pt``). Each is evaluated with class-agnostic PQ (semantic oracle, stuff
merged, segments ≥ 50 points) on the validation scans, full cloud, beside the pseudo-labels
themselves (frustum only). ``mix_notoken`` (``mix`` without L_token / L_token_aux) and ``mix``
are then linearly probed with GT labels (paper Table 2, :mod:`sal_lite.model.probe`).
``sal_lite reproduce`` trains the same variants with the same function on its own data.

    python -m sal_lite.model.table1 --jobs 2            # trains (2 at a time, 1 thread each), evaluates, probes
    python -m sal_lite.model.table1 --evaluate-only     # re-evaluates runs/table1/*.pt

Writes ``sal_lite/assets/table1_classroom.json`` and the two shipped checkpoints (optimizer
state stripped) with their loss logs.
"""
from __future__ import annotations

import argparse
import json
import shutil
import time
from pathlib import Path

import numpy as np
import torch

from ..data import frustum_mask, load_sequence
from ..evaluate import evaluate_class_agnostic
from ..lidar.pseudo_io import read_pseudo
from ..utils import atomic_write, load_checkpoint, positive_int
from .infer import load_model, predict_points

ROOT = Path(__file__).resolve().parents[2]
SEQ = "data_samples/kitti/sequences/00"
PSEUDO_ROOT = "data_samples/pseudo/kitti"
ASSETS = ROOT / "sal_lite" / "assets"
TRAIN_IDS, VAL_IDS = 12, [f"{i:06d}" for i in range(12, 16)]
SEED = 0
NO_TOKEN = (2.0, 5.0, 5.0, 0.0, 0.0)                # loss weights without L_token, L_token_aux (Table 2)
FF_TARGETS = 100                                    # paper Table 1, FrankenFrustum rows: "300 / 100" queries / instances
#: variant -> (training labels, TrainConfig overrides of the preset); the one definition used by
#: this module, ``sal_lite reproduce`` and :func:`cli_command` (the equivalent ``train`` call)
VARIANTS = {
    "naive": ("pseudo", dict(frustum_filter=False, franken_p=0.0)),    # unlabelled points kept as background
    "filter": ("pseudo", dict(franken_p=0.0)),                          # frustum filter (paper §3.4)
    "franken": ("pseudo", dict(franken_p=0.5, franken_mix_p=0.0, max_targets=FF_TARGETS)),  # + FrankenFrustum, same scan
    "mix": ("pseudo", dict(franken_p=0.5, franken_mix_p=0.5, max_targets=FF_TARGETS)),      # + copies from other scans
    "gt": ("gt", dict(franken_p=0.0)),                                  # GT labels, full cloud
    "mix_notoken": ("pseudo", dict(franken_p=0.5, franken_mix_p=0.5, max_targets=FF_TARGETS,
                                   loss_weights=NO_TOKEN)),             # Table 2 baseline
}
PAPER = {"naive": 22.2, "filter": 59.3, "franken": 62.5, "mix": 62.8, "gt": 69.0}   # Table 1, PQ
PAPER_PROBE = {"with": {"pq": 33.1, "rq": 41.9, "sq": 68.3, "miou": 40.0},        # Table 2
               "without": {"pq": 20.0, "rq": 26.3, "sq": 55.2, "miou": 23.4}}
SHIPPED = {"mix": "sal_classroom_pseudo", "gt": "sal_classroom_gt"}   # variant -> shipped file stem


def variant_preset(name: str, preset: str = "classroom", epochs: int | None = None, seed: int = SEED):
    """The preset a Table-1 variant trains with (``epochs`` also moves the lr drop to 3/4)."""
    from dataclasses import replace

    from .presets import get_preset
    _, over = VARIANTS[name]
    p = get_preset(preset)
    over = dict(over, seed=seed, **({"epochs": epochs, "lr_drop": max(1, 3 * epochs // 4)} if epochs else {}))
    return replace(p, train=replace(p.train, **over))


def cli_command(name: str, out: str | Path, data: str | Path = SEQ, labels_root: str | Path = PSEUDO_ROOT,
                preset: str = "classroom") -> list[str]:
    """The ``python -m sal_lite train`` arguments that train variant ``name`` (same preset)."""
    labels, over = VARIANTS[name]
    cmd = ["train", "--preset", preset, "--data", str(data), "--limit", str(TRAIN_IDS), "--seed", str(SEED),
           "--threads", "1", "--labels", labels]
    cmd += ["--labels-root", str(labels_root)] if labels == "pseudo" else []
    cmd += ["--no-frustum-filter"] if over.get("frustum_filter") is False else []
    franken = "off" if over.get("franken_p", 0.5) == 0 else ("same" if over.get("franken_mix_p") == 0 else "mix")
    cmd += ["--franken", franken]
    cmd += ["--loss-weights", *map(str, over["loss_weights"])] if "loss_weights" in over else []
    cmd += ["--max-targets", str(over["max_targets"])] if "max_targets" in over else []
    return cmd + ["--out", str(out)]


def train_variant(name: str, seq_dir: str | Path, pseudo_root: str | Path | None, out: str | Path,
                  preset: str = "classroom", epochs: int | None = None, progress: bool = False) -> dict:
    """Train one variant on the first 12 scans of ``seq_dir`` (in this process; the one code
    path of this module and ``reproduce``); returns wall seconds, steps and final loss."""
    from .data import load_samples
    from .train import train
    labels, _ = VARIANTS[name]
    samples = load_samples(seq_dir, labels, pseudo_root if labels == "pseudo" else None, limit=TRAIN_IDS)
    t0 = time.perf_counter()
    rows = train(variant_preset(name, preset, epochs), samples, out, progress=progress)
    return {"wall_s": round(time.perf_counter() - t0, 1), "steps": len(rows), "final_loss": rows[-1].get("loss")}


def _worker(job: tuple) -> tuple[str, dict]:
    torch.set_num_threads(1)
    name, *rest = job
    r = train_variant(name, *rest)
    print(f"trained {name}: {r['steps']} steps in {r['wall_s']:.0f} s", flush=True)
    return name, r


def train_variants(names, seq_dir, pseudo_root, out_dir: Path, preset: str = "classroom",
                   epochs: int | None = None, jobs: int = 2) -> dict[str, dict]:
    """Train several variants, ``jobs`` at a time (separate processes, one torch thread each);
    checkpoints ``out_dir/<name>.pt``. Returns {name: train_variant result}."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    todo = [(n, str(seq_dir), str(pseudo_root) if pseudo_root else None, str(Path(out_dir) / f"{n}.pt"),
             preset, epochs) for n in names]
    if jobs <= 1:
        return dict(map(_worker, todo))
    with ProcessPoolExecutor(jobs, mp_context=mp.get_context("spawn")) as ex:
        return dict(ex.map(_worker, todo))


def val_frames():
    seq = load_sequence(ROOT / SEQ)
    return [seq.frame(sid, images=False, labels=True) for sid in VAL_IDS]


def load_result(path: str | Path = ASSETS / "table1_classroom.json") -> dict:
    """The JSON this module writes, plus ``shipped_variant``: {shipped file stem: variant}."""
    res = json.loads(Path(path).read_text())
    res["shipped_variant"] = {stem: v["variant"] for stem, v in res.get("shipped", {}).items()}
    return res


def car_coverage(val: list | None = None, train: list | None = None) -> dict[str, dict]:
    """How whole the cars are (:mod:`sal_lite.evaluate.fragments`, camera frustum): the shipped
    pseudo-labels on the train and val scans, and both shipped models on the val scans."""
    from ..evaluate.fragments import coverage_summary, object_coverage
    val, train = val or val_frames(), train or train_frames()
    pseudo = ROOT / PSEUDO_ROOT / "sequences" / "00" / "pseudo"

    def cars(preds, frames):
        return coverage_summary(np.concatenate([object_coverage(p, f.labels, mask=frustum_mask(f))
                                                for p, f in zip(preds, frames)]))

    def labels(frames):
        return [read_pseudo(pseudo / f"{f.scan_id}.npz", len(f.points))[0] for f in frames]
    return {f"pseudo-labels ({len(train)} train scans)": cars(labels(train), train),
            f"pseudo-labels ({len(val)} val scans)": cars(labels(val), val),
            "pseudo-trained (val)": cars(predict_frames(ASSETS / f"{SHIPPED['mix']}.pt", val), val),
            "GT-trained (val)": cars(predict_frames(ASSETS / f"{SHIPPED['gt']}.pt", val), val)}


def train_frames():
    seq = load_sequence(ROOT / SEQ)
    return [seq.frame(sid, images=False, labels=True) for sid in seq.scan_ids[:TRAIN_IDS]]


def pq_dict(preds: list[np.ndarray], frames, masks=None) -> dict:
    """Class-agnostic PQ (×100, semantic oracle, stuff merged, min 50 points): all-19-class and
    present-class means."""
    r = evaluate_class_agnostic(preds, [f.labels for f in frames], masks=masks, merge_stuff=True, min_points=50)
    return {"pq_all": round(100 * r.pq, 2), "pq_present": round(100 * r.pq_present, 2)}


def predict_frames(ckpt: str | Path, frames) -> list[np.ndarray]:
    model, _ = load_model(ckpt)
    return [predict_points(model, f.points)[0] for f in frames]


def evaluate_ckpt(ckpt: str | Path, frames) -> dict:
    """Full-cloud and frustum PQ of a checkpoint on ``frames``, plus per-scan full-cloud PQ."""
    preds = predict_frames(ckpt, frames)
    fr = [frustum_mask(f) for f in frames]
    per = {f.scan_id: pq_dict([p], [f]) for p, f in zip(preds, frames)}
    return {"full": pq_dict(preds, frames), "frustum": pq_dict(preds, frames, fr), "per_scan_full": per}


def evaluate_pseudo(frames) -> dict:
    """The shipped pseudo-labels themselves: frustum only (their coverage) and full cloud."""
    base = ROOT / PSEUDO_ROOT / "sequences" / "00" / "pseudo"
    preds = [read_pseudo(base / f"{f.scan_id}.npz", len(f.points))[0] for f in frames]
    return {"frustum": pq_dict(preds, frames, [frustum_mask(f) for f in frames]), "full": pq_dict(preds, frames)}


def orderings(res: dict) -> list[dict]:
    """The paper's Table 1 orderings, each checked on our full-cloud all-class PQ."""
    pq = {k: res[k]["full"]["pq_all"] for k in PAPER}
    checks = [("naive < filter", pq["naive"] < pq["filter"]), ("filter < franken", pq["filter"] < pq["franken"]),
              ("franken <= mix", pq["franken"] <= pq["mix"]), ("mix < gt", pq["mix"] < pq["gt"]),
              ("mix >= 80% of gt", pq["mix"] >= 0.8 * pq["gt"])]
    return [{"ordering": n, "reproduced": bool(ok)} for n, ok in checks]


def ship(out_dir: Path) -> dict:
    """Copy the shipped variants (``mix`` / ``gt``) to sal_lite/assets (model weights only)
    with their logs; returns {stem: {"variant", "mb"}}."""
    sizes = {}
    for name, stem in SHIPPED.items():
        ck = load_checkpoint(out_dir / f"{name}.pt", "SAL training checkpoint")
        small = {k: ck[k] for k in ("model", "preset", "token_dim", "epoch")}
        atomic_write(ASSETS / f"{stem}.pt", lambda tmp: torch.save(small, tmp))
        shutil.copyfile(out_dir / f"{name}.log.json", ASSETS / f"{stem}.log.json")
        sizes[stem] = {"variant": name, "mb": round((ASSETS / f"{stem}.pt").stat().st_size / 1e6, 2)}
    return sizes


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out-dir", default="runs/table1")
    p.add_argument("--jobs", type=positive_int, default=2, help="variants trained at once (2 cores: 2)")
    p.add_argument("--variants", nargs="*", default=list(VARIANTS), choices=list(VARIANTS))
    p.add_argument("--evaluate-only", action="store_true", help="re-evaluate out-dir/*.pt, no training")
    args = p.parse_args(argv)
    out_dir = ROOT / args.out_dir
    out_dir.mkdir(parents=True, exist_ok=True)
    runs_path = out_dir / "runs.json"
    new = {} if args.evaluate_only else train_variants(args.variants, ROOT / SEQ, ROOT / PSEUDO_ROOT, out_dir,
                                                       jobs=args.jobs)
    runs = (json.loads(runs_path.read_text()) if runs_path.is_file() else {}) | new   # read after training: another run may have written
    if new:
        atomic_write(runs_path, json.dumps(runs, indent=1).encode())
    torch.set_num_threads(1)
    frames = val_frames()
    res = {"preset": "classroom", "seed": SEED, "train_scans": TRAIN_IDS, "val_scans": VAL_IDS,
           "metric": "class-agnostic PQ x100, semantic oracle, stuff merged, min 50 points; "
                     "pq_all = mean over 19 classes, pq_present = mean over classes present in GT",
           "paper_table1_pq": PAPER, "pseudo_labels": evaluate_pseudo(frames)}
    for name in VARIANTS:
        if (out_dir / f"{name}.pt").is_file():
            cmd = "python -m sal_lite " + " ".join(cli_command(name, f"{args.out_dir}/{name}.pt"))
            res[name] = {"command": cmd, **runs.get(name, {}), **evaluate_ckpt(out_dir / f"{name}.pt", frames)}
            print(f"{name:12s} full PQ {res[name]['full']['pq_all']:.1f} frustum {res[name]['frustum']['pq_all']:.1f}")
    if all(k in res for k in PAPER):
        res["orderings"] = orderings(res)
        res["pseudo_over_gt"] = round(res["mix"]["full"]["pq_all"] / max(res["gt"]["full"]["pq_all"], 1e-9), 3)
    if "mix" in res and "mix_notoken" in res:
        from .probe import probe_pair, probe_table
        res["probe"] = {"paper": PAPER_PROBE, **probe_pair(out_dir, train_frames(), frames),
                        "command": "python -m sal_lite.model.probe --ckpt runs/table1/mix.pt runs/table1/mix_notoken.pt"}
        print(probe_table(res["probe"], PAPER_PROBE))
    if all(k in res for k in SHIPPED):
        res["shipped"] = ship(out_dir)
    atomic_write(ASSETS / "table1_classroom.json", json.dumps(res, indent=1).encode())
    print(json.dumps({k: res[k] for k in ("orderings", "pseudo_over_gt", "shipped") if k in res}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

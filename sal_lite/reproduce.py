"""``python -m sal_lite reproduce``: every table of notebook 08 from scratch (paper §4).

A chain of the repo's own commands and library functions, each stage timed, all output in
``--out`` (default ``out/reproduce``):

1. ``synth`` - the 16-scan KITTI-like sample (same command and knobs as ``data_samples/kitti``);
2. ``train-clip`` - LiteCLIP on captioned synthetic photos (never on lidar);
3. ``pseudo-label`` - the SAL engine over all scans (paper Alg. 1);
4. Table 3 - pseudo-label variants, class-agnostic PQ, semantic oracle, frustum, val scans;
5. Table 1 - the SAL model trained on pseudo-labels (naive, frustum filter, +FrankenFrustum,
   +mix) and on GT, by the training call of :mod:`sal_lite.model.table1` (two at a time);
   class-agnostic PQ on the full cloud of the val scans. Table 2 - linear probe of +mix trained
   with and without the token loss (:mod:`sal_lite.model.probe`);
6. Table 4 - zero-shot LPS of the +mix model vs the lifted baseline (frustum / full, default /
   super-classes, with and without prompt engineering) and any-text query precision / recall.

Writes ``tables.json`` (all numbers, percent), ``table1.json`` and ``report.md`` (the
orderings of :mod:`sal_lite.report`, with the wall time of each stage).
``--quick`` skips 1-2 (uses the shipped samples and LiteCLIP) and trains ``--epochs 4``: a
check of the chain (1675 s measured with ``--jobs 1`` while two other trainings shared the 2-core
machine); 24 steps are too few for the model to predict any segment (measured: every model row
0.0), so only its pseudo-label rows are meaningful. Stage 1 alone reproduces the shipped sample
byte for byte (16 s measured).

    python -m sal_lite reproduce --preset classroom            # full chain (not timed; ~1 h expected: six 960-step trainings, two at a time)
    python -m sal_lite reproduce --preset classroom --quick    # chain check
"""
from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

from .demo import DATA, VAL_SCANS, cached_source
from .utils import ensure_writable_dir, positive_int

SYNTH_KNOBS = ["--calib-rot-deg", "0.3", "--calib-trans-m", "0.02", "--ego-speed", "10",
               "--range-noise", "0.02", "--dropout", "0.05"]          # data_samples/kitti/README.md
#: Table 1 variants of sal_lite.model.table1 -> their names in the report (paper Table 1 rows)
TABLE1_NAMES = {"naive": "naive", "filter": "frustum", "franken": "+FF", "mix": "+mix", "gt": "GT"}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--preset", default="classroom", choices=["classroom", "paper"],
                   help="engine + model preset (paper: Table A.1 values; needs a GPU and real SAM/CLIP)")
    p.add_argument("--out", type=Path, default=Path("out/reproduce"), help="output folder")
    p.add_argument("--quick", action="store_true", help="shipped samples + LiteCLIP, 4 training epochs")
    p.add_argument("--epochs", type=positive_int, default=None, help="override the training epochs")
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads (1 is fastest on a shared 2-core box)")
    p.add_argument("--jobs", type=positive_int, default=2, help="models trained at once (separate processes, 1 thread each)")


class Chain:
    """Runs named stages in order, timing each; ``numbers`` collects results (percent)."""

    def __init__(self, out: Path):
        self.out, self.numbers, self.seconds, self.t0 = out, {}, {}, time.perf_counter()

    def stage(self, name: str, fn, *a, **kw):
        print(f"== {name} ...", flush=True)
        t = time.perf_counter()
        res = fn(*a, **kw)
        self.seconds[name] = round(time.perf_counter() - t, 1)
        print(f"== {name}: {self.seconds[name]:.1f} s", flush=True)
        return res


def make_data(args, out: Path) -> tuple[Path, Path | None]:
    """(sequence folder, LiteCLIP weights or None = shipped) - regenerated unless --quick."""
    from .cli import run_command as main
    if args.quick:
        return DATA, None
    main(["synth", "--rig", "kitti", "--scans", "16", "--seed", "0", "--out", str(out / "data"), *SYNTH_KNOBS])
    return out / "data" / "sequences" / "00", None


def make_clip(args, out: Path) -> Path | None:
    from .cli import run_command as main
    if args.quick:
        return None
    main(["train-clip", "--seed", "0", "--threads", "2", "--out", str(out / "liteclip.pt")])
    return out / "liteclip.pt"


def pseudo_labels(seq_dir: Path, out: Path, preset: str, clip: Path | None) -> Path:
    from .lidar.engine import get_config
    from .lidar.runner import run_dataset
    config = get_config(preset, clip_checkpoint=str(clip) if clip else None)
    run_dataset(seq_dir, out / "pseudo", config)
    return out / "pseudo"


def table3(frames, preset: str, clip: Path | None) -> dict:
    from .lidar.engine import build_stages, get_config, with_mask_cache
    from .report import table3_scores
    stages = with_mask_cache(build_stages(get_config(preset, clip_checkpoint=str(clip) if clip else None)))
    return table3_scores(frames, stages, preset)


def model_table(frames, ckpts: dict[str, Path]) -> dict:
    """Class-agnostic PQ (semantic oracle, full cloud, all classes) of each checkpoint, percent."""
    from .demo import instance_source
    from .report import model_scores
    return {name: 100 * model_scores(frames, instance_source(ck), frustum=False).pq for name, ck in ckpts.items()}


def linear_probe(seq, val_frames, models: Path) -> dict:
    """Table 2: linear probe of +mix trained with / without the token loss (full cloud, %)."""
    from .model.probe import probe_pair
    from .model.table1 import TRAIN_IDS
    train = [seq.frame(s, images=False, labels=True) for s in seq.scan_ids[:TRAIN_IDS]]
    return probe_pair(models, train, val_frames, strict=False)      # --quick: 24-step models may predict nothing


def zero_shot(seq, sal_ckpt: Path, pseudo_dir: Path, encoder, scans) -> tuple[dict, str, dict]:
    from .demo import model_source
    from .prompt.lps import evaluate_queries, zero_shot_table
    from .report import flatten_zero_shot
    src = {"SAL": model_source(sal_ckpt, encoder), "lifted": str(pseudo_dir)}
    rows, text = zero_shot_table(seq, src, encoder, scans)
    rows_ne, _ = zero_shot_table(seq, src, encoder, scans, prompt_engineering=False)
    q = evaluate_queries(seq, src["SAL"], None, encoder, scans=scans)
    return flatten_zero_shot(rows) | flatten_zero_shot(rows_ne, "zs_noeng"), text, q


def run(args: argparse.Namespace) -> int:
    import torch

    from .data import load_sequence
    from .report import flatten_table3, markdown_table, ordering_rows, table3_text
    from .tokens import get_encoder
    torch.set_num_threads(args.threads)
    out, c = ensure_writable_dir(args.out, "--out"), Chain(args.out)
    epochs = args.epochs or (4 if args.quick else None)
    seq_dir, _ = c.stage("synth", make_data, args, out)
    clip = c.stage("train-clip", make_clip, args, out)
    encoder = get_encoder("liteclip", str(clip) if clip else None)
    pseudo_root = c.stage("pseudo-label", pseudo_labels, seq_dir, out, args.preset, clip)
    seq = load_sequence(seq_dir)
    scans = [s for s in VAL_SCANS if s in seq.scan_ids]
    frames = [seq.frame(s, images=True, labels=True) for s in scans]
    t3 = c.stage("table 3", table3, frames, args.preset, clip)
    from .model.table1 import train_variants
    names = list(TABLE1_NAMES) + ["mix_notoken"]
    c.stage("train (Table 1, 2)", train_variants, names, seq_dir, pseudo_root, out / "models", args.preset,
                   epochs, args.jobs)
    ckpts = {TABLE1_NAMES[n]: out / "models" / f"{n}.pt" for n in TABLE1_NAMES}
    t1 = c.stage("table 1", model_table, frames, ckpts)
    probe = c.stage("table 2", linear_probe, seq, frames, out / "models")
    from .demo import model_source
    from .report import model_scores
    t3["SAL model"] = model_scores(frames, model_source(ckpts["+mix"], encoder))
    zs, zs_text, q = c.stage("table 4", zero_shot, seq, ckpts["+mix"], pseudo_root / "sequences" / "00" / "pseudo",
                             encoder, scans)
    c.numbers = (flatten_table3(t3) | {f"t1/{k}": v for k, v in t1.items()} | zs
                 | {f"probe/{k}": v["full"]["pq"] for k, v in probe.items()})
    write_outputs(c, t3, t1, zs_text, q, args, ordering_rows(c.numbers), table3_text, markdown_table, probe)
    return 0


def write_outputs(c: Chain, t3, t1, zs_text, q, args, rows, table3_text, markdown_table, probe) -> None:
    from .prompt.lps import query_table
    from .utils import atomic_write
    wall = round(time.perf_counter() - c.t0, 1)
    meta = {"preset": args.preset, "quick": bool(args.quick), "epochs": args.epochs, "stage_seconds": c.seconds,
            "wall_seconds": wall}
    atomic_write(c.out / "table1.json", json.dumps({"rows": [{"name": k, "pq": v} for k, v in t1.items()],
                                                    "metric": "class-agnostic PQ %, oracle, full cloud, val"}, indent=1).encode())
    atomic_write(c.out / "tables.json", json.dumps({"numbers": c.numbers, "orderings": rows, "meta": meta},
                                                   indent=1).encode())
    md = [f"# sal_lite reproduction ({args.preset}{', quick' if args.quick else ''})", "",
          f"Wall time {wall:.0f} s: " + ", ".join(f"{k} {v:.0f} s" for k, v in c.seconds.items()), "",
          "## Orderings", "", markdown_table(rows), "", "## Table 3 (pseudo-labels)", "", "```", table3_text(t3), "```",
          "", "## Table 1 (class-agnostic PQ, full cloud)", ""] + [f"- {k}: {v:.1f}" for k, v in t1.items()]
    md += ["", "## Table 2 (linear probe, full cloud)", ""] + [
        f"- {k} L_token: PQ {v['full']['pq']:.1f}, RQ {v['full']['rq']:.1f}, SQ {v['full']['sq']:.1f}, "
        f"mIoU {v['full']['miou']:.1f}" for k, v in probe.items()]
    md += ["", "## Table 4 (zero-shot)", "", "```", zs_text, "```", "", "## Queries (SAL)", "", "```", query_table(q), "```"]
    atomic_write(c.out / "report.md", ("\n".join(md) + "\n").encode())
    print(f"wall time {wall:.0f} s; report: {(c.out / 'report.md').resolve()}")

"""Every table of notebook 08 from scratch (paper §4); command: :mod:`sal_lite.commands.reproduce`.

A chain of the repo's own library functions, each stage timed, all output in ``--out``
(default ``out/reproduce``):

1. synth - the 16-scan KITTI-like sample (same knobs as ``data_samples/kitti``);
2. train-clip - LiteCLIP on captioned synthetic photos (never on lidar);
3. pseudo-label - the SAL engine over all scans (paper Alg. 1);
4. Table 4, class-agnostic rows - pseudo-label variants, semantic oracle, frustum, val scans
   (:mod:`sal_lite.experiments.zero_shot`);
5. Table 1 - the SAL model trained on pseudo-labels (naive, frustum filter, +FrankenFrustum,
   +mix) and on GT, by :mod:`sal_lite.experiments.partial_labels` (two at a time), on the
   sample's 12 training scans plus 16 rendered streets pseudo-labelled with this run's LiteCLIP
   (:mod:`sal_lite.experiments.streets`, ``<out>/streets``; skipped by ``--quick``);
   class-agnostic PQ on the full cloud of the val scans. Table 3 - linear probe of +mix trained
   with and without the token loss (:mod:`sal_lite.experiments.linear_probe`);
6. Table 4, zero-shot rows - the +mix model vs the lifted baseline (frustum / full, default /
   super-classes), Table A.2 without prompt engineering, and any-text query precision / recall.

Writes ``tables.json`` (all tables, :mod:`sal_lite.experiments.results` layout, percent; the
orderings of :mod:`sal_lite.experiments.report` and the wall time of each stage in ``meta``) and
``report.md``.
``--quick`` skips 1-2 and the streets (uses the shipped samples and LiteCLIP) and trains ``--epochs 4``: a
check of the chain (1675 s measured with ``--jobs 1`` while two other trainings shared the 2-core
machine); 24 steps are too few for the model to predict any segment (measured: every model row
0.0), so only its pseudo-label rows are meaningful. Stage 1 alone reproduces the shipped sample
byte for byte (16 s measured).

    python -m sal_lite reproduce --preset classroom            # full chain (not timed; ~1.5 h expected: six 1020-step trainings, two at a time)
    python -m sal_lite reproduce --preset classroom --quick    # chain check
"""
from __future__ import annotations

import json
import time
from dataclasses import replace
from pathlib import Path

from ..data import samples

from .streets import street_knobs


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


def make_data(quick: bool, out: Path) -> Path:
    """The sequence folder: regenerated (16 scans, seed 0) unless --quick (the shipped sample)."""
    from ..data.synth.sequence import generate_sequence
    if quick:
        return samples.kitti_sequence()
    return generate_sequence(out / "data", rig="kitti", n_scans=16, seed=0, progress=True, **street_knobs())


def make_clip(quick: bool, out: Path) -> Path | None:
    """LiteCLIP weights: trained (seed 0, 2 threads) unless --quick (None = the shipped ones)."""
    from ..tokens.train import train_and_save
    if quick:
        return None
    return train_and_save(seed=0, threads=2, out=out / "liteclip.pt", command="sal_lite reproduce: train-clip")


def pseudo_labels(seq_dir: Path, out: Path, preset: str, clip: Path | None) -> Path:
    from ..lidar.engine import get_config
    from ..lidar.runner import run_dataset
    config = get_config(preset, clip_checkpoint=str(clip) if clip else None)
    run_dataset(seq_dir, out / "pseudo", config)
    return out / "pseudo"


def pseudo_label_rows(frames, preset: str, clip: Path | None) -> dict:
    from .zero_shot import pseudo_label_scores
    from ..lidar.engine import build_stages, get_config, with_mask_cache
    stages = with_mask_cache(build_stages(get_config(preset, clip_checkpoint=str(clip) if clip else None)))
    return pseudo_label_scores(frames, stages, preset)


def model_table(frames, ckpts: dict[str, Path]):
    """Table 1: class-agnostic PQ (semantic oracle, full cloud; means over the classes present in GT and
    over all 19) of each checkpoint, percent."""
    from .partial_labels import table
    from .results import Row
    from .zero_shot import model_scores
    from ..model.sources import checkpoint_source
    scores = {name: model_scores(frames, checkpoint_source(ck), frustum=False) for name, ck in ckpts.items()}
    return table([Row(name, {"full/pq_present": 100 * r.pq_present, "full/pq_all": 100 * r.pq})
                  for name, r in scores.items()])


def linear_probe(seq, val_frames, models: Path):
    """Table 3: linear probe of +mix trained with / without the token loss (full cloud, %)."""
    from .linear_probe import probe_pair
    from .partial_labels import TRAIN_IDS
    train = [seq.frame(s, images=False, labels=True) for s in seq.scan_ids[:TRAIN_IDS]]
    return probe_pair(models, train, val_frames, strict=False)      # --quick: 24-step models may predict nothing


def zero_shot(seq, sal, pseudo_dir: Path, encoder, scans):
    """Table 4 zero-shot rows, Table A.2 (no prompt engineering) and the any-text queries of SAL."""
    from .prompt_engineering import without_prompt_engineering
    from .zero_shot import zero_shot as zs_table
    from ..prompt.lps import evaluate_queries
    src = {"SAL": sal, "lifted": str(pseudo_dir)}
    zs, text = zs_table(seq, src, encoder, scans)
    zs_ne, _ = without_prompt_engineering(seq, src, encoder, scans)
    q = evaluate_queries(seq, src["SAL"], None, encoder, scans=scans)
    return zs, zs_ne, text, q


#: what the chain writes under ``out`` (a folder made before the marker file is its own)
OWN_FILES = ("data/**", "liteclip.*", "pseudo/**", "streets/**", "models/**", "tables.json", "report.md")


def reproduce(preset: str = "classroom", out: str | Path = "out/reproduce", quick: bool = False,
              epochs: int | None = None, threads: int = 1, jobs: int = 2, overwrite: bool = False) -> Path:
    """The whole chain (module doc); returns the path of ``report.md``. ``out`` must be new,
    empty or the chain's own unless ``overwrite`` (:func:`~sal_lite.utils.claim_out_dir`)."""
    import torch

    from ..data import load_sequence
    from .partial_labels import TABLE1_ROWS, train_variants
    from .report import ordering_rows
    from .results import results
    from .zero_shot import model_scores, pseudo_label_table
    from ..model.sources import checkpoint_source
    from ..tokens import get_encoder
    from ..utils import claim_out_dir
    torch.set_num_threads(threads)
    claim_out_dir(out, "reproduce", overwrite, OWN_FILES)          # before any computation
    out = Path(out)
    c, run_epochs = Chain(out), epochs or (4 if quick else None)
    seq_dir = c.stage("synth", make_data, quick, out)
    clip = c.stage("train-clip", make_clip, quick, out)
    encoder = get_encoder("liteclip", str(clip) if clip else None)
    pseudo_root = c.stage("pseudo-label", pseudo_labels, seq_dir, out, preset, clip)
    seq = load_sequence(seq_dir)
    scans = [s for s in samples.VAL_SCANS if s in seq.scan_ids]
    frames = [seq.frame(s, images=True, labels=True) for s in scans]
    t4 = c.stage("table 4 (pseudo-labels)", pseudo_label_rows, frames, preset, clip)
    from .partial_labels import SCALE_EPOCHS
    from .streets import TRAIN_STREETS, streets
    train_st = () if quick else tuple(c.stage("streets (16 x 12 training scans)", streets, TRAIN_STREETS,
                                              out / "streets", clip=clip))
    c.stage("train (Table 1, 3)", train_variants, list(TABLE1_ROWS) + ["mix_notoken"], seq_dir, pseudo_root,
            out / "models", preset, run_epochs or (SCALE_EPOCHS if train_st else None), jobs, train_st)
    ckpts = {n: out / "models" / f"{n}.pt" for n in TABLE1_ROWS}
    t1 = c.stage("table 1", model_table, frames, ckpts)
    probe = c.stage("table 3", linear_probe, seq, frames, out / "models")
    sal = checkpoint_source(ckpts["mix"], encoder)
    t4["SAL model"] = model_scores(frames, sal)
    zs, zs_ne, zs_text, q = c.stage("table 4 (zero-shot)", zero_shot, seq, sal,
                                    pseudo_root / "sequences" / "00" / "pseudo", encoder, scans)
    res = results(pseudo_label_table(t4), t1, probe, zs, zs_ne)
    run = {"preset": preset, "quick": bool(quick), "epochs": epochs}
    return write_outputs(c, res, t4, zs_text, q, run, ordering_rows(res))


def write_outputs(c: Chain, res, t4, zs_text, q, run: dict, rows) -> Path:
    from .linear_probe import probe_table
    from .paper import TABLE3
    from .report import markdown_table
    from .results import Results, write_results
    from .zero_shot import pseudo_label_text
    from ..prompt.lps import query_table
    from ..utils import atomic_write
    wall = round(time.perf_counter() - c.t0, 1)
    meta = {**run, "stage_seconds": c.seconds, "wall_seconds": wall, "orderings": rows}
    write_results(c.out / "tables.json", Results(res.tables, json.loads(json.dumps(meta))))
    t1 = res["partial_labels"]
    md = [f"# sal_lite reproduction ({run['preset']}{', quick' if run['quick'] else ''})", "",
          f"Wall time {wall:.0f} s: " + ", ".join(f"{k} {v:.0f} s" for k, v in c.seconds.items()), "",
          "## Orderings", "", markdown_table(rows), "", "## Table 4, class-agnostic rows (pseudo-labels)", "", "```",
          pseudo_label_text(t4), "```", "", "## Table 1 (class-agnostic PQ, full cloud)", ""]
    md += [f"- {r.variant}: {r['full/pq_all']:.1f}" for r in t1.rows]
    md += ["", "## Table 3 (linear probe, full cloud)", "", "```", probe_table(res["linear_probe"], TABLE3), "```"]
    md += ["", "## Table 4, zero-shot rows", "", "```", zs_text, "```", "", "## Queries (SAL)", "", "```",
           query_table(q), "```"]
    atomic_write(c.out / "report.md", ("\n".join(md) + "\n").encode())
    print(f"wall time {wall:.0f} s; report: {(c.out / 'report.md').resolve()}")
    return c.out / "report.md"

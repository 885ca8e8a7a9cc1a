"""The end-to-end demo on the shipped samples (paper §3, §4.3, Fig. 1); command: :mod:`sal_lite.commands.demo`.

On a few validation scans of ``data_samples/kitti/sequences/00``: pseudo-label each scan
(paper Alg. 1, LiteSAM masks + LiteCLIP), load the shipped SAL checkpoint, predict
class-agnostic instances + CLIP tokens, prompt them with the SemanticKITTI vocabulary (and
its super-classes) and with any-text queries for objects outside that vocabulary (each
against the background prompt "other", App. A.3), evaluate (zero-shot LPS beside the
lifted SAM+DBS+CLIP baseline, paper Table 4; query precision / recall against the
synthetic per-instance names), and write ``report.md`` + figures + ``results.json``.

    python -m sal_lite demo                       # 4 val scans -> out/demo/report.md
    python -m sal_lite demo --scans 1 --query "trash bin" --query "bench"

Measured: 8-19 s wall for the default 4 scans on the shared 2-core machine (pseudo-labelling
~1 s/scan, prediction ~0.2 s/scan). Offline, shipped artefacts only. Without the SAL checkpoint the demo says so and reports
the lifted baseline alone. Re-running overwrites the same files (each written atomically).
"""
from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Callable

import numpy as np

from ..data import samples
from ..utils import claim_out_dir

VAL_SCANS = samples.VAL_SCANS
CKPT: Path | None = None                                 # None = the shipped checkpoint (samples.checkpoint())
QUERIES = ("trash bin", "traffic cone", "bench")   # outside SemanticKITTI's vocabulary; each has objects of >= 50 points in the 4 val scans


def resolve_scans(seq, text: str | None) -> list[str]:
    """Scan ids from ``--scans``: None -> the val scans present, "N" -> the first N, "a,b" -> those."""
    val = [s for s in VAL_SCANS if s in seq.scan_ids] or list(seq.scan_ids[-4:])
    if text is None:
        return val
    t = text.strip()
    if t.isdigit() and int(t) == 0 and t not in seq.scan_ids:
        raise ValueError(f"--scans {text}: expected N >= 1 or scan ids")
    if t.isdigit() and not t.startswith("0") and t not in seq.scan_ids:    # a count, not an id like 000012
        n = int(text)
        return val[:n] if n <= len(val) else list(seq.scan_ids[-n:])
    ids = [s.strip() for s in text.split(",") if s.strip()]
    bad = [s for s in ids if s not in seq.scan_ids]
    if bad or not ids:
        raise ValueError(f"--scans {text}: ids {bad or ids} not in {seq.root / 'velodyne'} "
                         f"(has {seq.scan_ids[0]} .. {seq.scan_ids[-1]})")
    return ids


def train_command() -> str:
    """The commands that make the shipped checkpoint (Table 1's ``mix`` variant, classroom recipe at
    scale, then its token-head refit; the rendered streets are built by ``python -m sal_lite table1``)."""
    from .partial_labels import SCALE_EPOCHS, scale_streets, table1_command
    return table1_command("mix", "sal_lite/assets/sal_classroom_pseudo.pt", scale_streets(), SCALE_EPOCHS)


def load_checkpoint_source(arg: Path | None, encoder) -> tuple[Callable | None, str]:
    """(label source or None, message). A missing *shipped* checkpoint is not an error."""
    from ..model.sources import checkpoint_source
    path = arg or CKPT or samples.checkpoint("pseudo")
    if not path.is_file():
        if arg is not None:
            raise FileNotFoundError(f"--ckpt {arg}: checkpoint not found")
        return None, (f"NOTE: the shipped SAL checkpoint {path} is absent: the SAL model rows are "
                      f"skipped, the lifted baseline is still reported. Build it with:\n  {train_command()}")
    try:
        return checkpoint_source(path, encoder), f"SAL checkpoint: {path}"
    except ValueError as e:
        raise ValueError(f"--ckpt {path}: {e}") from e


def pseudo_label(frames: list, out: Path, bar) -> Callable:
    """Pseudo-label each frame (classroom engine), write ``out/pseudo/<id>.npz``; cached source."""
    from ..lidar.engine import build_stages, get_config, pseudo_label_scan
    from ..lidar.pseudo_io import write_pseudo
    config = get_config("classroom")
    stages = build_stages(config)
    store = {}
    remove_stale(out, [f.scan_id for f in frames])
    for f in frames:
        bar.set_description(f"pseudo-label {f.scan_id}")
        r = pseudo_label_scan(f, stages, config)
        write_pseudo(out / "pseudo" / f"{f.scan_id}.npz", r.instance, r.tokens, {"source": "demo", "scan": f.scan_id})
        store[f.scan_id] = (r.instance, r.tokens)
        bar.update(1)
    return lambda frame: store[frame.scan_id]


def remove_stale(out: Path, scans: list[str]) -> None:
    """Delete per-scan files of an earlier run with other scans (a re-run leaves only its own)."""
    for sub in ("pseudo", "predictions"):
        for f in (out / sub).glob("*.npz"):
            if f.stem not in scans:
                f.unlink()


#: the files the demo writes under ``out`` (a folder made before the marker file is its own)
OWN_FILES = ("pseudo/*.npz", "predictions/*.npz", "*.png", "report.md", "results.json")


def check_queries(texts, encoder) -> list[str]:
    from ..prompt.query import check_texts
    return check_texts(list(texts), encoder, "--query")


def run_demo(data: str | Path | None = None, scans: str | None = None, ckpt: Path | None = None,
             queries: list[str] | None = None, out: str | Path = "out/demo", progress: bool = True,
             log: Callable[[str], None] = print, overwrite: bool = False) -> tuple[dict, Path]:
    """The demo on ``scans`` (see :func:`resolve_scans`) of ``data`` (default: the shipped
    sample): pseudo-label, predict with ``ckpt`` (default: the shipped checkpoint; absent ->
    the lifted baseline alone), evaluate, write figures, ``report.md`` and ``results.json`` to
    ``out`` (new, empty or the demo's own unless ``overwrite``: :func:`~sal_lite.utils.claim_out_dir`).
    Returns (results, report path)."""
    from tqdm.auto import tqdm

    from ..data import load_sequence
    from ..data.checks import check_sequence
    from ..tokens import get_encoder
    t0, out = time.perf_counter(), Path(out)
    data = data or samples.kitti_sequence()
    seq = load_sequence(data)
    check_sequence(seq)
    scan_ids = resolve_scans(seq, scans)
    claim_out_dir(out, "demo", overwrite, OWN_FILES)              # before any computation
    encoder = get_encoder()
    queries = check_queries(queries or QUERIES, encoder)
    sal, msg = load_checkpoint_source(ckpt, encoder)
    log(msg)
    frames = [seq.frame(s, images=True, labels=True) for s in scan_ids]
    with tqdm(total=len(frames) * (2 if sal else 1) + 3, disable=not progress, unit="step") as bar:
        lifted = pseudo_label(frames, out, bar)
        if sal is not None:
            predict_all(frames, sal, out, bar)
        sources = {k: v for k, v in (("SAL", sal), ("lifted", lifted)) if v is not None}
        results = evaluate_all(seq, scan_ids, frames, sources, encoder, queries, bar)
        results["sources"] = sources
        results["meta"] = {"scans": scan_ids, "data": str(data), "encoder": encoder.name,
                           "checkpoint": str(ckpt or CKPT or samples.checkpoint("pseudo")) if sal else None,
                           "queries": queries}
        bar.set_description("figures + report")
        figures = write_figures(frames[0], results, out, encoder, queries)
        results["meta"]["seconds"] = round(time.perf_counter() - t0, 1)
        path = write_report(results, figures, out, msg)
        bar.update(1)
    return results, path


def predict_all(frames: list, sal: Callable, out: Path, bar) -> None:
    """Run the model on each frame (cached in ``sal``) and save ``out/predictions/<id>.npz``."""
    from ..lidar.pseudo_io import write_pseudo
    for f in frames:
        bar.set_description(f"SAL predict {f.scan_id}")
        inst, tok = sal(f)
        write_pseudo(out / "predictions" / f"{f.scan_id}.npz", inst, tok, {"source": "sal_model", "scan": f.scan_id})
        bar.update(1)


def evaluate_all(seq, scans, frames, sources: dict, encoder, queries, bar) -> dict:
    """Zero-shot table (+ without prompt engineering), class-agnostic PQ and query P/R per source;
    ``tables``: a :class:`~sal_lite.experiments.results.Results` (zero_shot, zero_shot_noeng,
    class_agnostic; percent)."""
    from . import prompt_engineering, zero_shot
    from .results import Row, Table, results
    from ..prompt.lps import evaluate_queries
    bar.set_description("zero-shot LPS")
    zs, text = zero_shot.zero_shot(seq, sources, encoder, scans)
    zs_ne, _ = prompt_engineering.without_prompt_engineering(seq, sources, encoder, scans)
    bar.update(1)
    bar.set_description("queries + class-agnostic PQ")
    agn = Table("class_agnostic", "Table 4", "class-agnostic PQ %, semantic oracle, frustum points; means over the "
                "classes present in GT (pq_19: over all 19)",
                tuple(Row(n, zero_shot.agnostic_values(zero_shot.model_scores(frames, src))) for n, src in sources.items()))
    q = {name: {t: vars(r) | {"precision": _num(r.precision), "recall": _num(r.recall)}
                for t, r in evaluate_queries(seq, src, queries, encoder, scans=scans).items()}
         for name, src in sources.items()}
    bar.update(1)
    return {"tables": results(zs, zs_ne, agn), "zero_shot_text": text, "queries": q}


def write_figures(frame, results: dict, out: Path, encoder, queries) -> list[str]:
    """Zero-shot class map (BEV), query figure and the zero-shot bar chart; returns file names."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..utils import atomic_write
    from ..viz import report as vr
    from .paper import TABLE4_ZERO_SHOT
    names = []
    for name, fig in (("zero_shot_bars.png", vr.zero_shot_bars(results["tables"]["zero_shot"], TABLE4_ZERO_SHOT)),
                      ("zero_shot_classes.png", vr.class_maps(frame, results["sources"], encoder))):
        atomic_write(out / name, lambda tmp: fig.savefig(tmp, dpi=80, bbox_inches="tight", format="png"))
        plt.close(fig)
        names.append(name)
    from ..viz.prompt import query_figure
    name, pm = query_source(frame, results["sources"], queries, encoder)
    fig = query_figure(frame, pm, queries,
                       title=f"scan {frame.scan_id}: any-text queries vs 'other', {name} instances ({encoder.name})")
    atomic_write(out / "queries.png", lambda tmp: fig.savefig(tmp, dpi=80, bbox_inches="tight", format="png"))
    plt.close(fig)
    return names + ["queries.png"]


def query_source(frame, sources: dict, queries, encoder) -> tuple[str, np.ndarray]:
    """(source name, (N,) per-point text index or -1) of the first source (SAL, then lifted)
    with any match on ``frame``; the last source if none matches."""
    from ..prompt.query import query, query_points
    for name, src in sources.items():
        inst, tok = src(frame)
        pm = query_points(inst, query(tok, queries, encoder))
        if (pm >= 0).any():
            break
    return name, pm


def _pct(v) -> str:
    return "n/a" if v is None or v != v else f"{100 * v:.1f}"


def query_lines(q: dict) -> list[str]:
    lines = ["| source | query | TP | FP | FN | precision % | recall % |", "|---|---|---|---|---|---|---|"]
    for src, per in q.items():
        for t, r in per.items():
            lines.append(f"| {src} | {t} | {r['tp']} | {r['fp']} | {r['fn']} | {_pct(r['precision'])} | {_pct(r['recall'])} |")
    return lines


def headline(results: dict) -> str:
    """The numbers the demo prints: zero-shot PQ (present classes) per source, full cloud and frustum."""
    zs, parts = results["tables"]["zero_shot"], []
    for src in ("SAL", "lifted"):
        if f"{src}/full" in zs:
            parts.append(f"{src}: zero-shot PQ full cloud {zs.value(f'{src}/full', 'semantic_kitti/pq'):.1f} "
                         f"(super-classes {zs.value(f'{src}/full', 'super/pq'):.1f}), frustum "
                         f"{zs.value(f'{src}/frustum', 'semantic_kitti/pq'):.1f}")
    return "\n".join(parts)


def write_report(results: dict, figures: list[str], out: Path, msg: str) -> Path:
    """``out/report.md`` and ``out/results.json`` (:mod:`sal_lite.experiments.results` layout;
    the queries and run facts in its ``meta``), atomically."""
    from .paper import ORDERINGS, TABLE4_ZERO_SHOT
    from .report import markdown_table, ordering_rows
    from .results import Results, write_results
    from ..utils import atomic_write
    meta, tables = results["meta"], results["tables"]
    zs = [o for o in ORDERINGS if o.group.startswith("zero-shot")]
    agn = tables["class_agnostic"]
    not_run = () if "SAL" in agn else ("SAL/frustum", "SAL/full")     # no SAL checkpoint: its rows "not measured"
    md = [f"# sal_lite demo report", "",
          f"Scans {', '.join(meta['scans'])} of `{meta['data']}`; text encoder {meta['encoder']}; "
          f"{meta['seconds']:.0f} s.", "", msg, "",
          "## Zero-shot lidar panoptic segmentation (paper Table 4)", "",
          "Means over the classes present in the GT, percent.", "", "```", results["zero_shot_text"], "```", "",
          "Paper Table 4 (PQ, SemanticKITTI val): " + ", ".join(f"{k} {v}" for k, v in TABLE4_ZERO_SHOT.items()), "",
          "## Class-agnostic PQ (semantic oracle, frustum; classes present in GT, all 19 in brackets)", ""]
    md += [f"- {r.variant}: PQ {r['pq']:.1f} ({r['pq_19']:.1f})" for r in agn.rows]
    md += ["", "## Any-text queries (against 'other'; instance P/R vs synthetic names)", ""] + query_lines(results["queries"])
    md += ["", "## The paper's zero-shot orderings", "", markdown_table(ordering_rows(tables, zs, not_run=not_run)), "", "## Figures", ""]
    md += [f"![{f}]({f})" for f in figures]
    atomic_write(out / "report.md", ("\n".join(md) + "\n").encode())
    extra = {"zero_shot_text": results["zero_shot_text"], "queries": results["queries"], **meta}
    write_results(out / "results.json", Results(tables.tables, json.loads(json.dumps(extra, default=_json))))
    return out / "report.md"


def _num(v: float) -> float | None:
    return None if v != v else float(v)


def _json(o):
    if isinstance(o, float) and math.isnan(o):
        return None
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    raise TypeError(type(o).__name__)

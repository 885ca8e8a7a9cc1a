"""Paper Table 2 on the classroom preset: the number of decoder queries and the amount of training data.

Paper Table 2 (LaTeX ``tab:ablation_num_queries``, "Scaling"): with GT labels 100 / 200 / 300 queries
give 67.8 / 67.9 / 69.0 PQ, with pseudo-labels (+FrankenFrustum mix) 53.9 / 60.8 / 62.8 — more queries
help the pseudo-trained model, mostly on stuff (PQ^St 47.8 -> 58.3), and hardly the GT-trained one; a
*bigtrain* set (SemanticKITTI train + test, pseudo-labelled) adds +2.5 (65.3).

Classroom rows (every one is a Table 1 variant of :mod:`.partial_labels`, trained by the same
:func:`~.partial_labels.train_variant`, evaluated on the same 12 validation scans with the same
class-agnostic PQ). The query and data rows train the *sparse* recipe (:data:`SPARSE_GT` /
:data:`SPARSE_MIX`: 4096 sampled loss points, targets from 50 points, stitched clouds capped at 100
targets), so they compare with the ``*_sparse`` rows:

* ``gt_q100`` / ``gt_sparse``: GT labels, 100 / 300 queries;
* ``mix_q100`` / ``mix_sparse``: pseudo-labels, +FrankenFrustum (mix), 100 / 300 queries;
* ``bigtrain``: ``mix_sparse`` on twice the rendered streets (32 instead of 16: 396 scans instead of 204)
  for half the epochs, i.e. the **same number of steps** (990 vs 1020) — the classroom budget
  (≤ 20 min on 2 cores) does not allow twice the steps, so this row measures more data at the same
  compute, not the paper's longer training on more data;
* ``gt_long`` / ``mix_long`` (ours, not in the paper): the sparse recipes for twice the steps (20
  epochs, 2040 steps): does more compute close the pseudo / GT gap?
* ``gt`` / ``mix`` (Table 1's rows, the shipped ``sal_classroom_gt.pt`` / ``sal_classroom_pseudo.pt``):
  the classroom preset, i.e. the sparse recipes with denser supervision: 4x the sampled loss points
  (16 384 per cloud), targets from 10 points up instead of 50 and, in stitched clouds, no cap on them;
  ``mix_pts`` (ours): only the 4x loss points; ``mix_small``: only the small, uncapped targets. The same
  1020 steps: these rows measure how much of the student's underfitting is supervision per step.
  Results: ``sal_lite/assets/README.md``, ``docs/research_log.md``.

The paper's 200-query rows are not trained (the issue asks for 100 vs 300). Streets
60 016-60 031 are the extra training streets (disjoint from every other seed in use, see
:mod:`.streets`).

    python -m sal_lite table2 --jobs 2                   # trains every row but gt / mix (2 at a time), evaluates
    python -m sal_lite table2 --evaluate-only --ship     # re-evaluates runs/table2/*.pt (rows without one: kept
                                                         # from the shipped JSON), copies the JSON to assets
    python -m sal_lite table2 --fresh 31415 77001        # every row on two streets nobody tuned on

Writes ``<out-dir>/table2.json`` (:mod:`.results` layout, table ``scaling``).
"""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import torch

from ..data import frustum_mask, samples
from ..data.samples import val_frames
from ..utils import atomic_write
from .paper import TABLE2_PQ
from .partial_labels import (METRIC, PAPER_FF_TARGETS, SCALE_EPOCHS, SHIPPED, _agnostic, _class_pq, _pq, cli_command,
                             flat, pq_dict, predict_frames, run_jobs)
from .results import Row, Table, read_results, results, write_results
from .streets import DEFAULT_ROOT, SCANS_PER_STREET, TRAIN_STREETS, street, streets, val_street_frames

BIG_STREETS = tuple(range(TRAIN_STREETS[0], TRAIN_STREETS[0] + 2 * len(TRAIN_STREETS)))   # 60 000-60 031


#: row -> (Table 1 variant, decoder queries, training streets, epochs); the one definition of the table
ROWS: dict[str, tuple[str, int, tuple[int, ...], int]] = {
    "gt_q100": ("gt", 100, TRAIN_STREETS, SCALE_EPOCHS),         # sparse recipe (ROW_EXTRA)
    "gt_sparse": ("gt", 300, TRAIN_STREETS, SCALE_EPOCHS),       # the sparse recipe, 300 queries
    "mix_q100": ("mix", 100, TRAIN_STREETS, SCALE_EPOCHS),
    "mix_sparse": ("mix", 300, TRAIN_STREETS, SCALE_EPOCHS),     # the sparse recipe, 300 queries
    "bigtrain": ("mix", 300, BIG_STREETS, SCALE_EPOCHS // 2),    # twice the data, the same steps
    "gt_long": ("gt", 300, TRAIN_STREETS, 2 * SCALE_EPOCHS),     # ours (not in the paper): twice the steps
    "mix_long": ("mix", 300, TRAIN_STREETS, 2 * SCALE_EPOCHS),
    "mix_pts": ("mix", 300, TRAIN_STREETS, SCALE_EPOCHS),        # ours: the sparse recipe with only the 4x loss points
    "mix_small": ("mix", 300, TRAIN_STREETS, SCALE_EPOCHS),      # ours: ... with only the small, uncapped targets
    "gt": ("gt", 300, TRAIN_STREETS, SCALE_EPOCHS),              # = Table 1 gt (shipped; dense supervision)
    "mix": ("mix", 300, TRAIN_STREETS, SCALE_EPOCHS),            # = Table 1 mix (shipped; dense supervision)
}

#: TrainConfig overrides of a row over its Table 1 variant: the sparse recipe (4096 sampled loss points,
#: targets from 50 points, stitched clouds capped at the paper's 100 targets), and the two halves of the
#: denser supervision of the classroom preset (ours, not in the paper): 4x
#: the loss points (16 384 per cloud), targets from 10 points up and, stitched, no cap on their number
SPARSE_GT = {"loss_points": 4096, "min_target_points": 50}
SPARSE_MIX = SPARSE_GT | {"max_targets": PAPER_FF_TARGETS}
MORE_POINTS = {"loss_points": 16384}
SMALL_TARGETS = {"min_target_points": 10, "max_targets": 0}
ROW_EXTRA: dict[str, dict] = {"gt_q100": SPARSE_GT, "gt_sparse": SPARSE_GT, "gt_long": SPARSE_GT,
                              "mix_q100": SPARSE_MIX, "mix_sparse": SPARSE_MIX, "bigtrain": SPARSE_MIX,
                              "mix_long": SPARSE_MIX, "mix_pts": SPARSE_MIX | MORE_POINTS,
                              "mix_small": SPARSE_MIX | SMALL_TARGETS}


def row_queries(name: str) -> int | None:
    """The row's number of queries when it differs from the preset's (300), else None."""
    from ..model.presets import get_preset
    _, q, _, _ = ROWS[name]
    return None if q == get_preset("classroom").model.num_queries else q


def street_dirs(name: str, root: str | Path = DEFAULT_ROOT) -> tuple[Path, ...]:
    return tuple(Path(root) / f"street{s}" for s in ROWS[name][2])


def checkpoint(out_dir: str | Path, name: str) -> Path:
    """Where row ``name``'s model is: the shipped asset for ``gt`` / ``mix``, else ``out_dir/<name>.pt``."""
    return samples.assets_dir() / f"{SHIPPED[name]}.pt" if name in SHIPPED else Path(out_dir) / f"{name}.pt"


def command(name: str, out: str | Path | None = None, root: str | Path = DEFAULT_ROOT) -> str:
    """The ``python -m sal_lite train`` command line that trains row ``name`` into ``out`` (default: where
    ``table2`` writes it, ``runs/table2/<name>.pt``; for the shipped rows where ``table1`` trained them,
    ``runs/table1/<name>.pt``, before ``--ship`` copied them into the assets)."""
    variant, _, _, epochs = ROWS[name]
    out = out or Path("runs/table1" if name in SHIPPED else "runs/table2") / f"{name}.pt"
    return "python -m sal_lite " + " ".join(cli_command(variant, out, streets=street_dirs(name, root), epochs=epochs,
                                                         queries=row_queries(name), extra=ROW_EXTRA.get(name)))


def train_rows(names, out_dir: str | Path, root: str | Path = DEFAULT_ROOT, jobs: int = 2) -> dict[str, dict]:
    """Train the rows ``names`` that are not shipped (streets built first), ``jobs`` at a time."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    todo = []
    for name in names:
        if name in SHIPPED:
            continue
        variant, _, seeds, epochs = ROWS[name]
        streets(seeds, root)
        todo.append(dict(key=name, name=variant, seq_dir=str(samples.kitti_sequence()),
                         pseudo_root=str(samples.pseudo_root()), out=str(out_dir / f"{name}.pt"), epochs=epochs,
                         streets=tuple(map(str, street_dirs(name, root))), queries=row_queries(name),
                         extra=ROW_EXTRA.get(name)))
    return run_jobs(todo, jobs) if todo else {}


#: the (pseudo-trained, GT-trained) pairs whose ratio :func:`fresh_streets` prints (paper: 0.91)
PAIRS = (("mix", "gt"), ("mix_sparse", "gt_sparse"), ("mix_long", "gt_long"))


def fresh_streets(seeds, out_dir: str | Path = Path("runs/table2"), root: str | Path = DEFAULT_ROOT,
                  names=tuple(ROWS)):
    """Every trained row on streets rendered with ``seeds`` (built under ``root`` if absent; use seeds
    nobody tuned on, e.g. 31 415 and 77 001): class-agnostic PQ (Table 1's evaluation, classes present)
    on the full cloud and in the frustum of all 12 scans of each street, beside the pseudo-labels'
    frustum PQ; prints the pseudo / GT ratio of each of :data:`PAIRS`. Writes
    ``out_dir/table2_fresh.json`` (table ``scaling_fresh``, one row per model plus ``pseudo_labels``)."""
    from ..data import load_sequence
    from ..model.sources import label_source
    from .streets import pseudo_dir_of, sequence_of
    torch.set_num_threads(1)
    out_dir, vals = Path(out_dir), {}
    for seed in seeds:
        d = street(seed, root)
        seq = load_sequence(sequence_of(d))
        frames = [seq.frame(sid, images=False, labels=True) for sid in seq.scan_ids]
        fr = [frustum_mask(f) for f in frames]
        labels = label_source(pseudo_dir_of(d))
        vals.setdefault("pseudo_labels", {})[f"{seed}/frustum"] = pq_dict([labels(f)[0] for f in frames], frames,
                                                                          fr)["pq_present"]
        print(f"street {seed} ({len(frames)} scans): pseudo-labels frustum {vals['pseudo_labels'][f'{seed}/frustum']:.1f}")
        for name in names:
            ck = checkpoint(out_dir, name)
            if not ck.is_file():
                continue
            preds = predict_frames(ck, frames)
            v = vals.setdefault(name, {})
            v[f"{seed}/full"], v[f"{seed}/frustum"] = (pq_dict(preds, frames, m)["pq_present"] for m in (None, fr))
            print(f"  {name:9s} full {v[f'{seed}/full']:5.1f}  frustum {v[f'{seed}/frustum']:5.1f}", flush=True)
        for a, b in PAIRS:
            if a in vals and b in vals:
                print(f"  {a} / {b}, full cloud: {vals[a][f'{seed}/full'] / max(vals[b][f'{seed}/full'], 1e-9):.2f} "
                      f"(paper 0.91)")
    rows = tuple(Row(n, v, {"command": command(n) if n in ROWS else None}) for n, v in vals.items())
    res = results(Table("scaling_fresh", "Table 2 rows on never-tuned streets", METRIC, rows),
                  meta={"streets": [int(s) for s in seeds], "streets_root": str(root)})
    write_results(out_dir / "table2_fresh.json", res)
    return res


def _shipped_rows() -> dict[str, Row]:
    """The rows of the shipped ``table2_classroom.json`` (none if it is absent)."""
    path = samples.assets_dir() / samples.TABLE2_FILE
    if not path.is_file():
        return {}
    return {r.variant: r for r in read_results(path)["scaling"].rows}


def run_table2(out_dir: str | Path = Path("runs/table2"), names=tuple(ROWS), jobs: int = 2,
               evaluate_only: bool = False, ship_assets: bool = False, streets_root: str | Path | None = None):
    """Train (unless ``evaluate_only``) and evaluate the rows on Table 1's 12 validation scans; write
    ``out_dir/table2.json`` (``ship_assets``: also ``sal_lite/assets/table2_classroom.json``)."""
    from ..model.train import log_paths
    out_dir, root = Path(out_dir), Path(streets_root or DEFAULT_ROOT)
    runs_path = out_dir / "runs.json"
    new = {} if evaluate_only else train_rows(names, out_dir, root, jobs)
    runs = (json.loads(runs_path.read_text()) if runs_path.is_file() else {}) | new
    if new:
        atomic_write(runs_path, json.dumps(runs, indent=1).encode())
    torch.set_num_threads(1)
    frames = val_frames() + val_street_frames(root)
    shipped = _shipped_rows()
    rows = []
    for name in ROWS:
        ck = checkpoint(out_dir, name)
        if not ck.is_file():
            if name in shipped:                  # trained elsewhere and shipped: keep its measured values; its
                row = shipped[name]              # command in today's flags (ROW_EXTRA: the same training)
                rows.append(Row(name, row.values, dict(row.info, command=command(name, None, root))))
                print(f"{name:9s} no checkpoint in {out_dir}: row kept from the shipped {samples.TABLE2_FILE}",
                      flush=True)
            continue
        preds = predict_frames(ck, frames)
        full = _agnostic(preds, frames)  # Table 1's evaluation; things / stuff: present classes
        ev = {"full": _pq(full) | {"pq_things": round(100 * full.pq_things_present, 2),
                                   "pq_stuff": round(100 * full.pq_stuff_present, 2)},
              "frustum": pq_dict(preds, frames, [frustum_mask(f) for f in frames]), "class_full": _class_pq(full)}
        _, q, seeds, epochs = ROWS[name]
        log = log_paths(ck)[1]                   # the training log beside the checkpoint: one row per step
        info = {"command": command(name, None if name in SHIPPED else ck, root), "queries": q,
                "train_streets": len(seeds), "epochs": epochs,
                "train_scans": len(samples.TRAIN_SCANS) + SCANS_PER_STREET * len(seeds),
                "steps": len(json.loads(log.read_text())) if log.is_file() else None,
                "paper_pq": TABLE2_PQ.get(name), **runs.get(name, {})}
        rows.append(Row(name, flat(ev), info))
        r = rows[-1]
        print(f"{name:9s} {q:3d} queries, {info['train_scans']} scans: full PQ {r['full/pq_present']:.1f} "
              f"(things {r['full/pq_things']:.1f}, stuff {r['full/pq_stuff']:.1f}), "
              f"frustum {r['frustum/pq_present']:.1f} (paper {TABLE2_PQ.get(name, '-')})", flush=True)
    t = Table("scaling", "Table 2", METRIC, tuple(rows))
    meta = {"preset": "classroom", "val_scans": [f.scan_id for f in frames], "paper_table": "Table 2 "
            "(tab:ablation_num_queries)", "streets_root": str(root)}
    res = results(t, meta=meta)
    path = out_dir / "table2.json"
    write_results(path, res)
    if ship_assets:
        shutil.copyfile(path, samples.assets_dir() / samples.TABLE2_FILE)
    return res

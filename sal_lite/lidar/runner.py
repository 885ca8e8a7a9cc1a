"""Dataset runner and CLI ``python -m sal_lite pseudo-label`` (paper Alg. 1 over a dataset,
App. B, Table B.5 caption: "we can pseudo-label datasets in 1-3 days using a compute cluster").

``python -m sal_lite pseudo-label --data DIR --out DIR [--preset classroom|paper]
[--backend litesam|classical|sam] [--clip liteclip|openclip] [--refine replace|filter|none]
[--workers N] [--shard K/N]``

* every scan of ``DIR/sequences/*/`` (or of ``DIR`` itself if it is one sequence folder)
  becomes ``OUT/sequences/XX/pseudo/NNNNNN.npz`` (format: :mod:`sal_lite.lidar.pseudo_io`),
  written atomically (temp file + rename), so a killed run never leaves a corrupt file;
* resumable: a scan whose file exists, reads back valid and was made with the same
  settings from the same inputs (SHA-256 of the scan, calibration and images) and model
  weights (SHA-256 of the checkpoints), all stored in the settings, is skipped; an unreadable file is redone; a file made with *different*
  settings stops the run (``--overwrite`` redoes it instead);
* ``--workers N`` processes scans in N processes; ``--shard K/N`` (K = 0..N-1) takes every
  N-th scan starting at K of the sorted scan list, so N machines (a SLURM job array:
  ``--shard $SLURM_ARRAY_TASK_ID/$SLURM_ARRAY_TASK_COUNT``) split a dataset with no
  coordination beyond the shared output folder;
* per-scan stage timings are logged and appended to ``OUT/logs/pseudo_label_timings.jsonl``
  (one JSON line per scan written; not in the ``.npz``, so the same inputs and seed give
  byte-identical files); a shard summary (counts, mean seconds per stage) goes to
  ``OUT/logs/pseudo_label_shardKofN.json``;
* ``--out`` is refused if it holds files that are not this command's
  (:func:`~sal_lite.utils.claim_out_dir`; ``--overwrite`` writes into it anyway), except when
  it is the ``--data`` root itself (``sequences/XX/pseudo/`` beside the scans, where
  ``train --labels pseudo`` looks by default), and a
  lock file ``OUT/.sal_lite.lock.shardKofN`` (pid, host, command) makes a second run of the
  same shard refuse while the first is alive (a dead run's lock is taken over);
* SIGINT / SIGTERM (Ctrl-C, also to the whole process group) stop the dispatching: scans
  being labelled (at most one per worker) finish and are written, the others are left for the rerun, which
  resumes; one line ``interrupted: N of M scans written; ...`` and exit 130 / 143.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import logging
import os
import time
from concurrent.futures import FIRST_COMPLETED, BrokenExecutor, ProcessPoolExecutor, wait
from dataclasses import asdict
from multiprocessing import get_context
from pathlib import Path
from typing import Callable

import numpy as np

from ..data.checks import check_sequence, load_frame
from ..errors import Interrupted, UserError
from ..utils import (LOCK_NAME, DeferredSignals, OutputLock, atomic_write, claim_out_dir, ensure_writable_dir,
                     ignore_signals_in_worker, nonneg_int, positive_int, remove_stale_temps)
from .engine import (STAGE_KEYS, EngineConfig, build_stages, get_config, model_fingerprint,
                     pseudo_label_scan)
from .pseudo_io import pseudo_path, read_pseudo, write_pseudo

log = logging.getLogger(__name__)
Task = tuple[str, str, str]            # (sequence name, sequence folder, scan id)
_WORKER: dict = {}                     # per-process stages and sequence cache
#: the files pseudo-label writes under --out (a folder made before the marker file is its own)
OWN_FILES = ("sequences/*/pseudo/*.npz", "sequences/*/pseudo/.*.tmp*", "logs/pseudo_label_*")
TIMINGS_LOG = "logs/pseudo_label_timings.jsonl"


def find_tasks(data: str | Path) -> list[Task]:
    """All (sequence, folder, scan id) of a dataset folder, sorted."""
    data = Path(data)
    if data.exists() and not data.is_dir():
        raise NotADirectoryError(f"--data {data}: expected a dataset folder, got a file")
    if (data / "velodyne").is_dir():
        seqs = [data]
    else:
        seqs = sorted(p.parent for p in (data / "sequences").glob("*/velodyne") if p.is_dir())
    if not seqs:
        raise FileNotFoundError(f"{data}: no sequences/XX/velodyne/ folders and no velodyne/ folder; "
                                f"expected a SemanticKITTI-layout dataset")
    tasks = [(s.name, str(s), p.stem) for s in seqs for p in sorted((s / "velodyne").glob("*.bin"))]
    if not tasks:
        raise FileNotFoundError(f"{data}: expected scans velodyne/NNNNNN.bin, got none in "
                                f"{', '.join(str(s / 'velodyne') for s in seqs[:3])}")
    return tasks


def parse_shard(text: str) -> tuple[int, int]:
    """"K/N" -> (K, N) with 0 <= K < N."""
    try:
        k, n = (int(v) for v in text.split("/"))
    except ValueError:
        raise ValueError(f"--shard must look like K/N (e.g. 0/4), got {text!r}") from None
    if n < 1 or not 0 <= k < n:
        raise ValueError(f"--shard {text}: need N >= 1 and 0 <= K < N (K counts from 0)")
    return k, n


_DEFAULTS = json.loads(json.dumps(asdict(EngineConfig())))


def _stored_config(settings: dict) -> dict:
    """A file's engine config, settings added since it was written at their defaults ({} if none stored)."""
    return {**_DEFAULTS, **settings["config"]} if settings.get("config") else {}


def _same_config(settings: dict, config: EngineConfig) -> bool:
    """Whether a file's stored engine config is ``config`` (mask backend aliases are one backend:
    files written before the rename say ``"offline"`` for ``"classical"``; a setting added to
    :class:`EngineConfig` after a file was written counts as its default there, e.g.
    ``points_per_side`` None = the mask preset's grid, which every older file used)."""
    from ..masks import ALIASES
    stored = _stored_config(settings)
    if "mask_backend" in stored:
        stored["mask_backend"] = ALIASES.get(stored["mask_backend"], stored["mask_backend"])
    want = json.loads(json.dumps(asdict(config)))
    want["mask_backend"] = ALIASES.get(want["mask_backend"], want["mask_backend"])
    return want == stored


def input_files(folder: str | Path, sid: str) -> list[Path]:
    """The files a scan's pseudo-labels depend on: the ``.bin``, the rig calibration
    (``calib.txt`` / ``cameras.json``, ``layout.json``) and the scan's camera images
    (``.png``, ``.jpg`` or ``.jpeg``)."""
    from ..data.kitti import IMAGE_EXTENSIONS, read_cameras_json
    folder = Path(folder)
    files = [folder / "velodyne" / f"{sid}.bin"]
    files += [folder / c for c in ("calib.txt", "cameras.json", "layout.json") if (folder / c).is_file()]
    dirs = ["image_2"]
    if (folder / "cameras.json").is_file():
        dirs = [d for _, d in read_cameras_json(folder / "cameras.json")]
    return files + [folder / d / f"{sid}{e}" for d in dirs for e in IMAGE_EXTENSIONS
                    if (folder / d / f"{sid}{e}").is_file()]


def inputs_sha256(folder: str | Path, sid: str) -> str:
    """One SHA-256 over the names and bytes of :func:`input_files` (stored in the settings)."""
    h = hashlib.sha256()
    for f in input_files(folder, sid):
        h.update(f.relative_to(folder).as_posix().encode() + b"\0" + f.read_bytes())
    return h.hexdigest()


def check_done(path: Path, folder: str | Path, sid: str, config: EngineConfig, overwrite: bool,
               models: dict | None = None) -> bool:
    """True if ``path`` is a finished, valid file of this config made from these very inputs
    (same scan, calibration and images: SHA-256) and model weights (``models``, see
    :func:`~sal_lite.lidar.engine.model_fingerprint`) -> skip it; False -> (re)do it."""
    if not path.is_file():
        return False
    try:
        from ..data.kitti import read_layout
        row = 4 * read_layout(folder)["point_columns"]                   # bytes per point
        _, _, settings = read_pseudo(path, (Path(folder) / "velodyne" / f"{sid}.bin").stat().st_size // row)
    except ValueError as e:
        log.warning("redoing %s: %s", path, e)
        return False
    if settings.get("inputs_sha256") != inputs_sha256(folder, sid):
        log.warning("redoing %s: its scan, calibration or images changed since it was made", path)
        return False
    if models is not None and settings.get("models") != models:
        log.warning("redoing %s: it was made with other model weights", path)
        return False
    if _same_config(settings, config) or overwrite:
        return not overwrite
    have, want = _stored_config(settings), json.loads(json.dumps(asdict(config)))
    diff = [f"{k}: {have.get(k)} -> {want.get(k)}" for k in sorted(set(have) | set(want)) if have.get(k) != want.get(k)]
    raise UserError(f"{path} was made with different settings ({'; '.join(diff[:6])}); "
                    f"use another --out or --overwrite")


def die_with_parent(parent_pid: int, poll_s: float = 1.0) -> None:
    """Make this (worker) process exit when the process ``parent_pid`` dies, even by SIGKILL.

    Linux: ``prctl(PR_SET_PDEATHSIG, SIGKILL)``; everywhere: a daemon thread that polls the
    parent pid every ``poll_s`` seconds and exits the process once it has changed.
    """
    import ctypes
    import signal
    import threading
    try:
        ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGKILL))   # 1 = PR_SET_PDEATHSIG
    except (OSError, AttributeError):                                     # not Linux
        pass
    if os.getppid() != parent_pid:                  # the parent died before prctl took effect
        os._exit(1)

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(poll_s)
        os._exit(1)
    threading.Thread(target=watch, name="die-with-parent", daemon=True).start()


def check_weights(config: EngineConfig) -> None:
    """Before any scan, in the parent process (a worker's failure would only read "process
    pool broken"): the LiteCLIP and LiteSAM weights load, and a SAM weights file named in
    ``config`` exists. Raises naming the file."""
    if config.token_backend == "liteclip":
        from ..tokens.liteclip import LiteCLIPEncoder
        LiteCLIPEncoder.load(config.clip_checkpoint)
    if config.mask_backend == "litesam":
        from ..masks.litesam import load_litesam
        load_litesam(config.sam_checkpoint)
    sam = config.sam_checkpoint if config.mask_backend == "sam" else None
    if sam and not Path(sam).is_file():
        raise FileNotFoundError(f"--sam-checkpoint {sam}: SAM weights file not found")


def _init(factory: Callable, config: EngineConfig, threads: int | None,
          parent_pid: int | None = None) -> None:
    """Per-process set-up: stages, config, sequence cache (pool workers: die with the parent,
    ignore SIGINT / SIGTERM: the parent stops the run)."""
    if parent_pid is not None:
        ignore_signals_in_worker()
        die_with_parent(parent_pid)
    if threads:
        import torch
        torch.set_num_threads(threads)
    _WORKER.clear()
    _WORKER.update(stages=factory(config), config=config, seqs={}, models=model_fingerprint(config))


def process_scan(task: Task, out: str) -> dict:
    """Pseudo-label one scan and write its file (in a worker or in-process)."""
    from ..data.kitti import load_sequence
    name, folder, sid = task
    seqs = _WORKER["seqs"]
    if folder not in seqs:
        seqs[folder] = load_sequence(folder)
    t0 = time.perf_counter()
    frame = load_frame(seqs[folder], sid, images=True, labels=False)
    load_s = time.perf_counter() - t0
    res = pseudo_label_scan(frame, _WORKER["stages"], _WORKER["config"], sequence=seqs[folder],
                            cache=_WORKER.setdefault("prepare", {}))
    path = pseudo_path(out, name, sid)
    remove_stale_temps(path)                      # a killed attempt's; never a live writer's
    settings = res.settings(_WORKER["config"]) | {
        "inputs_sha256": inputs_sha256(folder, sid), "models": _WORKER["models"], "sequence": name}
    write_pseudo(path, res.instance, res.tokens, settings)
    return {"scan": f"{name}/{sid}", "timings": res.stats["timings"] | {"load": round(load_s, 4)},
            "n_instances": res.stats["n_instances"], "warnings": res.stats["warnings"]}


def pending_tasks(tasks: list[Task], out: str | Path, config: EngineConfig, overwrite: bool = False
                  ) -> tuple[list[Task], int]:
    """Split tasks into (to do, number already finished and verified)."""
    todo, done = [], 0
    models = model_fingerprint(config)
    for t in tasks:
        if check_done(pseudo_path(out, t[0], t[2]), t[1], t[2], config, overwrite, models):
            done += 1
        else:
            todo.append(t)
    return todo, done


def _failed(task: Task, e: BaseException) -> dict:
    log.error("scan %s/%s failed: %s: %s", task[0], task[2], type(e).__name__, e)
    return {"scan": f"{task[0]}/{task[2]}", "error": f"{type(e).__name__}: {e}"}


def _results(todo: list[Task], out: str, factory: Callable, config: EngineConfig, workers: int,
             signals: DeferredSignals):
    """Yield one result dict per scan, in-process (workers <= 1) or in a process pool.

    A scan that raises (e.g. a missing image) yields ``{"scan", "error"}``; the others go on
    (a broken pool, e.g. a killed worker: every scan left yields its error). Once ``signals`` has a signal no scan is started: in-process the current one finishes;
    in the pool at most ``workers`` scans are in flight (one per worker, none queued behind them),
    and those finish (and are yielded).
    """
    if workers <= 1:
        _init(factory, config, None)
        for t in todo:
            if signals.pending() is not None:
                return
            try:
                yield process_scan(t, out)
            except Exception as e:  # noqa: BLE001 - reported per scan, run goes on
                yield _failed(t, e)
        return
    pool = ProcessPoolExecutor(workers, mp_context=get_context("spawn"), initializer=_init,
                               initargs=(factory, config, 1, os.getpid()))
    queue, running = list(reversed(todo)), {}
    try:
        while queue or running:
            while queue and len(running) < workers and signals.signum is None:   # no backlog: a signal stops at once
                t = queue.pop()
                try:
                    running[pool.submit(process_scan, t, out)] = t
                except BrokenExecutor as e:                # a worker died: no scan can run
                    for t in [t, *reversed(queue)]:
                        yield _failed(t, e)
                    queue.clear()
            done, _ = wait(running, timeout=0.2, return_when=FIRST_COMPLETED)
            for f in done:
                t = running.pop(f)
                if f.cancelled():
                    continue
                try:
                    yield f.result()
                except Exception as e:  # noqa: BLE001
                    yield _failed(t, e)
            if signals.pending() is not None:
                queue.clear()
                running = {f: t for f, t in running.items() if not f.cancel()}
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def log_timings(out: str | Path, result: dict) -> None:
    """Append one scan's stage seconds to ``out/``:data:`TIMINGS_LOG` (one JSON line)."""
    path = Path(out) / TIMINGS_LOG
    path.parent.mkdir(parents=True, exist_ok=True)
    line = json.dumps({"scan": result["scan"], "timings": result["timings"],
                       "n_instances": result["n_instances"]}) + "\n"
    with open(path, "a") as f:                         # one write: shards can append at once
        f.write(line)


def read_timings(out: str | Path) -> dict[str, dict[str, float]]:
    """Scan ("XX/NNNNNN") -> its stage seconds: the last line of each scan in ``out/``
    :data:`TIMINGS_LOG`, or, for a file written by an older version (timings in its
    settings), from the file itself."""
    out, found = Path(out), {}
    log_file = out / TIMINGS_LOG
    if log_file.is_file():
        for line in log_file.read_text().splitlines():
            if line.strip():
                entry = json.loads(line)
                found[entry["scan"]] = entry["timings"]
    for f in sorted(out.glob("sequences/*/pseudo/*.npz")):
        key = f"{f.parent.parent.name}/{f.stem}"
        if key not in found:
            settings = read_pseudo(f)[2]
            if "timings" in settings:
                found[key] = settings["timings"]
    return found


def summarise(results: list[dict]) -> dict[str, float]:
    """Mean seconds per stage over the processed scans."""
    keys = ("load",) + STAGE_KEYS + ("total",)
    return {k: float(np.mean([r["timings"].get(k, 0.0) for r in results])) if results else 0.0 for k in keys}


def run_dataset(data: str | Path, out: str | Path, config: EngineConfig | None = None,
                workers: int = 1, shard: tuple[int, int] = (0, 1), overwrite: bool = False,
                progress: bool = True, stages_factory: Callable = build_stages) -> dict:
    """Pseudo-label every scan of shard ``K/N`` of ``data`` into ``out``; returns the summary.

    stages_factory(config) -> :class:`~sal_lite.lidar.engine.Stages` runs once per process
    (it must be picklable when ``workers > 1``). Raises FileExistsError for an ``out`` with
    files that are not pseudo-label's, UserError while another run holds this shard's lock,
    and :class:`~sal_lite.errors.Interrupted` after a SIGINT / SIGTERM (summary written).
    """
    config = config or get_config("classroom")
    k, n = shard
    tasks = find_tasks(data)[k::n]
    into_data = Path(out).resolve() == Path(data).resolve()        # pseudo/ beside the scans: train's default
    claim_out_dir(out, "pseudo-label", overwrite or into_data, OWN_FILES)   # before any computation
    for name, folder in dict.fromkeys((t[0], t[1]) for t in tasks):
        check_sequence(folder)
        ensure_writable_dir(pseudo_path(out, name, "x").parent, "--out")
    with OutputLock(out, f"{LOCK_NAME}.shard{k}of{n}"):
        return _run_locked(tasks, out, config, workers, (k, n), overwrite, progress, stages_factory)


def _run_locked(tasks: list[Task], out: str | Path, config: EngineConfig, workers: int,
                shard: tuple[int, int], overwrite: bool, progress: bool, stages_factory: Callable) -> dict:
    """:func:`run_dataset` once ``out`` is claimed and locked."""
    from tqdm.auto import tqdm
    from tqdm.contrib.logging import logging_redirect_tqdm
    k, n = shard
    todo, done = pending_tasks(tasks, out, config, overwrite)
    if todo and stages_factory is build_stages:
        check_weights(config)
    log.info("shard %d/%d: %d scans, %d already done, %d to do", k, n, len(tasks), done, len(todo))
    results, failed = [], []
    with logging_redirect_tqdm(), tqdm(total=len(todo), disable=not progress, unit="scan") as bar, \
            DeferredSignals() as signals:
        for r in _results(todo, str(out), stages_factory, config, workers, signals):
            bar.update(1)
            if "error" in r:
                failed.append(r)
                continue
            results.append(r)
            log_timings(out, r)
            log.info("%s: %d instances; %s", r["scan"], r["n_instances"],
                     " ".join(f"{s} {v:.2f}s" for s, v in r["timings"].items()))
    summary = {"shard": f"{k}/{n}", "scans": len(tasks), "skipped": done, "processed": len(results),
               "failed": failed,
               "mean_seconds": summarise(results), "config": asdict(config),
               "warnings": sum(len(r["warnings"]) for r in results),
               "empty": sum(r["n_instances"] == 0 for r in results), "interrupted": signals.signum}
    atomic_write(Path(out) / "logs" / f"pseudo_label_shard{k}of{n}.json",
                 json.dumps(summary, indent=1).encode())
    if signals.signum is not None:
        raise Interrupted(signals.signum, f"{done + len(results)} of {len(tasks)} scans written; "
                                          f"rerun the same command to resume")
    return summary


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", required=True, help="dataset folder (sequences/XX/...) or one sequence folder")
    p.add_argument("--out", required=True, help="output folder (pseudo-labels in sequences/XX/pseudo/)")
    p.add_argument("--preset", default="classroom", choices=["classroom", "paper"],
                   help="engine preset (sal_lite.lidar.engine.PRESETS); options below override it")
    p.add_argument("--backend", default=None, choices=["litesam", "classical", "sam", "offline"],
                   help="mask backend (default litesam, the learned stand-in for SAM; classical = the colour/edge hierarchy "
                        "it replaced; 'offline' = deprecated alias of classical)")
    p.add_argument("--sam-checkpoint", default=None,
                   help="SAM weights (--backend sam) or LiteSAM weights (default: the shipped litesam.pt)")
    p.add_argument("--clip", default=None, choices=["liteclip", "openclip"], help="token backend")
    p.add_argument("--clip-checkpoint", default=None, help="CLIP / LiteCLIP weights")
    p.add_argument("--refine", default=None, choices=["replace", "filter", "none"],
                   help="DBSCAN refinement (preset: replace)")
    p.add_argument("--erode-px", type=nonneg_int, default=None, help="image-erosion baseline (0 = off)")
    p.add_argument("--points-per-side", type=positive_int, default=None, metavar="N",
                   help="click grid of the mask generator, N x N (litesam / sam; default: the preset's, Table A.1: 32)")
    g = p.add_argument_group("ours, not in the paper (docs/design.md, 'Where stuff loses its label')")
    g.add_argument("--deskew", choices=("on", "off"), default=None,
                   help="motion-compensate each sweep to the camera instant before unprojection, from the "
                        "sequence's poses and times (sal_lite.lidar.motion; default: the preset's)")
    g.add_argument("--calib-refine", choices=("edges", "none"), default=None,
                   help="refine each camera's rotation per sequence from lidar depth edges vs image edges "
                        "(sal_lite.lidar.calibration; default: the preset's)")
    p.add_argument("--workers", type=positive_int, default=1, help="processes (one scan each)")
    p.add_argument("--shard", default="0/1", help="K/N: this process does scans K, K+N, ... (K from 0)")
    p.add_argument("--overwrite", action="store_true", help="redo scans that already have a file")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    config = get_config(args.preset, mask_backend=args.backend, sam_checkpoint=args.sam_checkpoint,
                        token_backend=args.clip, clip_checkpoint=args.clip_checkpoint,
                        refine=args.refine, erode_px=args.erode_px, points_per_side=args.points_per_side,
                        deskew=None if args.deskew is None else args.deskew == "on",
                        calib_refine=args.calib_refine)
    s = run_dataset(args.data, args.out, config, args.workers, parse_shard(args.shard),
                    args.overwrite, not args.no_progress)
    print(f"shard {s['shard']}: {s['processed']} scans written, {s['skipped']} already done "
          f"(of {s['scans']}), {s['empty']} of them empty (no point labelled); {s['warnings']} warnings; "
          f"mean seconds per scan: "
          + ", ".join(f"{k} {v:.2f}" for k, v in s["mean_seconds"].items()))
    for f in s["failed"]:
        print(f"FAILED {f['scan']}: {f['error']}")
    return 1 if s["failed"] else 0

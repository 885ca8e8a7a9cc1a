"""Training the SAL model and the ``train`` command (paper §3.4, App. A.2, A.2.1, Table A.1).

Each step: per scan remove unlabelled points, FrankenFrustum (partial labels only; "mix" draws
copies from other scans), standard augmentations, forward, Hungarian matching, the weighted
loss of all decoder layers, AdamW, gradient clipping; lr × 0.1 at ``lr_drop``. Runs on CPU by
default, CUDA when present; under ``torchrun --nproc_per_node K python -m sal_lite train ...``
each process trains on every K-th scan with DistributedDataParallel (gloo on CPU, nccl on
CUDA) and rank 0 writes the checkpoint and the logs.

    python -m sal_lite train --preset classroom --data DIR --labels gt --out runs/sal.pt
    torchrun --nproc_per_node 2 -m sal_lite train --preset classroom --data DIR --labels pseudo --out runs/sal.pt
On a shared 2-core machine ``--threads 1`` is faster than torch's default (oversubscription).
Writes ``runs/sal.pt`` (each epoch), ``runs/sal.log.csv`` and ``runs/sal.log.json`` (one row
per step: epoch, step, lr, loss terms, seconds); ``--resume`` continues from ``runs/sal.pt``.
SIGINT / SIGTERM stop the run with one line naming the last finished epoch kept at ``--out``
(exit 130 / 143); a signal during a save waits until the checkpoint and both logs are written.
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import signal
import threading
import time
from pathlib import Path

import numpy as np
import torch

from ..errors import Interrupted, UserError
from ..utils import (DeferredSignals, atomic_write, ensure_writable_file, load_state, nonneg_float, nonneg_int,
                     positive_float, positive_int, probability, seed_everything, seed_int, torch_device)
from .augment import frankenfrustum, remove_unlabelled, standard_augment, unlabel_non_targets
from .data import LABELS, Sample, load_samples, load_street
from .infer import load_checkpoint
from .losses import NAMES, scan_loss
from .network import SALModel
from .presets import Preset, TrainConfig, get_preset
from .propagate import propagate_samples


def prepare(s: Sample, rng: np.random.Generator, pool: list[Sample], t: TrainConfig) -> Sample:
    """One training view of a scan: unlabelled removed, FrankenFrustum (partial labels,
    probability ``t.franken_p``, mix with ``t.franken_mix_p``), with ``t.drop_non_targets`` the
    segments that will not be targets removed too (:func:`unlabel_non_targets`), standard augmentations."""
    if not t.frustum_filter:                     # "naive": unlabelled points stay, as background
        if t.drop_non_targets:
            s = unlabel_non_targets(s, t.min_target_points, t.max_targets)
        return standard_augment(s, rng, t.rot, t.flip, t.scale, t.translate)
    s = remove_unlabelled(s)
    if s.partial and rng.random() < t.franken_p:
        s = frankenfrustum(s, rng, pool, mix=rng.random() < t.franken_mix_p)
    if t.drop_non_targets:
        s = remove_unlabelled(unlabel_non_targets(s, t.min_target_points, t.max_targets))
    return standard_augment(s, rng, t.rot, t.flip, t.scale, t.translate)


def token_dim_of(samples: list[Sample]) -> int:
    """Token size D of the labels (0 when they carry none); all scans must agree."""
    dims = {s.tokens.shape[1] for s in samples if s.tokens is not None}
    if len(dims) > 1:
        raise ValueError(f"training labels mix token sizes {sorted(dims)}")
    return dims.pop() if dims else 0


def train_step(model, opt, batch: list[Sample], t: TrainConfig, gen: torch.Generator, device) -> dict:
    """One optimiser step on a list of prepared samples; returns loss terms (floats)."""
    batch = [s for s in batch if len(s.points)]
    if not batch:
        return {}
    outs = model([torch.from_numpy(s.points).to(device) for s in batch])
    total, logs = 0.0, {n: 0.0 for n in NAMES}
    for s, o in zip(batch, outs):
        tok = torch.from_numpy(s.tokens).to(device) if s.tokens is not None else None
        loss, terms = scan_loss(o, torch.from_numpy(s.instance).to(device), tok, t.loss_weights, t.loss_points,
                                gen, t.min_target_points, background=not t.frustum_filter,
                                max_targets=t.max_targets)
        total = total + loss / len(batch)
        for n in NAMES:
            logs[n] += terms[n] / len(batch)
    opt.zero_grad(set_to_none=True)
    total.backward()
    torch.nn.utils.clip_grad_norm_(model.parameters(), t.grad_clip)
    opt.step()
    logs["loss"] = float(total.detach())
    return logs


def _dist() -> tuple[int, int]:
    """(rank, world size); initialises torch.distributed when launched by torchrun."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world > 1 and not torch.distributed.is_initialized():
        torch.distributed.init_process_group("nccl" if torch.cuda.is_available() else "gloo")
    return (torch.distributed.get_rank() if world > 1 else 0), world


def log_paths(out: Path) -> tuple[Path, Path]:
    return out.with_suffix(".log.csv"), out.with_suffix(".log.json")


def _core(model):
    return model.module if hasattr(model, "module") else model


def _save(out: Path, model, opt, sched, preset: Preset, token_dim: int, epoch: int, rows: list[dict]) -> None:
    """Checkpoint (``model``, ``optimizer``, ``scheduler``, ``preset``, ``token_dim``, ``epoch``) and the logs."""
    ck = {"model": _core(model).state_dict(), "optimizer": opt.state_dict(), "scheduler": sched.state_dict(),
          "preset": preset.to_dict(), "token_dim": token_dim, "epoch": epoch}
    csv_path, json_path = log_paths(out)
    def _csv(tmp):
        with open(tmp, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[0]) if rows else ["step"])
            w.writeheader()
            w.writerows(rows)
    with DeferredSignals() as held:              # checkpoint and its logs: all three or none replaced
        atomic_write(out, lambda tmp: torch.save(ck, tmp))
        atomic_write(json_path, json.dumps(rows, indent=0).encode())
        atomic_write(csv_path, _csv)
    if held.signum is not None:                  # delivered now, to the handlers in force (SIGINT: KeyboardInterrupt)
        signal.raise_signal(held.signum)


class _Terminated(BaseException):
    """SIGTERM during ``train`` (raised by run()'s handler, like KeyboardInterrupt for SIGINT)."""


#: hyper-parameters a resumed run may change (continuing for more epochs is what resume is for)
RESUME_MAY_CHANGE = ("train.epochs",)


def _flat(d: dict, prefix: str = "") -> dict:
    """Nested dict -> {"a.b": value} with JSON-normalised values (tuples become lists)."""
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out |= _flat(v, f"{prefix}{k}.")
        else:
            out[f"{prefix}{k}"] = json.loads(json.dumps(v))
    return out


def resume_differences(saved: dict, preset: Preset) -> list[str]:
    """``"key: saved -> requested"`` for each hyper-parameter of ``preset`` that differs from
    the checkpoint's ``saved`` preset dict (except :data:`RESUME_MAY_CHANGE`)."""
    from .presets import preset_from_dict
    a, b = _flat(preset_from_dict(saved).to_dict()), _flat(preset.to_dict())   # fields added since: defaults
    return [f"{k}: {a.get(k)} -> {b.get(k)}" for k in sorted(set(a) | set(b))
            if a.get(k) != b.get(k) and k not in RESUME_MAY_CHANGE]


def check_resume(out: Path, preset: Preset, force: bool = False) -> None:
    """Raise UserError naming ``out`` and the differing hyper-parameters if the checkpoint
    at ``out`` was trained with other settings than ``preset`` (``force``: allowed)."""
    if not out.is_file() or force:
        return
    diff = resume_differences(load_checkpoint(out)["preset"], preset)
    if diff:
        raise UserError(f"{out}: expected --resume with the checkpoint's hyper-parameters, got "
                        f"{len(diff)} changed ({'; '.join(diff[:6])}); --force to resume anyway")


def check_out(out: Path, resume: bool, overwrite: bool) -> None:
    """Before training: ``out`` is a writable file path, and an existing checkpoint there is
    only continued (``resume``) or replaced (``overwrite``) when asked."""
    ensure_writable_file(out, "--out")
    if out.exists() and not (resume or overwrite):
        raise FileExistsError(f"--out {out}: expected a new checkpoint path, got an existing "
                              f"checkpoint; --resume continues it, --overwrite replaces it")


def apply_train_config(opt, sched, t: TrainConfig, saved: dict, steps_per_epoch: int) -> None:
    """After loading a checkpoint's optimiser / scheduler state (which carries the *saved*
    lr, weight decay and lr-drop step), put the requested ``t`` values in force (``--resume
    --force``): the lr keeps the decay applied so far, scaled to ``t.lr``. Nothing changes
    when the three values equal the saved ones (a plain resume is bit-identical)."""
    from collections import Counter
    if all(saved.get(k) == getattr(t, k) for k in ("lr", "weight_decay", "lr_drop")):
        return
    saved_lr = float(saved.get("lr", t.lr)) or t.lr
    for g in opt.param_groups:
        g["lr"] = g["lr"] / saved_lr * t.lr
        g["initial_lr"], g["weight_decay"] = t.lr, t.weight_decay
    sched.base_lrs = [t.lr] * len(opt.param_groups)
    sched.milestones = Counter([t.lr_drop * steps_per_epoch])
    sched._last_lr = [g["lr"] for g in opt.param_groups]


def build(preset: Preset, token_dim: int, device, steps_per_epoch: int):
    """Model, AdamW and the step-wise lr drop (×0.1 at epoch ``lr_drop``)."""
    model = SALModel(preset.model, token_dim).to(device)
    t = preset.train
    opt = torch.optim.AdamW(model.parameters(), lr=t.lr, weight_decay=t.weight_decay)
    sched = torch.optim.lr_scheduler.MultiStepLR(opt, [t.lr_drop * steps_per_epoch], 0.1)
    return model, opt, sched


def train(preset: Preset, samples: list[Sample], out: str | Path, resume: bool = False,
          device: str | None = None, progress: bool = True, force: bool = False) -> list[dict]:
    """Train on ``samples`` with ``preset``; checkpoint + logs at ``out`` after each epoch.

    resume: continue from the checkpoint at ``out`` if there is one; its hyper-parameters must
    equal ``preset``'s except the epochs (:func:`check_resume`; ``force``: any may differ).
    With ``preset.train.seq_labels`` > 0 the partially labelled scans train on their sequence
    labels (:func:`sal_lite.model.propagate.propagate_samples`; the label factorial's recipe).

    Returns the per-step log rows (also in ``<out>.log.json`` / ``.csv``). Deterministic on
    CPU for a fixed ``preset.train.seed`` (augmentations and sampling seeded per epoch).
    """
    from tqdm import tqdm
    out, t = Path(out), preset.train
    if preset.model.segment_namer:
        raise ValueError(f"preset {preset.name!r}: model.segment_namer is fitted by refit-tokens after training, "
                         f"not by train; expected 0")
    device = device or ("cuda" if torch.cuda.is_available() else "cpu")
    rank, world = _dist()
    if t.seq_labels > 0:                             # every step on sequence labels
        samples = propagate_samples(samples, t.seq_labels, t.seq_radius)
    local = samples[rank::world]
    if not local:
        raise ValueError(f"no training scans for rank {rank} of {world} ({len(samples)} scans in total)")
    per_rank = -(-len(samples) // world)             # same step count on every rank (DDP)
    token_dim, spe = token_dim_of(samples), -(-per_rank // t.batch_size)
    seed_everything(t.seed)
    model, opt, sched = build(preset, token_dim, device, spe)
    start, rows = 0, []
    if resume and out.is_file():
        check_resume(out, preset, force)
        ck = load_checkpoint(out, preset.name, token_dim)
        load_state(model, ck["model"], out, "SAL model checkpoint")
        opt.load_state_dict(ck["optimizer"])
        sched.load_state_dict(ck["scheduler"])
        apply_train_config(opt, sched, t, ck["preset"]["train"], spe)
        start = int(ck["epoch"])
        rows = json.loads(log_paths(out)[1].read_text()) if log_paths(out)[1].is_file() else []
    if world > 1:
        model = torch.nn.parallel.DistributedDataParallel(model)
    model.train()
    bar = tqdm(total=(t.epochs - start) * spe, desc=f"train {preset.name}", disable=not progress or rank != 0)
    for epoch in range(start, t.epochs):
        rng = np.random.default_rng([t.seed, epoch, rank])
        gen = torch.Generator().manual_seed(t.seed * 1000 + epoch)
        order = rng.permutation(len(local))
        for i in range(spe):
            t0 = time.perf_counter()
            picks = [order[j % len(local)] for j in range(i * t.batch_size, min((i + 1) * t.batch_size, per_rank))]
            batch = [prepare(local[j], rng, samples, t) for j in picks]
            logs = train_step(model, opt, batch, t, gen, device)
            sched.step()
            rows.append({"epoch": epoch, "step": len(rows), "lr": opt.param_groups[0]["lr"],
                         **{k: round(v, 6) for k, v in logs.items()}, "seconds": round(time.perf_counter() - t0, 4)})
            bar.update(1)
            bar.set_postfix(loss=f"{logs.get('loss', float('nan')):.3f}")
        if rank == 0:
            _save(out, model, opt, sched, preset, token_dim, epoch + 1, rows)
    bar.close()
    return rows


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--preset", default="classroom", help="model/training preset: classroom | paper")
    p.add_argument("--data", required=True, help="sequence folder or root with sequences/XX")
    p.add_argument("--labels", choices=LABELS, default="pseudo",
                   help="training targets: pseudo-labels, GT, or GT inside the camera frustum only (partial-label oracle)")
    p.add_argument("--labels-root", default=None, help="root holding sequences/XX/pseudo (default: --data)")
    p.add_argument("--out", required=True, help="checkpoint path, e.g. runs/sal.pt (logs beside it)")
    existing = p.add_mutually_exclusive_group()
    existing.add_argument("--resume", action="store_true", help="continue from --out if it exists")
    existing.add_argument("--overwrite", action="store_true", help="replace an existing checkpoint at --out")
    p.add_argument("--force", action="store_true",
                   help="with --resume: continue even if hyper-parameters differ from the checkpoint's")
    p.add_argument("--epochs", type=positive_int, default=None, help="override the preset's epochs")
    p.add_argument("--limit", type=positive_int, default=None, help="at most this many scans per sequence")
    p.add_argument("--seed", type=seed_int, default=None, help="override the preset's seed")
    p.add_argument("--lr", type=positive_float, default=None, help="override the preset's learning rate")
    p.add_argument("--queries", type=positive_int, default=None, help="override the preset's number of queries Q")
    p.add_argument("--d-model", type=positive_int, default=None, metavar="D",
                   help="override the preset's decoder width (and so the mask-embedding size; the FFN is 2 x D; "
                        "classroom: 64)")
    p.add_argument("--pos-freqs", type=nonneg_int, default=None,
                   help="override the preset's Fourier position frequencies (0 = positions as xyz)")
    p.add_argument("--lr-drop", type=nonneg_int, default=None, help="override the preset's lr-drop epoch")
    p.add_argument("--loss-weights", type=nonneg_float, nargs=5, default=None, metavar="W",
                   help="override the loss weights: obj mask dice token token_aux")
    p.add_argument("--device", type=torch_device, default=None, help="cpu | cuda (default: cuda when available)")
    p.add_argument("--threads", type=nonneg_int, default=0, help="torch CPU threads (0 = torch default)")
    p.add_argument("--no-frustum-filter", action="store_true",
                   help="keep unlabelled points as background (paper Table 1 'naive')")
    p.add_argument("--loss-points", type=positive_int, default=None,
                   help="override the preset's points sampled per cloud for the mask losses (classroom: 16384)")
    p.add_argument("--max-targets", type=nonneg_int, default=None,
                   help="at most this many (largest) targets per cloud, 0 = all (the classroom rows; paper: 100 with "
                        "FrankenFrustum)")
    p.add_argument("--min-target-points", type=nonneg_int, default=None, metavar="N",
                   help="segments with fewer points are no targets (and, unless --keep-non-targets, leave the cloud); "
                        "default: the preset's (classroom 10, paper preset 50)")
    p.add_argument("--keep-non-targets", action="store_true",
                   help="keep the points of segments that are not targets (< --min-target-points, beyond --max-targets) "
                        "in the cloud, as negatives of every mask (the presets remove them)")
    p.add_argument("--streets", nargs="+", default=(), metavar="DIR",
                   help="also train on every scan of these rendered streets (folders with data/sequences/00 and "
                        "pseudo/, built by sal_lite.experiments.streets; table1 builds them under out/streets)")
    p.add_argument("--franken", choices=tuple(FRANKEN), default=None,
                   help="FrankenFrustum on every partially labelled step: off | same (copies of the scan) | mix (copies from "
                        "other scans with p 0.5); default: the preset's franken_p (classroom, paper: 1.0)")
    p.add_argument("--franken-p", type=probability, default=None, metavar="P",
                   help="probability of FrankenFrustum on a partially labelled step (with --franken same|mix or the "
                        "preset's; presets: 1.0)")


FRANKEN = {"off": {"franken_p": 0.0}, "same": {"franken_p": 1.0, "franken_mix_p": 0.0},
           "mix": {"franken_p": 1.0, "franken_mix_p": 0.5}}   # every partially labelled step (presets: franken_p)


def preset_for_args(args: argparse.Namespace) -> Preset:
    """The named preset with the CLI's training overrides (epochs, seed, filter, FrankenFrustum)."""
    from dataclasses import replace
    preset = get_preset(args.preset)
    over = {k: v for k, v in (("epochs", args.epochs), ("seed", args.seed),
                                            ("lr_drop", getattr(args, "lr_drop", None)),
                                            ("lr", getattr(args, "lr", None)),
                                            ("max_targets", getattr(args, "max_targets", None)),
                                            ("min_target_points", getattr(args, "min_target_points", None)),
                                            ("loss_points", getattr(args, "loss_points", None))) if v is not None}
    if getattr(args, "loss_weights", None):
        if not any(args.loss_weights):
            raise ValueError(f"--loss-weights: expected at least one weight > 0, got {args.loss_weights}")
        over["loss_weights"] = tuple(args.loss_weights)
    if getattr(args, "no_frustum_filter", False):
        over["frustum_filter"] = False
    if getattr(args, "keep_non_targets", False):
        over["drop_non_targets"] = False
    over.update(FRANKEN.get(getattr(args, "franken", None) or "", {}))
    if getattr(args, "franken_p", None) is not None:
        if getattr(args, "franken", None) == "off" and args.franken_p > 0:
            raise ValueError("--franken off and --franken-p > 0 contradict each other")
        over["franken_p"] = args.franken_p
    _check_used(args)
    if getattr(args, "queries", None):
        preset = replace(preset, model=replace(preset.model, num_queries=args.queries))
    if getattr(args, "pos_freqs", None) is not None:
        preset = replace(preset, model=replace(preset.model, pos_freqs=args.pos_freqs))
    if getattr(args, "d_model", None):
        if args.d_model % preset.model.heads:
            raise ValueError(f"--d-model {args.d_model} must be a multiple of the preset's {preset.model.heads} heads")
        preset = replace(preset, model=replace(preset.model, d_model=args.d_model, ffn_dim=2 * args.d_model))
    return replace(preset, train=replace(preset.train, **over)) if over else preset


def _check_used(args: argparse.Namespace) -> None:
    """Refuse a flag that the other flags would leave unused: ValueError naming both."""
    if getattr(args, "force", False) and not getattr(args, "resume", False):
        raise ValueError("--force only applies with --resume (it continues despite changed hyper-parameters)")
    if getattr(args, "labels_root", None) is not None and getattr(args, "labels", "pseudo") != "pseudo":
        raise ValueError(f"--labels-root is where pseudo-labels are read; --labels {args.labels} does not read them")
    if getattr(args, "labels", None) == "gt":                   # every scan fully labelled
        partial_only = [flag for flag, on in (
            ("--no-frustum-filter", getattr(args, "no_frustum_filter", False)),
            (f"--franken {getattr(args, 'franken', None)}", getattr(args, "franken", None) in ("same", "mix")),
            ("--franken-p", bool(getattr(args, "franken_p", None)))) if on]
        if partial_only:
            raise ValueError(f"{partial_only[0]}: acts on partially labelled scans only; --labels gt labels every "
                             f"point (use --labels pseudo or gt-frustum)")


def interrupted_note(out: Path, replacing: bool = False) -> str:
    """What a Ctrl-C during training leaves at ``out`` (the last finished epoch's checkpoint,
    or none) and how to go on; ``replacing``: ``out`` is still the file that ``--overwrite``
    was to replace (no epoch of this run finished)."""
    if not out.is_file():
        return f"no checkpoint written yet ({out}); rerun the same command to start again"
    if replacing:
        return (f"no checkpoint of this run written yet ({out} is still the one --overwrite replaces); "
                f"rerun the same command to start again")
    try:
        epoch = int(torch.load(out, map_location="cpu", weights_only=True)["epoch"])
    except Exception:  # noqa: BLE001 - only for the message
        return f"{out} is the last finished epoch's checkpoint; rerun with --resume to continue"
    return f"{out} holds epoch {epoch} (the last finished one); rerun with --resume to continue"


def run(args: argparse.Namespace) -> int:
    if args.threads:
        torch.set_num_threads(args.threads)
    preset = preset_for_args(args)
    out = Path(args.out)
    check_out(out, args.resume, args.overwrite)                  # before loading or training
    if args.resume:
        check_resume(out, preset, args.force)
    samples = load_samples(args.data, args.labels, args.labels_root, args.limit)
    for st in getattr(args, "streets", ()) or ():
        samples += load_street(st, args.labels)
    print(f"{len(samples)} scans, labels={args.labels}, token_dim={token_dim_of(samples)}, preset={preset.name}")
    def terminate(signum, frame):
        raise _Terminated
    main = threading.current_thread() is threading.main_thread()
    old = signal.signal(signal.SIGTERM, terminate) if main else None
    stamp = out.stat().st_mtime_ns if args.overwrite and out.is_file() else None
    def note():
        return interrupted_note(out, stamp is not None and out.is_file() and out.stat().st_mtime_ns == stamp)
    try:
        rows = train(preset, samples, out, args.resume, args.device, force=args.force)
    except KeyboardInterrupt:                                    # Ctrl-C: checkpoints are written atomically
        raise Interrupted(signal.SIGINT, note()) from None
    except _Terminated:
        raise Interrupted(signal.SIGTERM, note()) from None
    finally:
        if main:
            signal.signal(signal.SIGTERM, old)
    if rows:
        print(f"final loss {rows[-1].get('loss', float('nan')):.4f} after {len(rows)} steps; checkpoint {args.out}")
    return 0

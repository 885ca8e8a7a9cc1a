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
import contextlib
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
from ..utils import (atomic_write, ensure_writable_file, fraction_below_1, load_state, nonneg_float, nonneg_int,
                     positive_float, positive_int, probability, seed_everything, seed_int, torch_device)
from .augment import (frankenfrustum, frankenslide, merge_small_segments, remove_unlabelled, standard_augment,
                      unlabel_non_targets)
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
        if t.franken_slide > 0 and rng.random() < t.franken_slide:
            s = frankenslide(s, rng, pool, mix=rng.random() < t.franken_mix_p)
        else:
            s = frankenfrustum(s, rng, pool, mix=rng.random() < t.franken_mix_p, join_wide=t.franken_join,
                               inward=t.franken_inward)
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
                                max_targets=t.max_targets, ignore_non_targets=t.ignore_non_targets,
                                token_temperature=t.token_temperature, token_deep=t.token_deep_supervision)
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


class WeightAverage:
    """Exponential moving average of a model's weights and buffers (Polyak & Juditsky 1992;
    decay ramped as min(decay, (1 + n) / (10 + n)) after n updates, so early weights fade fast).
    Integer buffers (BatchNorm's step counter) are copied."""

    def __init__(self, model, decay: float, state: dict | None = None, updates: int = 0):
        self.decay, self.updates = decay, updates
        src = state if state is not None else _core(model).state_dict()
        self.state = {k: v.detach().clone() for k, v in src.items()}

    @torch.no_grad()
    def update(self, model) -> None:
        self.updates += 1
        d = min(self.decay, (1 + self.updates) / (10 + self.updates))
        for k, v in _core(model).state_dict().items():
            if v.dtype.is_floating_point:
                self.state[k].mul_(d).add_(v.detach(), alpha=1 - d)
            else:
                self.state[k].copy_(v)


def _save(out: Path, model, opt, sched, preset: Preset, token_dim: int, epoch: int, rows: list[dict],
          ema: WeightAverage | None = None) -> None:
    """Checkpoint: ``model`` = the weights inference uses (the average when ``ema``), with
    ``model_last`` = the last weights (what ``--resume`` continues) and ``ema_updates``."""
    core = _core(model)
    ck = {"model": core.state_dict(), "optimizer": opt.state_dict(), "scheduler": sched.state_dict(),
          "preset": preset.to_dict(), "token_dim": token_dim, "epoch": epoch}
    if ema is not None:
        ck.update(model=ema.state, model_last=core.state_dict(), ema_updates=ema.updates)
    csv_path, json_path = log_paths(out)
    def _csv(tmp):
        with open(tmp, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[0]) if rows else ["step"])
            w.writeheader()
            w.writerows(rows)
    with _ctrl_c_held():                         # checkpoint and its logs: all three or none replaced
        atomic_write(out, lambda tmp: torch.save(ck, tmp))
        atomic_write(json_path, json.dumps(rows, indent=0).encode())
        atomic_write(csv_path, _csv)


@contextlib.contextmanager
def _ctrl_c_held():
    """Hold a SIGINT / SIGTERM that arrives inside the block and deliver it again once the
    block is done, to the handlers in force before (SIGINT: KeyboardInterrupt); main thread
    only, elsewhere the block runs as is."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    got: list[int] = []
    old = {s: signal.signal(s, lambda signum, frame: got.append(signum)) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    if got:
        signal.raise_signal(got[0])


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

    Returns the per-step log rows (also in ``<out>.log.json`` / ``.csv``). Deterministic on
    CPU for a fixed ``preset.train.seed`` (augmentations and sampling seeded per epoch).
    """
    from tqdm import tqdm
    out, t = Path(out), preset.train
    device = device or ("cuda" if torch.cuda.is_available() else "cpu")
    rank, world = _dist()
    if t.small_as_one:
        samples = [merge_small_segments(s, t.min_target_points) if s.partial else s for s in samples]
    seq = (propagate_samples(samples, t.seq_labels, t.seq_radius, best_view=t.seq_best_view,
                             min_fragment=t.seq_min_fragment) if t.seq_labels > 0 else None)
    if seq is not None and t.seq_p >= 1:
        samples, seq = seq, None                     # every step on sequence labels
    local = samples[rank::world]
    local_seq = seq[rank::world] if seq is not None else None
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
        load_state(model, ck.get("model_last", ck["model"]), out, "SAL model checkpoint")
        opt.load_state_dict(ck["optimizer"])
        sched.load_state_dict(ck["scheduler"])
        apply_train_config(opt, sched, t, ck["preset"]["train"], spe)
        start = int(ck["epoch"])
        rows = json.loads(log_paths(out)[1].read_text()) if log_paths(out)[1].is_file() else []
    ema = None
    if t.ema > 0:
        saved = ck if resume and out.is_file() and "model_last" in ck else None
        ema = WeightAverage(model, t.ema, saved["model"] if saved else None, int(saved["ema_updates"]) if saved else 0)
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
            if local_seq is None:
                batch = [prepare(local[j], rng, samples, t) for j in picks]
            else:                                    # sequence labels (their pool) with probability seq_p
                batch = [prepare(local_seq[j], rng, seq, t) if rng.random() < t.seq_p else
                         prepare(local[j], rng, samples, t) for j in picks]
            logs = train_step(model, opt, batch, t, gen, device)
            sched.step()
            if ema is not None:
                ema.update(model)
            rows.append({"epoch": epoch, "step": len(rows), "lr": opt.param_groups[0]["lr"],
                         **{k: round(v, 6) for k, v in logs.items()}, "seconds": round(time.perf_counter() - t0, 4)})
            bar.update(1)
            bar.set_postfix(loss=f"{logs.get('loss', float('nan')):.3f}")
        if rank == 0:
            _save(out, model, opt, sched, preset, token_dim, epoch + 1, rows, ema)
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
    p.add_argument("--ema", type=fraction_below_1, default=None,
                   help="override the preset's weight-average decay (e.g. 0.995; 0 = off, keep the last weights)")
    p.add_argument("--max-targets", type=nonneg_int, default=None,
                   help="at most this many (largest) targets per cloud, 0 = all (the classroom rows; paper: 100 with "
                        "FrankenFrustum)")
    p.add_argument("--min-target-points", type=nonneg_int, default=None, metavar="N",
                   help="segments with fewer points are no targets (and, unless --keep-non-targets, leave the cloud); "
                        "default: the preset's (classroom 10, paper preset 50)")
    p.add_argument("--token-temperature", type=nonneg_float, default=None, metavar="T",
                   help="experiment: add to L_token the KL between the teacher's and the prediction's softmax "
                        "similarities to the cloud's target tokens at temperature T (default 0 = off)")
    p.add_argument("--keep-non-targets", action="store_true",
                   help="keep the points of segments that are not targets (< --min-target-points, beyond --max-targets) "
                        "in the cloud, as negatives of every mask (before 2026-12-15; the presets now remove them)")
    p.add_argument("--ignore-non-targets", action="store_true",
                   help="experiment: keep the points of non-target segments in the cloud but leave them out of the "
                        "mask losses (neither target nor negative); measured worse than the presets' removal")
    p.add_argument("--small-as-one", action="store_true",
                   help="experiment: in partially labelled scans the segments below the target minimum (50 points) "
                        "become one 'rest' segment per scan (a target); measured within the seed spread")
    p.add_argument("--streets", nargs="+", default=(), metavar="DIR",
                   help="also train on every scan of these rendered streets (folders with data/sequences/00 and "
                        "pseudo/, built by sal_lite.experiments.streets; table1 builds them under out/streets)")
    p.add_argument("--franken", choices=tuple(FRANKEN), default=None,
                   help="FrankenFrustum on every partially labelled step: off | same (copies of the scan) | mix (copies from "
                        "other scans with p 0.5); default: the preset's franken_p (classroom, paper: 1.0)")
    p.add_argument("--franken-p", type=probability, default=None, metavar="P",
                   help="probability of FrankenFrustum on a partially labelled step (with --franken same|mix or the "
                        "preset's; presets: 1.0)")
    p.add_argument("--franken-inward", type=probability, default=None, metavar="P",
                   help="experiment: probability that a stitched copy slides toward the sensor along its bisector so the "
                        "cloud is labelled down to the sensor (augment.shift_inward; default 0 = off; needs FrankenFrustum)")
    p.add_argument("--franken-slide", type=probability, default=None, metavar="P",
                   help="experiment: probability that a FrankenFrustum step slides two frusta past the sensor (the back "
                        "one mirrored) instead of rotating copies about it (augment.frankenslide; default 0 = off; "
                        "needs FrankenFrustum)")
    p.add_argument("--seq-labels", type=nonneg_int, default=None, metavar="K",
                   help="our addition (not in the paper): label each partially labelled scan's unlabelled points (beside "
                        "and behind the sensor) from the frustum labels of the K scans before and after it, moved by the "
                        "sequence's poses.txt (model.propagate; default 0 = off; FrankenFrustum then only fills scans "
                        "still under 270 deg)")
    p.add_argument("--seq-radius", type=positive_float, default=None, metavar="M",
                   help="with --seq-labels: a carried-over label reaches points within M metres of a labelled one "
                        "(default 0.5)")
    p.add_argument("--seq-p", type=probability, default=None, metavar="P",
                   help="with --seq-labels: probability that a step trains on a scan's sequence labels, else on its "
                        "frustum labels with FrankenFrustum (default 1.0)")
    p.add_argument("--seq-best-view", action="store_true", default=None,
                   help="with --seq-labels: every point, the scan's own frustum labels too, takes the label of the "
                        "scan (within K) that saw it nearest its sensor (the teacher labels best near the sensor)")
    p.add_argument("--seq-min-fragment", type=nonneg_int, default=None, metavar="N",
                   help="with --seq-labels: a segment carried over from a neighbouring scan that covers fewer than N "
                        "points of a scan is dropped there (its points unlabelled; default 0 = keep all)")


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
                                            ("token_temperature", getattr(args, "token_temperature", None)),
                                            ("loss_points", getattr(args, "loss_points", None)),
                                            ("ema", getattr(args, "ema", None))) if v is not None}
    if getattr(args, "loss_weights", None):
        if not any(args.loss_weights):
            raise ValueError(f"--loss-weights: expected at least one weight > 0, got {args.loss_weights}")
        over["loss_weights"] = tuple(args.loss_weights)
    if getattr(args, "no_frustum_filter", False):
        over["frustum_filter"] = False
    if getattr(args, "keep_non_targets", False) and getattr(args, "ignore_non_targets", False):
        raise ValueError("--keep-non-targets (negatives of every mask) and --ignore-non-targets (left out of the "
                         "mask losses) contradict each other")
    if getattr(args, "keep_non_targets", False):
        over["drop_non_targets"] = False
    if getattr(args, "ignore_non_targets", False):
        over["drop_non_targets"], over["ignore_non_targets"] = False, True
    if getattr(args, "small_as_one", False):
        over["small_as_one"] = True
    over.update(FRANKEN.get(getattr(args, "franken", None) or "", {}))
    if getattr(args, "franken_p", None) is not None:
        if getattr(args, "franken", None) == "off" and args.franken_p > 0:
            raise ValueError("--franken off and --franken-p > 0 contradict each other")
        over["franken_p"] = args.franken_p
    for flag in ("franken_inward", "franken_slide", "seq_labels", "seq_p", "seq_min_fragment", "seq_radius"):
        if getattr(args, flag, None) is not None:
            over[flag] = getattr(args, flag)
    if getattr(args, "seq_best_view", None):
        over["seq_best_view"] = True
    _check_used(args, replace(preset.train, **over))
    if getattr(args, "queries", None):
        preset = replace(preset, model=replace(preset.model, num_queries=args.queries))
    if getattr(args, "pos_freqs", None) is not None:
        preset = replace(preset, model=replace(preset.model, pos_freqs=args.pos_freqs))
    if getattr(args, "d_model", None):
        if args.d_model % preset.model.heads:
            raise ValueError(f"--d-model {args.d_model} must be a multiple of the preset's {preset.model.heads} heads")
        preset = replace(preset, model=replace(preset.model, d_model=args.d_model, ffn_dim=2 * args.d_model))
    return replace(preset, train=replace(preset.train, **over)) if over else preset


def _check_used(args: argparse.Namespace, t) -> None:
    """Refuse a flag that the other flags (or the preset, ``t`` its training settings with the
    overrides) would leave unused: ValueError naming both."""
    if getattr(args, "force", False) and not getattr(args, "resume", False):
        raise ValueError("--force only applies with --resume (it continues despite changed hyper-parameters)")
    if getattr(args, "labels_root", None) is not None and getattr(args, "labels", "pseudo") != "pseudo":
        raise ValueError(f"--labels-root is where pseudo-labels are read; --labels {args.labels} does not read them")
    if getattr(args, "labels", None) == "gt":                   # every scan fully labelled
        partial_only = [flag for flag, on in (
            ("--no-frustum-filter", getattr(args, "no_frustum_filter", False)),
            ("--small-as-one", getattr(args, "small_as_one", False)),
            (f"--franken {getattr(args, 'franken', None)}", getattr(args, "franken", None) in ("same", "mix")),
            ("--franken-p", bool(getattr(args, "franken_p", None))),
            ("--seq-labels", bool(getattr(args, "seq_labels", None)))) if on]
        if partial_only:
            raise ValueError(f"{partial_only[0]}: acts on partially labelled scans only; --labels gt labels every "
                             f"point (use --labels pseudo or gt-frustum)")
    given = [f for f in ("seq_radius", "seq_p", "seq_min_fragment", "seq_best_view") if getattr(args, f, None) is not None]
    if given and not t.seq_labels:
        raise ValueError(f"--{given[0].replace('_', '-')} only applies with --seq-labels K > 0 "
                         f"(the preset's is {t.seq_labels})")
    for flag in ("franken_inward", "franken_slide"):
        if getattr(args, flag, None) and not t.franken_p:
            raise ValueError(f"--{flag.replace('_', '-')} only applies with FrankenFrustum "
                             f"(--franken same | mix, --franken-p > 0)")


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

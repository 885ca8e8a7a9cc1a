"""Token-head refit and segment namer (ours, not in the paper): after training, fit how the model names
its segments to the segments the trained model produces at inference time, with the paper's own
token loss.

Why. The decoder's heads are shared by every layer and trained with deep supervision
(App. A.2): L_token is also applied to the prediction of the *initial* queries, which are the same
learned vectors for every scan. For them the best token under ``1 − cos`` is the mean of all
the tokens that query slot was matched to, and the shared token head learns to map every query
near that mean: in the classroom model the paper's recipe trains, a kept query's first-layer token has cosine
0.90 with its final token on a scan of a fresh street (docs/research_log.md, the naming entry).
The final queries do carry what the object is — a head fitted to them alone names the matched
segments of fresh streets about twice as well — but the jointly trained head reads them through
the shared offset, so every predicted token leans toward the same direction (the collapse that
notebook 07 measures) and text prompts find little. Outside the camera frustum, where no
pseudo-label gave a target, even the refitted head names poorly: the queries carry where an object
is as much as what it is. The segment namer (:mod:`.namer`) reads each segment's own points in a
frame turned to its azimuth instead, and is what the shipped pseudo-trained checkpoint names with
(``partial_labels.REFIT``).

What. With the backbone, decoder, objectness and mask heads frozen (segments unchanged, to the
bit), the model predicts every training scan as at inference, ``rotations`` times rotated about z
(the labelled frustum then lies at other azimuths, as the objects of a full cloud do); each predicted
segment whose labelled part matches a pseudo-label segment (IoU > 0.5 over the labelled points, both
≥ ``min_points`` points) gives one
pair (its final query embedding, the teacher token of that segment). A fresh token head of the
same architecture (3-layer MLP) is fitted to these pairs with the paper's loss ``1 − cos``
(AdamW, mini-batches of pairs drawn uniformly) and becomes the final layer's token head
(``ModelConfig.final_token_head``; one fitted before is replaced). With ``namer`` > 0 (the default) a
segment namer is fitted to the same pairs' predicted segments and to every labelled segment of the
training scans (``ModelConfig.segment_namer``; one fitted before is replaced), and names the segments
at inference, calibrated: its tokens are moved onto the teacher's mean and their deviation scaled by
``sharpen`` (:mod:`.namer`; ``load_model(..., token_head="query")`` reads the refitted query head instead). The
checkpoint keeps every other weight, the shared head included (``load_model(..., token_head="shared")``
reads the paper's tokens again), and records the refit under ``"token_refit"``.

    python -m sal_lite refit-tokens --ckpt runs/sal.pt --data data_samples/kitti/sequences/00 \\
        --labels-root data_samples/pseudo/kitti --limit 12 --streets out/streets/street60000 ... --out runs/sal_refit.pt
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from ..evaluate.tokens import match_segments
from ..utils import atomic_write, float_in, nonneg_int, positive_int, seed_int
from .augment import TWO_PI, rotate_z
from .data import Sample
from .decoder import mlp
from .infer import load_checkpoint, load_model, predict_segments
from .namer import SHARPEN, fit_namer, segment_sets


def collect_pairs(model, samples: list[Sample], min_points: int = 50, rotations: int = 1, seed: int = 0,
                  progress: bool = False, set_points: int = 0) -> tuple[np.ndarray, ...]:
    """(embeds (M, d) float32, teacher tokens (M, D) float32) of every predicted segment of
    ``samples`` whose labelled part matches one of the scan's labelled segments (IoU > 0.5 over the
    labelled points, the camera frustum of a pseudo-labelled scan; both ≥ ``min_points`` points).
    ``rotations`` > 1: each scan is predicted that many times, rotated about z by angles spread over
    the circle (a random offset in each of ``rotations`` equal sectors), so that the pairs see the
    labelled objects at every azimuth, as the full cloud holds them. ``set_points`` > 0: also the
    segment namer's sets and globals of each pair's predicted segment (:func:`~.namer.segment_sets`,
    ``4 · set_points`` points each), then those of every predicted segment of each scan's first view
    (``set_points`` points, drawn as at inference: the namer's calibration), returned after the tokens."""
    from tqdm import tqdm
    rng, draws = np.random.default_rng(seed), np.random.default_rng([seed, 1])   # draws: the namer's sets
    emb, tok, sets, glob, cal_sets, cal_glob = [], [], [], [], [], []
    views = [(s, k) for s in samples if s.tokens is not None and len(s.tokens) and len(s.points)
             for k in range(rotations)]
    for s, k in tqdm(views, desc="refit: predict", unit="view", disable=not progress):
        angle = (k + rng.uniform()) * TWO_PI / rotations if rotations > 1 else 0.0
        pts = rotate_z(s.points, angle) if angle else s.points
        inst, final, kept = predict_segments(model, pts)
        if not final or not len(kept):
            continue
        e = final["embed"][kept].numpy()
        inside = np.where(s.instance > 0, inst, 0)                        # the labelled part of each segment
        sizes = np.bincount(inside, minlength=len(kept) + 1)
        pairs = [(p, t) for p, t in match_segments(inside, s.instance, min_points) if sizes[p] >= min_points]
        if set_points and k == 0:                                        # calibration: every segment
            a, b = segment_sets(pts, inst, len(kept), set_points)
            real = np.bincount(inst, minlength=len(kept) + 1)[1:] > 0
            cal_sets.append(a[real])
            cal_glob.append(b[real])
        if set_points and pairs:
            a, b = segment_sets(pts, inst, len(kept), 4 * set_points, draws)
        for p, t in pairs:
            emb.append(e[p - 1])
            tok.append(s.tokens[t - 1])
            if set_points:
                sets.append(a[p - 1])
                glob.append(b[p - 1])
    if not emb:
        raise ValueError("refit: no predicted segment matches a labelled segment (IoU > 0.5); "
                         "expected pseudo-labelled training scans with tokens")
    out = np.stack(emb).astype(np.float32), np.stack(tok).astype(np.float32)
    if not set_points:
        return out
    return out + (np.stack(sets), np.stack(glob), np.concatenate(cal_sets), np.concatenate(cal_glob))


def teacher_sets(samples: list[Sample], set_points: int, min_points: int = 50, seed: int = 0
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(sets, globals, tokens) of every labelled segment of ``samples`` with ≥ ``min_points`` points
    (the pseudo-labels themselves: the segment namer's other pairs; sets of ``4 · set_points``)."""
    rng = np.random.default_rng(seed)
    sets, glob, tok = [], [], []
    for s in samples:
        if s.tokens is None or not len(s.tokens):
            continue
        k = len(s.tokens)
        big = np.nonzero(np.bincount(s.instance, minlength=k + 1)[1:] >= min_points)[0]
        if not len(big):
            continue
        a, b = segment_sets(s.points, s.instance, k, 4 * set_points, rng)
        sets.append(a[big])
        glob.append(b[big])
        tok.append(s.tokens[big])
    if not sets:
        return (np.zeros((0, 4 * set_points, 5), np.float32), np.zeros((0, 6), np.float32),
                np.zeros((0, 0), np.float32))
    return np.concatenate(sets), np.concatenate(glob), np.concatenate(tok).astype(np.float32)


def fit_head(embeds: np.ndarray, tokens: np.ndarray, hidden: int, steps: int = 3000, lr: float = 3e-3,
             batch: int = 256, weight_decay: float = 1e-4, seed: int = 0) -> torch.nn.Sequential:
    """A fresh 3-layer token head (``mlp(d, hidden, D)``, the decoder's) fitted to unit ``tokens``
    from ``embeds`` with ``1 − cos``; deterministic for a fixed ``seed`` on CPU."""
    g = torch.Generator().manual_seed(seed)
    torch.manual_seed(seed)
    x = torch.from_numpy(np.ascontiguousarray(embeds, np.float32))
    t = F.normalize(torch.from_numpy(np.ascontiguousarray(tokens, np.float32)), dim=1)
    head = mlp(x.shape[1], hidden, t.shape[1], 3)
    opt = torch.optim.AdamW(head.parameters(), lr=lr, weight_decay=weight_decay)
    w = torch.ones(len(x), dtype=torch.float64)                         # uniform draws (with replacement)
    for _ in range(steps):
        idx = torch.multinomial(w, batch, replacement=True, generator=g)
        loss = (1 - (F.normalize(head(x[idx]), dim=1) * t[idx]).sum(1)).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    return head.eval()


def refit_token_head(ckpt: str | Path, samples: list[Sample], out: str | Path, steps: int = 3000,
                     lr: float = 3e-3, batch: int = 256, seed: int = 0,
                     min_points: int = 50, rotations: int = 8, progress: bool = True, namer: int = 128,
                     namer_steps: int = 6000, sharpen: float = SHARPEN) -> dict:
    """Refit the token head of checkpoint ``ckpt`` on ``samples`` (module docstring) and, with ``namer``
    > 0, fit a segment namer reading that many points per segment (:mod:`.namer`, ours) on the same
    pairs and the pseudo-labels' own segments; write the checkpoint to ``out`` (atomically); returns
    the settings and counts stored under ``"token_refit"``."""
    t0 = time.perf_counter()
    ck = load_checkpoint(ckpt)
    if int(ck["token_dim"]) == 0:
        raise ValueError(f"{ckpt}: the checkpoint has no token head (token_dim 0, e.g. GT-trained); "
                         f"expected a model trained on pseudo-labels with tokens")
    model, _ = load_model(ckpt)
    dims = {s.tokens.shape[1] for s in samples if s.tokens is not None and len(s.tokens)}
    if dims != {model.token_dim}:
        raise ValueError(f"refit: training tokens have sizes {sorted(dims)}, the checkpoint's token head "
                         f"{model.token_dim}")
    torch.manual_seed(seed)
    emb, tok, *named = collect_pairs(model, samples, min_points, rotations, seed, progress, namer)  # + namer sets
    shared = model.decoder.heads.token                    # the paper's head: kept (``load_model(token_head="shared")``)
    head = fit_head(emb, tok, shared[0].out_features, steps, lr, batch, seed=seed)
    state = {k: v for k, v in ck["model"].items()
             if not k.startswith("decoder.final_token.") and not k.startswith("namer.")}
    for k, v in head.state_dict().items():                # the final layer's head (ModelConfig.final_token_head)
        state[f"decoder.final_token.{k}"] = v.detach().clone()
    info = {"pairs": int(len(emb)), "scans": len(samples), "steps": steps, "lr": lr, "batch": batch, "seed": seed,
            "min_points": min_points, "rotations": rotations, "source": str(ckpt),
            "loss": "1 - cos (paper L_token)"}
    if namer:
        pair_sets, pair_glob, cal_sets, cal_glob = named
        ts, tg, tt = teacher_sets(samples, namer, min_points, seed)
        fitted = fit_namer(np.concatenate([pair_sets, ts]), np.concatenate([pair_glob, tg]),
                           np.concatenate([tok, tt]) if len(tt) else tok, namer, namer_steps, seed=seed,
                           progress=progress)
        teacher = np.concatenate([s.tokens for s in samples if s.tokens is not None and len(s.tokens)])
        fitted.set_calibration(fitted.raw_tokens(cal_sets, cal_glob), teacher, sharpen)
        for k, v in fitted.state_dict().items():          # ModelConfig.segment_namer
            state[f"namer.{k}"] = v.detach().clone()
        info["namer"] = {"set_points": namer, "steps": namer_steps, "pairs": int(len(emb) + len(tt)),
                         "teacher_segments": int(len(tt)), "sharpen": sharpen,
                         "calibration_segments": int(len(cal_sets))}
    preset = {**ck["preset"], "model": {**ck["preset"]["model"], "final_token_head": True, "segment_namer": namer}}
    ck = {k: ck[k] for k in ("token_dim", "epoch") if k in ck} | {"preset": preset, "model": state, "token_refit": info}
    out = Path(out)
    atomic_write(out, lambda tmp: torch.save(ck, tmp))
    info["wall_s"] = round(time.perf_counter() - t0, 1)
    return info


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--ckpt", required=True, help="SAL checkpoint trained on pseudo-labels (written by 'train')")
    p.add_argument("--data", required=True, help="sequence folder or root with sequences/XX (the training scans)")
    p.add_argument("--labels-root", default=None, help="root holding sequences/XX/pseudo (default: --data)")
    p.add_argument("--limit", type=positive_int, default=None, help="at most this many scans per sequence")
    p.add_argument("--streets", nargs="+", default=(), metavar="DIR",
                   help="also every scan of these rendered streets (as 'train --streets')")
    p.add_argument("--out", required=True, help="checkpoint to write (a new path; --overwrite replaces one)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing checkpoint at --out")
    p.add_argument("--steps", type=positive_int, default=3000, help="optimiser steps of the head fit")
    p.add_argument("--seed", type=seed_int, default=0, help="seed of the head's init and batches")
    p.add_argument("--rotations", type=positive_int, default=8,
                   help="predict each training scan this many times, rotated about z over the circle")
    p.add_argument("--namer", type=nonneg_int, default=128, metavar="POINTS",
                   help="also fit the segment namer (ours), reading this many points per segment (0 = no namer)")
    p.add_argument("--namer-steps", type=positive_int, default=6000, help="optimiser steps of the namer fit")
    p.add_argument("--sharpen", type=float_in(0, 10), default=SHARPEN,
                   help="the namer's calibration (ours): each token moved onto the teacher's mean token and its "
                        "deviation from the namer's mean scaled by this (0 = raw namer tokens)")
    p.add_argument("--threads", type=nonneg_int, default=0, help="torch CPU threads (0 = torch default)")


def run(args: argparse.Namespace) -> int:
    from .data import load_samples, load_street
    from .train import check_out
    if args.threads:
        torch.set_num_threads(args.threads)
    out = Path(args.out)
    if out.exists() and Path(args.ckpt).exists() and out.resolve() == Path(args.ckpt).resolve() and not args.overwrite:
        raise FileExistsError(f"--out {out}: is the --ckpt being refitted; use a new path, or --overwrite "
                              f"replaces the checkpoint with the refitted one")
    check_out(out, False, args.overwrite)
    ck = load_checkpoint(args.ckpt)                       # a foreign or token-less checkpoint: before the data
    if int(ck["token_dim"]) == 0:
        raise ValueError(f"{args.ckpt}: the checkpoint has no token head (token_dim 0, e.g. GT-trained); "
                         f"expected a model trained on pseudo-labels with tokens")
    load_model(args.ckpt)                                 # its tensors fit its settings
    samples = load_samples(args.data, "pseudo", args.labels_root, args.limit)
    for st in args.streets:
        samples += load_street(st, "pseudo")
    info = refit_token_head(args.ckpt, samples, out, steps=args.steps, seed=args.seed,
                            rotations=args.rotations, namer=args.namer, namer_steps=args.namer_steps,
                            sharpen=args.sharpen)
    named = (f" and the segment namer on {info['namer']['pairs']} segments" if "namer" in info else "")
    print(f"refit the token head on {info['pairs']} matched segments of {info['scans']} scans{named} "
          f"in {info['wall_s']} s; checkpoint {out}")
    return 0

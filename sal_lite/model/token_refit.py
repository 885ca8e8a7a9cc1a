"""Token-head refit (ours, not in the paper): fit the CLIP-token head to the queries the trained
model produces at inference time, with the paper's own token loss.

Why. The decoder's heads are shared by every layer and trained with deep supervision
(App. A.2): L_token is also applied to the prediction of the *initial* queries, which are the same
learned vectors for every scan. For them the best token under ``1 − cos`` is the mean of all
the tokens that query slot was matched to, and the shared token head learns to map every query
near that mean: in the classroom model the paper's recipe trains, a kept query's first-layer token has cosine
0.90 with its final token on a scan of a fresh street (docs/research_log.md, the naming entry).
The final queries do carry what the object is — a head fitted to them alone names the matched
segments of fresh streets about twice as well — but the jointly trained head reads them through
the shared offset, so every predicted token leans toward the same direction (the collapse that
notebook 07 measures, for the paper's head and this one) and text prompts find little. The shipped
pseudo-trained checkpoint carries this refit (``partial_labels.REFIT``).

What. With the backbone, decoder, objectness and mask heads frozen (segments unchanged, to the
bit), the model predicts every training scan as at inference, ``rotations`` times rotated about z
(the labelled frustum then lies at other azimuths, as the objects of a full cloud do); each predicted
segment whose labelled part matches a pseudo-label segment (IoU > 0.5 over the labelled points, both
≥ ``min_points`` points) gives one
pair (its final query embedding, the teacher token of that segment). A fresh token head of the
same architecture (3-layer MLP) is fitted to these pairs with the paper's loss ``1 − cos``
(AdamW, mini-batches of pairs drawn uniformly) and becomes the final layer's token head
(``ModelConfig.final_token_head``; one fitted before is replaced). The checkpoint keeps every other
weight, the shared head included (``load_model(..., token_head="shared")`` reads the paper's tokens
again), and records the refit under ``"token_refit"``.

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
from ..utils import atomic_write, nonneg_int, positive_int, seed_int
from .augment import TWO_PI, rotate_z
from .data import Sample
from .decoder import mlp
from .infer import load_checkpoint, load_model, predict_segments


def collect_pairs(model, samples: list[Sample], min_points: int = 50, rotations: int = 1, seed: int = 0,
                  progress: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """(embeds (M, d) float32, teacher tokens (M, D) float32) of every predicted segment of
    ``samples`` whose labelled part matches one of the scan's labelled segments (IoU > 0.5 over the
    labelled points, the camera frustum of a pseudo-labelled scan; both ≥ ``min_points`` points).
    ``rotations`` > 1: each scan is predicted that many times, rotated about z by angles spread over
    the circle (a random offset in each of ``rotations`` equal sectors), so that the pairs see the
    labelled objects at every azimuth, as the full cloud holds them."""
    from tqdm import tqdm
    rng = np.random.default_rng(seed)
    emb, tok = [], []
    views = [(s, k) for s in samples if s.tokens is not None and len(s.tokens) and len(s.points)
             for k in range(rotations)]
    for s, k in tqdm(views, desc="refit: predict", unit="view", disable=not progress):
        angle = (k + rng.uniform()) * TWO_PI / rotations if rotations > 1 else 0.0
        inst, final, kept = predict_segments(model, rotate_z(s.points, angle) if angle else s.points)
        if not final or not len(kept):
            continue
        e = final["embed"][kept].numpy()
        inside = np.where(s.instance > 0, inst, 0)                        # the labelled part of each segment
        sizes = np.bincount(inside, minlength=len(kept) + 1)
        for p, t in match_segments(inside, s.instance, min_points):
            if sizes[p] >= min_points:
                emb.append(e[p - 1])
                tok.append(s.tokens[t - 1])
    if not emb:
        raise ValueError("refit: no predicted segment matches a labelled segment (IoU > 0.5); "
                         "expected pseudo-labelled training scans with tokens")
    return np.stack(emb).astype(np.float32), np.stack(tok).astype(np.float32)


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
                     min_points: int = 50, rotations: int = 4, progress: bool = True) -> dict:
    """Refit the token head of checkpoint ``ckpt`` on ``samples`` (module docstring) and write the
    checkpoint to ``out`` (atomically); returns the settings and counts stored under
    ``"token_refit"``."""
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
    emb, tok = collect_pairs(model, samples, min_points, rotations, seed, progress)
    shared = model.decoder.heads.token                    # the paper's head: kept (``load_model(token_head="shared")``)
    head = fit_head(emb, tok, shared[0].out_features, steps, lr, batch, seed=seed)
    state = {k: v for k, v in ck["model"].items() if not k.startswith("decoder.final_token.")}
    for k, v in head.state_dict().items():                # the final layer's head (ModelConfig.final_token_head)
        state[f"decoder.final_token.{k}"] = v.detach().clone()
    preset = {**ck["preset"], "model": {**ck["preset"]["model"], "final_token_head": True}}
    info = {"pairs": int(len(emb)), "scans": len(samples), "steps": steps, "lr": lr, "batch": batch, "seed": seed,
            "min_points": min_points, "rotations": rotations, "source": str(ckpt),
            "loss": "1 - cos (paper L_token)"}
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
    p.add_argument("--rotations", type=positive_int, default=4,
                   help="predict each training scan this many times, rotated about z over the circle")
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
                            rotations=args.rotations)
    print(f"refit the token head on {info['pairs']} matched segments of {info['scans']} scans "
          f"in {info['wall_s']} s; checkpoint {out}")
    return 0

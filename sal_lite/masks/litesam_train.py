"""Training LiteSAM: ``python -m sal_lite train-sam`` (docs/design.md §5; SAM, Kirillov et al. 2023, §3 and App. A).

Data (:mod:`.litesam_data`): synthetic street images and their nested class-agnostic
masks, from streets ``TRAIN_SEED0 + i`` (never used by samples, tests or evaluations),
both rigs' cameras; no lidar, no class ids. Each step takes ``batch`` random crops of
working-size images (random scale, horizontal flip, brightness/contrast jitter) and
``prompts`` clicks per crop, half of them on a random region (a whole) of the crop and
half uniformly over its pixels, like SAM's interactive-training clicks.

Loss, per click and granularity l (SAM App. A: focal 20 : dice 1, MSE on the IoU head):

$$ \\mathcal{L} = \\sum_{l}\\Big[20\\,\\mathrm{Focal}(z_l, m_l) + \\mathrm{Dice}(z_l, m_l)
   + \\big(\\widehat{\\mathrm{IoU}}_l - \\mathrm{IoU}(z_l > 0, m_l)\\big)^2\\Big] $$

with ``m_l`` the click's sub-part / part / whole mask. SAM backpropagates only the best of
its three masks because SA-1B gives one mask per click; here all three nested targets are
known for every click, so each output is supervised by its own granularity (three times
the signal per click, and outputs ordered by size by construction). ``--loss best`` trains
SAM's way instead (one random target level per click, the best of the three outputs).

Deterministic: ``torch.manual_seed(seed)``, one numpy Generator for crops and clicks,
``torch.use_deterministic_algorithms(True)``, a fixed thread count (same seed and thread
count, same weights). The checkpoint's meta records the data fingerprint, seeds, preset,
losses and the measured times.
"""
from __future__ import annotations

import math
import time

import cv2
import numpy as np
import torch
import torch.nn.functional as F

from .litesam import LiteSAM, LiteSAMConfig, default_checkpoint, save_litesam, to_input
from .litesam_data import TRAIN_SEED0, WORK_SCALE, MaskSet, build_maskset, scan_jobs

#: training presets (SAM is trained on SA-1B for 90k iterations on 256 GPUs; no "paper" preset)
PRESETS: dict[str, dict] = {
    "classroom": dict(
        streets=48,          # training streets (seeds TRAIN_SEED0 + i): 2 of 3 KITTI-like, 1 of 3 six-camera
        scans=3,             # scans per street, 40 m apart (96 KITTI-like + 288 six-camera images)
        steps=2000,          # optimiser steps (≈ 0.65 s each on 2 idle cores)
        batch=8,             # crops per step
        crop=(128, 256),     # crop size (h, w) at working size (half resolution)
        prompts=16,          # clicks per crop (32 -> 16 in v4: the time goes to more steps)
        lr=2e-3,             # AdamW peak learning rate (cosine decay after 100 warm-up steps)
        weight_decay=1e-4,
        loss="levels",       # "levels" (each output its own granularity) or "best" (SAM's best-of-three)
        aff_weight=12.0,     # weight of the affinity loss (the affinity decoder's only signal; 4 -> 12: recall 0.51 -> 0.57)
        long_range=(4, 12),  # long-range affinity offsets in stride-4 px (v4; none in v3: recall 0.57 -> 0.81)
        long_weight=0.5,     # weight of each long-range offset's term beside the neighbour term's 1
    ),
    "smoke": dict(streets=2, scans=1, steps=30, batch=2, crop=(64, 128), prompts=8, lr=2e-3,
                  weight_decay=1e-4, loss="levels", aff_weight=4.0, long_range=(4,), long_weight=0.5),   # tests: seconds
}


RIGS = ("kitti", "kitti", "nuscenes")   # rig of street i: RIGS[i % 3]


def sample_batch(data: MaskSet, rng: np.random.Generator, batch: int, crop: tuple[int, int], prompts: int,
                 with_ids: bool = False):
    """One training batch: x (B, 4, h, w), points (B, P, 2) full-res pixel coordinates of the
    crop, targets (B, P, 3, h/2, w/2) bool (sub-part, part, whole at the model's stride 4);
    with ``with_ids`` also the region ids (B, 3, h/2, w/2) int64 at that stride."""
    ch, cw = crop
    xs, pts, tgs, lows = [], [], [], []
    for _ in range(batch):
        i = int(rng.integers(len(data)))
        img, ids = data.images[i], data.targets[i]
        s = float(np.exp(rng.uniform(np.log(0.75), np.log(1.33))))
        h0, w0 = img.shape[:2]
        h, w = max(ch, int(round(h0 * s))), max(cw, int(round(w0 * s)))
        if (h, w) != (h0, w0):
            img = cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA if s < 1 else cv2.INTER_LINEAR)
            ys = np.minimum((np.arange(h) * h0 / h).astype(int), h0 - 1)
            xx = np.minimum((np.arange(w) * w0 / w).astype(int), w0 - 1)
            ids = ids[:, ys][:, :, xx]
        y0, x0 = int(rng.integers(h - ch + 1)), int(rng.integers(w - cw + 1))
        img, ids = img[y0:y0 + ch, x0:x0 + cw], ids[:, y0:y0 + ch, x0:x0 + cw]
        if rng.random() < 0.5:
            img, ids = img[:, ::-1], ids[:, :, ::-1]
        img = np.clip(img.astype(np.float32) * rng.uniform(0.8, 1.2) + rng.uniform(-15, 15), 0, 255).astype(np.uint8)
        xs.append(to_input(img, y0 / (s * WORK_SCALE), int(round(h0 / WORK_SCALE)), WORK_SCALE * s)[0])
        v, u = _clicks(ids[2], rng, prompts)
        pts.append(np.stack([(u + 0.5) / WORK_SCALE, (v + 0.5) / WORK_SCALE], -1))
        low = ids[:, 1::2, 1::2]                                                    # (3, h/2, w/2)
        tgs.append(low[None] == ids[:, v, u].T[:, :, None, None])                   # (P, 3, h/2, w/2)
        lows.append(np.ascontiguousarray(low))
    out = (torch.stack(xs), torch.from_numpy(np.stack(pts)).float(),
           torch.from_numpy(np.ascontiguousarray(np.stack(tgs))))
    return out + (torch.from_numpy(np.stack(lows)).long(),) if with_ids else out


def _clicks(whole: np.ndarray, rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    """n click pixels (rows, cols): half on random regions (uniform over wholes), half uniform."""
    h, w = whole.shape
    flat = whole.ravel()
    order = np.argsort(flat, kind="stable")
    ids, start, count = np.unique(flat[order], return_index=True, return_counts=True)
    k = n // 2
    pick = rng.integers(len(ids), size=k)
    idx = order[start[pick] + (rng.random(k) * count[pick]).astype(int)]
    idx = np.r_[idx, rng.integers(h * w, size=n - k)]
    return idx // w, idx % w


def focal_loss(z: torch.Tensor, m: torch.Tensor, alpha: float = 0.25, gamma: float = 2.0) -> torch.Tensor:
    """Mean sigmoid focal loss per mask (Lin et al. 2017; SAM's mask loss): (..., h, w) -> (...)."""
    p = torch.sigmoid(z)
    ce = F.binary_cross_entropy_with_logits(z, m, reduction="none")
    pt = p * m + (1 - p) * (1 - m)
    a = alpha * m + (1 - alpha) * (1 - m)
    return (a * ce * (1 - pt) ** gamma).mean((-2, -1))


def dice_loss(z: torch.Tensor, m: torch.Tensor) -> torch.Tensor:
    """1 − soft Dice per mask: (..., h, w) -> (...)."""
    p = torch.sigmoid(z).flatten(-2)
    m = m.flatten(-2)
    return 1 - (2 * (p * m).sum(-1) + 1) / (p.sum(-1) + m.sum(-1) + 1)


def mask_iou(z: torch.Tensor, m: torch.Tensor) -> torch.Tensor:
    """IoU of (z > 0) with boolean-valued m, per mask: (..., h, w) -> (...)."""
    b = (z > 0).float()
    inter = (b * m).sum((-2, -1))
    return inter / ((b + m).clamp(max=1).sum((-2, -1))).clamp(min=1)


def litesam_loss(z: torch.Tensor, iou_pred: torch.Tensor, target: torch.Tensor, mode: str = "levels",
                 rng: np.random.Generator | None = None) -> dict[str, torch.Tensor]:
    """Loss terms for logits z (B, P, 3, h, w), IoU predictions (B, P, 3), targets (B, P, 3, h, w) bool."""
    m = target.float()
    if mode == "best":   # SAM: one target per click, the best of the three outputs is trained
        lvl = torch.from_numpy(rng.integers(3, size=m.shape[:2]))
        m = torch.gather(m, 2, lvl[:, :, None, None, None].expand(-1, -1, 3, *m.shape[-2:])[:, :, :1])
        m = m.expand_as(z)
    elif mode != "levels":
        raise ValueError(f"loss mode: expected 'levels' or 'best', got {mode!r}")
    focal, dice = focal_loss(z, m), dice_loss(z, m)                                  # (B, P, 3)
    iou = mask_iou(z.detach(), m)
    mask = 20 * focal + dice
    if mode == "best":
        best = mask.argmin(-1, keepdim=True)
        mask = mask.gather(-1, best)
    return {"mask": mask.mean(), "focal": focal.mean(), "dice": dice.mean(),
            "iou_mse": F.mse_loss(iou_pred, iou), "iou": iou.mean()}


def affinity_loss(aff: torch.Tensor, ids: torch.Tensor, max_weight: float = 10.0,
                  offsets: tuple = (1,), long_weight: float = 0.5) -> torch.Tensor:
    """Class-balanced BCE on the affinities: ``aff`` (B, 3, 2·len(offsets), h, w) logits (pixel
    ``d`` to the right, ``d`` below, for each offset ``d``), ``ids`` (B, 3, h, w); target 1 where
    that pixel lies in the same region of that granularity. Offset 1 is the neighbour link the
    decoders cut along; longer offsets ("long-range affinities", Lee et al. 2017, arXiv:1706.00120)
    make the features say which far-apart pixels belong together, which the region merge of
    :mod:`.amg` reads. Boundary links (target 0) are rare: per offset and granularity they are
    weighted up to balance the two classes, at most ``max_weight``. Returned: the neighbour
    term + ``long_weight`` × each longer offset's term (our choice: the cut stays the main signal)."""
    total = 0.0
    for k, d in enumerate(offsets):
        terms = []
        right = (ids[..., :, d:] == ids[..., :, :-d]).float()                   # (B, 3, h, w-d)
        down = (ids[..., d:, :] == ids[..., :-d, :]).float()                    # (B, 3, h-d, w)
        for t, z in ((right, aff[:, :, 2 * k, :, :-d]), (down, aff[:, :, 2 * k + 1, :-d, :])):
            pos = t.mean((0, 2, 3), keepdim=True)
            wneg = (pos / (1 - pos).clamp(min=1e-3)).clamp(1.0, max_weight)
            wt = torch.where(t > 0, torch.ones_like(t), wneg.expand_as(t))
            terms.append(F.binary_cross_entropy_with_logits(z, t, weight=wt))
        total = total + (1.0 if d == 1 else long_weight) * sum(terms) / 2
    return total


def _lr_at(step: int, total: int, warm: int, peak: float) -> float:
    if step < warm:
        return peak * (step + 1) / warm
    return peak * 0.5 * (1 + math.cos(math.pi * (step - warm) / max(total - warm, 1)))


def train_litesam(data: MaskSet, steps: int, batch: int, crop, prompts: int, lr: float, weight_decay: float,
                  loss: str = "levels", seed: int = 0, cfg: LiteSAMConfig | None = None,
                  progress: bool = False, log_every: int = 50,
                  aff_weight: float = 1.0, long_weight: float = 0.5) -> tuple[LiteSAM, list[dict]]:
    """Train a LiteSAM on ``data``; returns (model in eval mode, log rows every ``log_every`` steps)."""
    if len(data) == 0:
        raise ValueError("train_litesam: the training set is empty")
    torch.manual_seed(seed)
    torch.use_deterministic_algorithms(True)
    rng = np.random.default_rng(seed)
    model = LiteSAM(cfg)
    opt = torch.optim.AdamW(model.parameters(), lr=lr, weight_decay=weight_decay)
    it = range(steps)
    if progress:
        from tqdm import tqdm
        it = tqdm(it, desc="train LiteSAM", unit="step")
    log, acc = [], {}
    model.train()
    for step in it:
        for g in opt.param_groups:
            g["lr"] = _lr_at(step, steps, min(100, steps // 10 + 1), lr)
        x, pts, tg, ids = sample_batch(data, rng, batch, crop, prompts, with_ids=True)
        state = model.encode(x)
        z, iou = model.decode(state, pts, (x.shape[-2] / WORK_SCALE, x.shape[-1] / WORK_SCALE))
        terms = litesam_loss(z, iou, tg, loss, rng)
        terms["affinity"] = affinity_loss(state["aff"], ids, offsets=state["offsets"], long_weight=long_weight)
        total = terms["mask"] + terms["iou_mse"] + aff_weight * terms["affinity"]
        opt.zero_grad()
        total.backward()
        opt.step()
        for k, v in terms.items():
            acc[k] = acc.get(k, 0.0) + float(v.detach())
        if (step + 1) % log_every == 0 or step + 1 == steps:
            n = (step % log_every) + 1
            row = {"step": step + 1, **{k: round(v / n, 5) for k, v in acc.items()}}
            log.append(row)
            acc = {}
            if progress:
                it.set_postfix(loss=row["mask"], iou=row["iou"])
    return model.eval(), log


def add_arguments(p) -> None:
    p.add_argument("--preset", default="classroom", choices=sorted(PRESETS), help="training preset")
    p.add_argument("--seed", type=int, default=0, help="torch / numpy seed of the training run")
    p.add_argument("--threads", type=int, default=2, help="torch threads (the weights depend on it)")
    p.add_argument("--workers", type=int, default=2, help="processes rendering the training images")
    p.add_argument("--steps", type=int, default=None, help="override the preset's optimiser steps")
    p.add_argument("--streets", type=int, default=None, help="override the preset's number of training streets")
    p.add_argument("--aff-weight", type=float, default=None, help="override the preset's affinity-loss weight")
    p.add_argument("--long-range", type=int, nargs="*", default=None,
                   help="override the preset's long-range affinity offsets (stride-4 px; none: short-range only)")
    p.add_argument("--long-weight", type=float, default=None, help="override the preset's long-range loss weight")
    p.add_argument("--out", default=str(default_checkpoint()), help="checkpoint to write")


def run(args) -> int:
    for name in ("threads", "workers"):
        if getattr(args, name) < 1:
            raise ValueError(f"--{name}: expected a positive integer, got {getattr(args, name)}")
    P = dict(PRESETS[args.preset])
    if args.steps is not None:
        P["steps"] = args.steps
    if args.streets is not None:
        P["streets"] = args.streets
    for name in ("aff_weight", "long_weight"):
        if getattr(args, name) is not None:
            P[name] = getattr(args, name)
    if args.long_range is not None:
        if any(d < 2 for d in args.long_range):
            raise ValueError(f"--long-range: expected offsets >= 2 (1 is the neighbour), got {args.long_range}")
        P["long_range"] = tuple(args.long_range)
    torch.set_num_threads(args.threads)
    t0 = time.perf_counter()
    jobs = scan_jobs(P["streets"], P["scans"], TRAIN_SEED0, rigs=RIGS)
    data = build_maskset(jobs, workers=args.workers, progress=True)
    t1 = time.perf_counter()
    print(f"[train-sam] {len(data)} images from {P['streets']} streets (seeds {TRAIN_SEED0}.."
          f"{TRAIN_SEED0 + P['streets'] - 1}) in {t1 - t0:.0f} s; fingerprint {data.fingerprint()}")
    model, log = train_litesam(data, P["steps"], P["batch"], P["crop"], P["prompts"], P["lr"],
                               P["weight_decay"], P["loss"], args.seed, cfg=LiteSAMConfig(long_range=tuple(P["long_range"])),
                               progress=True, aff_weight=P["aff_weight"], long_weight=P["long_weight"])
    t2 = time.perf_counter()
    meta = {"preset": args.preset, "params": {k: list(v) if isinstance(v, tuple) else v for k, v in P.items()},
            "seed": args.seed, "threads": args.threads, "train_seeds": [TRAIN_SEED0, TRAIN_SEED0 + P["streets"] - 1],
            "images": len(data), "data_fingerprint": data.fingerprint(), "data_seconds": round(t1 - t0, 1),
            "train_seconds": round(t2 - t1, 1), "log": log, "torch": str(torch.__version__),
            "n_parameters": sum(p.numel() for p in model.parameters())}
    save_litesam(model, args.out, meta)
    print(f"[train-sam] {P['steps']} steps in {t2 - t1:.0f} s; final mask loss {log[-1]['mask']:.4f}, "
          f"IoU {log[-1]['iou']:.3f}; wrote {args.out}")
    return 0

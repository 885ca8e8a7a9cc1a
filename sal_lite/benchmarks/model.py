"""SAL model speed: inference seconds per KITTI-like scan and training steps per second.

    python -m sal_lite bench model [--threads 2] [--scan FILE.bin ...] [--ckpt shipped|PATH|random]

The model timed is the shipped pseudo-trained checkpoint by default (its preset and token dimension),
on torch's default thread count (one per core, as ``predict`` runs) unless ``--threads`` says.

Scans: the shipped ``data_samples/kitti`` scan 000000 (~56k points) and, when present, the
real KITTI scan ``../shared/real/kitti_raw_scans/000000.bin`` (~124k points), or ``--scan``.
Baselines in the same process: (1) the model's plain forward (every decoder layer's heads and
full (Q, V) masks through ``nn.MultiheadAttention``) followed by the same flattening, which
``predict`` replaces by its ``final_only`` path (attention masks built chunk by chunk, a query whose
mask is one object attending over its open voxels only, the last layer's masks for the kept queries
only; the same segments to the bit and the tokens within 1e-6, checked here on every scan);
(2) training steps with every masked attention row
dense (no :func:`~sal_lite.model.decoder.pair_attention`), from the same weights; (3) one 16-channel
3×3×3 submanifold convolution against dense ``torch.nn.functional.conv3d`` on the scan's occupied grid (cropped to |x|, |y| < 20 m
so the dense grid fits in memory). Times are medians over ``--repeats`` runs after one warm-up.
Bars: classroom inference < 1 s per scan on 2 cores (issue 6); ≤ 0.3 s on the real scan (issue 13).
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from ..data import read_bin
from ..data.samples import kitti_sequence, real_kitti_scan
from ..model.augment import standard_augment
from ..model.data import load_samples
from ..model.infer import predict_points
from ..utils import nonneg_int, positive_int
from ..model.losses import scan_loss
from ..model.network import SALModel, count_parameters
from ..model.presets import get_preset
from ..model.sparse import OFFSETS_3, SparseTensor, SubMConv3d, voxelize
from . import add_json_argument, report, text_output



def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--threads", type=nonneg_int, default=0,
                   help="torch CPU threads (0 = torch's default, one per core, as predict runs)")
    p.add_argument("--scan", nargs="*", default=None, help="velodyne .bin files (default: sample + real)")
    p.add_argument("--preset", default="classroom", help="preset of the 'random' model (a checkpoint brings its own)")
    p.add_argument("--ckpt", default="shipped",
                   help="model timed: 'shipped' (sal_lite/assets/sal_classroom_pseudo.pt, what the demo runs), a "
                        "checkpoint path, or 'random' (an untrained --preset model with --token-dim)")
    p.add_argument("--token-dim", type=positive_int, default=512, help="token head size of the 'random' model (CLIP ViT-L: 768)")
    p.add_argument("--repeats", type=positive_int, default=5, help="timed runs per measurement (the median is reported)")
    p.add_argument("--train-steps", type=positive_int, default=4)
    add_json_argument(p)


def _time(fn, repeats: int) -> float:
    """Median seconds of ``repeats`` calls after one warm-up (a shared machine's outliers do not move it)."""
    fn()                                                                  # warm-up
    ts = []
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts))


def conv_baseline(xyz: np.ndarray, voxel: float, repeats: int) -> tuple[float, float, int]:
    """(sparse s, dense s, occupied voxels) of one 16→16 conv on the cropped occupied grid."""
    crop = xyz[(np.abs(xyz[:, 0]) < 20) & (np.abs(xyz[:, 1]) < 20)]
    coords, _ = voxelize(torch.from_numpy(crop), voxel)
    coords[:, 1:] -= coords[:, 1:].min(0).values
    feats = torch.randn(len(coords), 16)
    conv = SubMConv3d(16, 16)
    w = torch.zeros(16, 16, 3, 3, 3)
    for k, (dx, dy, dz) in enumerate(OFFSETS_3.tolist()):
        w[:, :, dx + 1, dy + 1, dz + 1] = conv.weight[k].detach().T
    dims = (coords[:, 1:].max(0).values + 1).tolist()
    dense = torch.zeros(1, 16, *dims)
    dense[0, :, coords[:, 1], coords[:, 2], coords[:, 3]] = feats.T
    with torch.no_grad():
        t_sparse = _time(lambda: conv(SparseTensor(feats, coords)), repeats)   # includes the neighbour lookup
        t_dense = _time(lambda: F.conv3d(dense, w, padding=1), repeats)
    return t_sparse, t_dense, len(coords)


def train_speed(preset, token_dim: int, steps: int, init: dict | None = None, sparse: bool = True) -> float:
    """Training steps per second (batch = preset batch size) on the sample scans' GT, from the
    weights ``init`` (a trained model's: its masks are object masks, as for most of a training;
    None: a fresh model). ``sparse`` False: every masked cross-attention row dense (the baseline
    of :func:`~sal_lite.model.decoder.sparse_cross_attention`)."""
    from ..model import decoder
    samples = load_samples(kitti_sequence(), "gt", limit=4)
    rng = np.random.default_rng(0)
    tok = [torch.nn.functional.normalize(torch.randn(int(s.instance.max()), token_dim), dim=1) for s in samples]
    model = SALModel(preset.model, token_dim).train()
    if init is not None:
        model.load_state_dict(init)
    opt = torch.optim.AdamW(model.parameters(), lr=preset.train.lr)
    bs = preset.train.batch_size

    def step(i=[0]):
        idx = [(i[0] * bs + j) % len(samples) for j in range(bs)]
        i[0] += 1
        batch = [standard_augment(samples[j], rng) for j in idx]
        outs = model([torch.from_numpy(s.points) for s in batch])
        loss = sum(scan_loss(o, torch.from_numpy(s.instance), tok[j], preset.train.loss_weights,
                             preset.train.loss_points)[0] for o, s, j in zip(outs, batch, idx))
        opt.zero_grad()
        loss.backward()
        opt.step()
    share = decoder.SPARSE_SHARE
    try:
        decoder.SPARSE_SHARE = share if sparse else 0.0
        return 1.0 / _time(step, steps)
    finally:
        decoder.SPARSE_SHARE = share


def run(args: argparse.Namespace) -> int:
    if args.threads:
        torch.set_num_threads(args.threads)
    args.threads = torch.get_num_threads()
    torch.manual_seed(0)
    preset = get_preset(args.preset)
    real = real_kitti_scan()
    scans = [Path(s) for s in args.scan] if args.scan else [kitti_sequence() / "velodyne" / "000000.bin"] + (
        [real] if real.is_file() else [])
    if args.ckpt == "random":
        model = SALModel(preset.model, args.token_dim).eval()
    else:
        from ..data.samples import checkpoint
        from ..model.infer import load_model
        model, preset = load_model(checkpoint("pseudo") if args.ckpt == "shipped" else Path(args.ckpt))
        args.token_dim = model.token_dim
    with text_output(args.json):
        rows, sps, sps_dense = _measure(args, preset, model, scans)
    first = rows[0]
    figures = {"inference_s_per_scan": first["inference_s"], "sparse_conv_s": first["sparse_conv_s"],
               "train_steps_per_s": sps}
    on_real = [r for r in rows if Path(r["scan"]).resolve() == real.resolve()]
    if on_real:                                       # the issue-13 bar: <= 0.3 s on the real 124k-point scan
        figures["inference_s_real_scan"] = on_real[0]["inference_s"]
    report("model", figures, {"dense_conv_s": first["dense_conv_s"], "plain_forward_s": first["plain_forward_s"],
                              "train_steps_per_s_dense_attention": sps_dense},
           first["dense_conv_s"] / max(first["sparse_conv_s"], 1e-12), args.json,
           {"scans": rows, "preset": preset.name, "token_dim": args.token_dim, "ckpt": args.ckpt})
    return 0


def _measure(args, preset, model, scans) -> tuple[list[dict], float]:
    """Per scan: inference time, voxels, one sparse vs dense conv; then training steps / s."""
    rows = []
    print(f"preset {preset.name}: {count_parameters(model) / 1e6:.2f} M parameters "
          f"(token_dim {args.token_dim}); paper preset: "
          f"{count_parameters(SALModel(get_preset('paper').model, 768)) / 1e6:.2f} M; torch threads {args.threads}")
    for path in scans:
        pts = read_bin(path)
        n_vox = len(voxelize(torch.from_numpy(pts[:, :3]), preset.model.voxel_size)[0])
        cfg = getattr(model, "infer_cfg", None) or preset.infer
        fast, plain = predict_points(model, pts, cfg), predict_points(model, pts, cfg, final_only=False)
        # the same segments to the bit; tokens to float rounding: the fast path computes the one-object attention
        # rows over their open pairs and the last masks in voxel-major order (measured: 6e-8 / 9e-8 on the
        # sample / real scan with the shipped checkpoint)
        if not np.array_equal(fast[0], plain[0]) or fast[1].shape != plain[1].shape:
            raise RuntimeError(f"{path}: predict_points and the plain forward give different segments "
                               f"(a bug in the inference path)")
        tok_diff = float(np.abs(fast[1] - plain[1]).max(initial=0.0))
        if tok_diff > 1e-6:
            raise RuntimeError(f"{path}: predict_points and the plain forward disagree (a bug in the inference path): "
                               f"expected tokens within 1e-6, got a difference of {tok_diff:.1e}")
        t = _time(lambda: predict_points(model, pts, cfg), args.repeats)
        tp = _time(lambda: predict_points(model, pts, cfg, final_only=False), args.repeats)
        print(f"inference {path.name} ({path.parent.parent.name}): {len(pts)} points, {n_vox} voxels: "
              f"{t:.3f} s/scan  ({t / 1.0:.2f} × the 1 s bar); plain forward {tp:.3f} s -> predict/plain = "
              f"{t / tp:.2f} (identical segments, tokens within {tok_diff:.0e})")
        ts, td, nv = conv_baseline(pts[:, :3], preset.model.voxel_size, args.repeats)
        print(f"  one 16-ch submanifold conv on {nv} voxels (|x|,|y|<20 m): sparse {ts * 1e3:.1f} ms "
              f"vs dense conv3d {td * 1e3:.1f} ms -> sparse/dense = {ts / td:.2f}")
        rows.append({"scan": str(path), "points": len(pts), "voxels": n_vox, "inference_s": t, "plain_forward_s": tp,
                     "sparse_conv_s": ts, "dense_conv_s": td, "conv_voxels": nv})
    init = None if args.ckpt == "random" else model.state_dict()            # the timed model's weights
    sps = train_speed(preset, args.token_dim, args.train_steps, init)
    dense = train_speed(preset, args.token_dim, args.train_steps, init, sparse=False)
    print(f"training ({preset.name}, batch {preset.train.batch_size}, sample-scan GT, token_dim "
          f"{args.token_dim}, from {'a fresh model' if init is None else 'the timed weights'}): {sps:.2f} steps/s "
          f"({1 / sps:.2f} s/step); every attention row dense: {dense:.2f} steps/s -> sparse/dense = {dense / sps:.2f}")
    return rows, sps, dense

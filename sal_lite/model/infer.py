"""SAL model inference and the ``predict`` command (paper App. A.2).

Per point, the instance is the argmax over kept queries of objectness × mask probability;
queries with objectness below ``obj_threshold`` are dropped; the overlap filter removes a
query whose flattened segment keeps less than ``overlap_threshold`` of its own mask
(paper Table A.1: 0.0 = off). Output: instance ids (0 = no segment, 1..K contiguous) and one
token per instance, written in the pseudo-label format (``sal_lite.lidar.pseudo_io``) and
layout: ``OUT/sequences/XX/pseudo/NNNNNN.npz``, as ``pseudo-label`` writes it, so every reader
of pseudo-labels (``train --labels pseudo --labels-root OUT``, ``prompt --labels``, the
zero-shot evaluation) reads predictions too. OUT defaults to ``out/predict``, never the
input dataset; an OUT holding files that ``predict`` did not write (a pseudo-label root, a
dataset) is refused unless ``--overwrite`` (:func:`~sal_lite.utils.claim_out_dir`), a second
run into it while one is writing is refused (:class:`~sal_lite.utils.OutputLock`), and
SIGINT / SIGTERM stop it between two scans (exit 130 / 143).

    python -m sal_lite predict --ckpt runs/classroom.pt --data data_samples/kitti/sequences/00
    # -> out/predict/sequences/00/pseudo/000000.npz ...
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from ..errors import Interrupted
from ..lidar.pseudo_io import pseudo_path, write_pseudo
from ..utils import (DeferredSignals, OutputLock, claim_out_dir, ensure_writable_dir, from_settings, load_state,
                     nonneg_int, point_columns_int, positive_int, probability)
from ..utils import load_checkpoint as _load
from .network import SALModel
from .presets import InferConfig, Preset, check_removed, preset_from_dict, removed_settings


def load_checkpoint(path: str | Path, preset: str | None = None, token_dim: int | None = None,
                    map_location: str = "cpu") -> dict:
    """Load a SAL model checkpoint dict (``weights_only``: :func:`sal_lite.utils.load_checkpoint`);
    raise ValueError naming the file if it is not one or was trained with a removed option
    (:func:`~sal_lite.model.presets.check_removed`), or naming both sides if ``preset`` /
    ``token_dim`` (when given) differ from the checkpoint's."""
    path = Path(path)
    ck = _load(path, "SAL model checkpoint", map_location)
    if "model" not in ck or "preset" not in ck or "token_dim" not in ck:
        raise ValueError(f"{path}: expected a SAL model checkpoint (keys model, preset, token_dim), "
                         f"got keys {sorted(ck)[:6]}")
    from_settings(lambda: removed_settings(ck["preset"]), path, "SAL model checkpoint")
    check_removed(ck["preset"], str(path))          # trained with a removed option: one line naming it
    from_settings(lambda: preset_from_dict(ck["preset"]), path, "SAL model checkpoint")
    have_p, have_d = from_settings(lambda: (ck["preset"]["name"], int(ck["token_dim"])), path,
                                   "SAL model checkpoint")
    if (preset is not None and preset != have_p) or (token_dim is not None and int(token_dim) != have_d):
        raise ValueError(f"{path}: checkpoint has preset {have_p!r} with token_dim {have_d}, but preset "
                         f"{preset if preset is not None else have_p!r} with token_dim "
                         f"{token_dim if token_dim is not None else have_d} was requested")
    return ck


#: where the final layer's CLIP tokens come from: ``final`` — the checkpoint's segment namer where it has one
#: (``ModelConfig.segment_namer``, fitted by ``refit-tokens``; ours), else its final-layer query head (``query``);
#: ``query`` — the final-layer head where the checkpoint has one (``ModelConfig.final_token_head``, written by
#: ``train`` with it or by ``refit-tokens``; ours), else the shared one; ``shared`` — the head shared by every
#: decoder layer, trained with the paper's L_token
TOKEN_HEADS = ("final", "query", "shared")


def load_model(path: str | Path, preset: str | None = None, token_dim: int | None = None,
               device: str = "cpu", token_head: str = "final") -> tuple[SALModel, Preset]:
    """Model (eval mode) and its preset from a checkpoint written by ``train`` (or ``refit-tokens``);
    ``token_head``: see :data:`TOKEN_HEADS` (``shared``: the paper's tokens of a refitted checkpoint)."""
    if token_head not in TOKEN_HEADS:
        raise ValueError(f"token_head {token_head!r}: expected one of {TOKEN_HEADS}")
    ck = load_checkpoint(path, preset, token_dim)
    p = preset_from_dict(ck["preset"])
    model = SALModel(p.model, int(ck["token_dim"]))
    load_state(model, ck["model"], path, "SAL model checkpoint")
    if token_head in ("query", "shared"):
        model.namer = None
    if token_head == "shared":
        model.decoder.final_token = None
    model.infer_cfg = p.infer            # predict_points / predict_segments default to the checkpoint's own settings
    return model.to(device).eval(), p


def flatten_queries(obj: torch.Tensor, masks: torch.Tensor, cfg: InferConfig
                    ) -> tuple[torch.Tensor, torch.Tensor]:
    """obj (Q,) logits, masks (Q, V) logits -> (voxel ids (V,) int64 0..K, kept query index (K,)).

    Score of query q at voxel v: sigmoid(obj_q) · sigmoid(mask_qv); each voxel goes to the
    best kept query if that query's mask probability there is ≥ 0.5, else 0.
    """
    keep = kept_queries(obj, cfg)
    return flatten_kept(obj, masks.index_select(0, keep).T.contiguous(), keep, cfg)


def kept_queries(obj: torch.Tensor, cfg: InferConfig) -> torch.Tensor:
    """Indices of the queries whose objectness passes ``cfg.obj_threshold``."""
    return torch.nonzero(obj.sigmoid() >= cfg.obj_threshold).flatten()


def flatten_kept(obj: torch.Tensor, kept_t: torch.Tensor, keep: torch.Tensor, cfg: InferConfig
                 ) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`flatten_queries` given the kept queries ``keep`` (:func:`kept_queries`) and their mask
    logits only, voxel-major: ``kept_t`` (V, len(keep)), which is overwritten (its sigmoid, in place).
    Inference computes no other rows, and in this layout every per-voxel reduction runs along
    contiguous memory (measured 1.6× faster than (K, V) on two threads)."""
    V = kept_t.shape[0]
    if len(keep) == 0 or V == 0:
        return torch.zeros(V, dtype=torch.int64), keep[:0]
    prob = kept_t.sigmoid_()                                              # (V, Qk)
    best = (prob * obj[keep].sigmoid()).max(1).indices                    # (V,) first maximum, as argmax; faster
    fg = prob.gather(1, best[:, None])[:, 0] >= 0.5
    area = torch.bincount(best[fg], minlength=len(keep)).numpy()          # voxels each query wins
    ok = area > 0
    if cfg.overlap_threshold > 0:                                         # 0 = off: a mask's own size is not needed
        own = torch.count_nonzero(prob >= 0.5, dim=0).numpy()             # voxels of its own mask
        ok &= ~((own > 0) & (area / np.maximum(own, 1) < cfg.overlap_threshold))
    lut = np.zeros(len(keep), np.int64)
    lut[ok] = np.arange(1, int(ok.sum()) + 1)                              # segment ids in query order
    ids = torch.where(fg, torch.from_numpy(lut)[best], 0)
    return ids, keep[torch.from_numpy(ok)]


@torch.no_grad()
def predict_segments(model: SALModel, points: np.ndarray, cfg: InferConfig | None = None,
                     final_only: bool = True) -> tuple[np.ndarray, dict, torch.Tensor]:
    """One scan (N, 4) float32 -> (instance (N,) int32 0..K, final-layer prediction dict,
    kept query index (K,)): segment id i is query ``kept[i-1]``. An empty scan gives an
    empty instance array and ``{}``. cfg defaults to the checkpoint preset's InferConfig.
    ``final_only`` (default) runs the decoder's inference path; False the plain forward of every
    layer (slower: ``bench model``'s baseline, which checks on every scan it times that both give
    the same segments and the tokens within 1e-6). With ``final_only`` the prediction dict is in
    lazy form (``mask_embed`` / ``mask_feats`` instead of ``masks``: :func:`~.decoder.mask_logits`)."""
    cfg = cfg or getattr(model, "infer_cfg", None) or InferConfig(0.5, 0.0)   # load_model sets infer_cfg
    points = np.asarray(points, np.float32)
    if points.ndim != 2 or points.shape[1] != 4:
        raise ValueError(f"points must be (N, 4) float32, got {points.shape}")
    if len(points) == 0:
        return np.zeros(0, np.int32), {}, torch.zeros(0, dtype=torch.int64)
    model.eval()
    dev = next(model.parameters()).device
    out = model([torch.from_numpy(points).to(dev)], final_only=final_only)[0]
    final = {k: v.cpu() for k, v in out["preds"][-1].items()}
    if "masks" in final:                                                  # the plain forward
        vox_ids, kept = flatten_queries(final["obj"], final["masks"], cfg)
    else:                                                                 # final_only: lazy, kept rows only
        keep = kept_queries(final["obj"], cfg)
        kept_t = final["mask_feats"] @ final["mask_embed"].index_select(0, keep).T   # (V, K)
        vox_ids, kept = flatten_kept(final["obj"], kept_t, keep, cfg)
    return vox_ids[out["point2voxel"].cpu()].numpy().astype(np.int32), final, kept


def predict_points(model: SALModel, points: np.ndarray, cfg: InferConfig | None = None,
                   final_only: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """One scan (N, 4) float32 -> (instance (N,) int32 0..K, tokens (K, D) float32): each segment's
    token from the model's segment namer where it has one (``model.namer``, :mod:`.namer`; ours), else
    from its query. An empty scan gives empty outputs. cfg defaults to the checkpoint preset's InferConfig.
    """
    inst, final, kept = predict_segments(model, points, cfg, final_only)
    if not final:
        return inst, np.zeros((0, model.token_dim), np.float32)
    if model.namer is not None:
        return inst, model.namer.name_segments(points, inst, len(kept))
    return inst, final["tokens"][kept].numpy().astype(np.float32)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--ckpt", required=True, help="checkpoint written by 'train'")
    p.add_argument("--data", required=True, help="sequence folder or root with sequences/XX")
    p.add_argument("--out", default="out/predict",
                   help="output root: predictions go to OUT/sequences/XX/pseudo/NNNNNN.npz (the pseudo-label layout)")
    p.add_argument("--point-columns", type=point_columns_int, default=None,
                   help="float32 columns per point in velodyne/*.bin (default: the folder's layout.json, else 4)")
    p.add_argument("--limit", type=positive_int, default=None, help="at most this many scans per sequence")
    p.add_argument("--obj-threshold", type=probability, default=None, help="override the preset's objectness cut")
    p.add_argument("--overlap-threshold", type=probability, default=None, help="override the overlap filter (0 = off)")
    p.add_argument("--threads", type=nonneg_int, default=0, help="torch CPU threads (0 = torch default)")
    p.add_argument("--overwrite", action="store_true",
                   help="write into an --out that holds files predict did not write (e.g. a pseudo-label root)")


def predict_dataset(ckpt: str | Path, data: str | Path, out: str | Path, obj_threshold: float | None = None,
                    overlap_threshold: float | None = None, point_columns: int | None = None,
                    limit: int | None = None, overwrite: bool = False) -> list[Path]:
    """Predict every scan (the first ``limit``) of each sequence under ``data`` with the model
    ``ckpt`` and write ``out/sequences/XX/pseudo/NNNNNN.npz`` (pseudo-label format); thresholds
    default to the checkpoint preset's. Returns the folders written.

    ``out`` must be new, empty or predict's own unless ``overwrite``; raises
    :class:`~sal_lite.errors.Interrupted` after a SIGINT / SIGTERM (between two scans)."""
    from tqdm import tqdm

    from ..data import load_sequence
    from ..data.checks import check_sequence, load_frame
    from .data import sequence_dirs
    seqs = sequence_dirs(data)
    opened = [load_sequence(d, point_columns) for d in seqs]
    if not any(len(q) for q in opened):
        raise FileNotFoundError(f"{data}: expected scans velodyne/NNNNNN.bin, got none")
    claim_out_dir(out, "predict", overwrite)
    for seq_dir, seq in zip(seqs, opened):                        # before any computation
        ensure_writable_dir(pseudo_path(out, seq_dir.name, "x").parent, "--out")
        check_sequence(seq, cameras=False)
    model, preset = load_model(ckpt)
    cfg = InferConfig(preset.infer.obj_threshold if obj_threshold is None else obj_threshold,
                      preset.infer.overlap_threshold if overlap_threshold is None else overlap_threshold)
    written, n_done, n_all = [], 0, sum(len(q.scan_ids[:limit]) for q in opened)
    with OutputLock(out), DeferredSignals() as signals:
        for seq_dir, seq in zip(seqs, opened):
            scans = seq.scan_ids[:limit]
            for sid in tqdm(scans, desc=f"predict {seq_dir.name}"):
                if signals.pending() is not None:
                    raise Interrupted(signals.signum, f"{n_done} of {n_all} scans written; rerun the same "
                                                      f"command to write them all")
                inst, tok = predict_points(model, load_frame(seq, sid, images=False, labels=False).points, cfg)
                write_pseudo(pseudo_path(out, seq_dir.name, sid), inst, tok,
                             {"source": "sal_model", "ckpt": str(ckpt), "preset": preset.name,
                              "obj_threshold": cfg.obj_threshold, "overlap_threshold": cfg.overlap_threshold})
                n_done += 1
            folder = pseudo_path(out, seq_dir.name, "x").parent
            print(f"wrote {len(scans)} predictions to {folder}")
            written.append(folder)
    return written


def run(args: argparse.Namespace) -> int:
    if args.threads:
        torch.set_num_threads(args.threads)
    predict_dataset(args.ckpt, args.data, args.out, args.obj_threshold, args.overlap_threshold,
                    args.point_columns, args.limit, args.overwrite)
    return 0

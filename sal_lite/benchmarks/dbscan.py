"""DBSCAN ensemble vs six scikit-learn DBSCAN runs on one scan (paper App. A.1, Table B.6).

Loads a scan, removes the ground (Patchwork++ by default, a fresh estimator), then times, in
this process and on the same non-ground points, ``sklearn.cluster.DBSCAN`` at every radius and
:func:`sal_lite.lidar.dbscan.dbscan_ensemble` (median of ``--repeats``), checks that every
partition is identical, and prints the speed-up ratio. Exit status 1 if any partition differs.
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from ..data.kitti import read_bin
from ..lidar.dbscan import PAPER_RADII, cluster_pool, dbscan_ensemble, same_partition
from ..lidar.ground import PRESETS as GROUND_PRESETS, remove_ground
from ..utils import positive_float, positive_int
from . import add_json_argument, report, text_output



def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scan", type=Path, default=None,
                        help="(N, 4) float32 .bin scan (default: ../shared/real/kitti_raw_scans/000000.bin)")
    parser.add_argument("--ground", choices=["patchworkpp", "plane", "none"], default="patchworkpp",
                        help="ground removal before clustering (paper preset parameters)")
    parser.add_argument("--radii", type=positive_float, nargs="+", default=list(PAPER_RADII), help="metres")
    parser.add_argument("--min-samples", type=positive_int, default=1, help="DBSCAN min_samples")
    parser.add_argument("--repeats", type=positive_int, default=3, help="timed repeats (median reported)")
    add_json_argument(parser)


def sklearn_ensemble(xyz: np.ndarray, radii, min_samples: int) -> list[np.ndarray]:
    """The baseline: one ``sklearn.cluster.DBSCAN`` fit per radius -> list of (N,) labels."""
    from sklearn.cluster import DBSCAN
    return [DBSCAN(eps=r, min_samples=min_samples).fit(xyz).labels_ for r in radii]


def _timed(fn, *args):
    """fn(*args), wall seconds, CPU seconds of this process (robust on a shared machine)."""
    t0, c0 = time.perf_counter(), time.process_time()
    out = fn(*args)
    return out, time.perf_counter() - t0, time.process_time() - c0


def _ground(points: np.ndarray, method: str) -> tuple[np.ndarray, dict]:
    """Ground mask (N,) bool and its statistics (fraction, median z, seconds, determinism)."""
    if method == "none":
        return np.zeros(len(points), bool), {"method": "none"}
    params = next(p.params for p in GROUND_PRESETS.values() if p.method == method)
    mask, seconds, _ = _timed(lambda: remove_ground(points, method, **params))
    again = remove_ground(points, method, **params)
    return mask, {"method": method, "params": params, "fraction": round(float(mask.mean()), 4),
                  "median_z_m": round(float(np.median(points[mask, 2])), 3) if mask.any() else None,
                  "seconds": round(seconds, 4), "deterministic": bool(np.array_equal(mask, again))}


def measure(xyz: np.ndarray, radii, min_samples: int, repeats: int) -> dict:
    """Time both (alternating, median of ``repeats``) and compare every partition."""
    t_ens, t_sk = [], []
    for _ in range(repeats):
        ours, *t = _timed(dbscan_ensemble, xyz, radii, min_samples)
        t_ens.append(t)
        ref, *t = _timed(sklearn_ensemble, xyz, radii, min_samples)
        t_sk.append(t)
    same = [bool(same_partition(a, b)) for a, b in zip(ours, ref)]
    exact = [bool(np.array_equal(a, b)) for a, b in zip(ours, ref)]
    (sk, sk_cpu), (ens, ens_cpu) = np.median(t_sk, 0), np.median(t_ens, 0)
    return {"radii": list(radii), "min_samples": min_samples, "repeats": repeats,
            "sklearn_s": round(sk, 4), "ensemble_s": round(ens, 4), "speedup": round(sk / ens, 2),
            "sklearn_cpu_s": round(sk_cpu, 4), "ensemble_cpu_s": round(ens_cpu, 4),
            "speedup_cpu": round(sk_cpu / ens_cpu, 2),
            "identical_partitions": same, "identical_labels": exact, "all_identical": all(same),
            "n_clusters": [int(l.max()) + 1 for l in ours],
            "n_noise": [int((l < 0).sum()) for l in ours],
            "pool_size_unique": len(cluster_pool(xyz, ours))}


def run(args: argparse.Namespace) -> int:
    if args.repeats < 1:
        raise ValueError(f"--repeats: expected >= 1, got {args.repeats}")
    from ..data.samples import real_kitti_scan
    args.scan = args.scan or real_kitti_scan()
    points = read_bin(args.scan)
    ground, g_stats = _ground(points, args.ground)
    xyz = points[~ground, :3]
    res = {"scan": str(args.scan), "n_points": len(points), "n_nonground": len(xyz),
           "ground": g_stats, **measure(xyz, args.radii, args.min_samples, args.repeats)}
    with text_output(args.json):
        print(f"{args.scan}: {len(points)} points, ground ({args.ground}) "
              f"{g_stats.get('fraction', 0):.1%}, {len(xyz)} clustered")
        for r, n, same in zip(res["radii"], res["n_clusters"], res["identical_partitions"]):
            print(f"  r = {r:.4f} m: {n:5d} clusters, identical to sklearn: {same}")
        print(f"{len(res['radii'])} sklearn DBSCAN runs: {res['sklearn_s']:.3f} s, ensemble: "
              f"{res['ensemble_s']:.3f} s, speed-up {res['speedup']:.1f}x wall-clock, "
              f"{res['speedup_cpu']:.1f}x CPU time (median of {args.repeats})")
    report("dbscan", {"ensemble_s": res["ensemble_s"], "ensemble_cpu_s": res["ensemble_cpu_s"]},
           {"sklearn_s": res["sklearn_s"], "sklearn_cpu_s": res["sklearn_cpu_s"]}, res["speedup"], args.json, res)
    return 0 if res["all_identical"] else 1

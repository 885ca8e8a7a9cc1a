"""Every benchmark ends with sal_lite.benchmarks.report: one JSON shape (figures, baseline, ratio, threads)."""
from __future__ import annotations

import argparse
import json

import pytest

from sal_lite.benchmarks import report


def test_report_shape_and_ratio(capsys):
    out = report("x", {"ours_s": 0.5}, {"base_s": 2.0}, 4.0, True, {"n": 3})
    printed = json.loads(capsys.readouterr().out)
    assert printed == out
    assert set(out) == {"bench", "figures", "baseline", "ratio", "threads", "details"}
    assert out["ratio"] == 4.0 and out["threads"]["cpu_count"] >= 1


def test_flatten_bench_json_is_one_object_with_the_loop_as_baseline(capsys):
    from sal_lite.benchmarks import flatten
    p = argparse.ArgumentParser()
    flatten.add_arguments(p)
    assert flatten.run(p.parse_args(["--masks", "30", "--repeat", "1", "--json"])) == 0
    out = json.loads(capsys.readouterr().out)                     # nothing else printed
    assert out["bench"] == "flatten" and "loop_nms_area_s" in out["baseline"]
    assert out["ratio"] == pytest.approx(out["baseline"]["loop_nms_area_s"] / out["figures"]["nms_area_s"], rel=1e-2)


def test_pseudo_bench_mean_std_over_streets():
    from sal_lite.benchmarks.pseudo import mean_std
    streets = [{"NMS area": {"pq": 40.0, "pq_things": 30.0}}, {"NMS area": {"pq": 50.0, "pq_things": 34.0}}]
    s = mean_std(streets)
    assert s["NMS area"]["pq"] == (45.0, 5.0) and s["NMS area"]["pq_things"] == (32.0, 2.0)
    assert mean_std(streets[:1])["NMS area"]["pq"] == (40.0, 0.0)


def test_model_bench_times_the_shipped_checkpoint_by_default(capsys):
    from sal_lite.benchmarks import model
    from sal_lite.data.samples import checkpoint, kitti_sequence
    from sal_lite.model.infer import load_checkpoint
    p = argparse.ArgumentParser()
    model.add_arguments(p)
    scan = str(kitti_sequence() / "velodyne" / "000000.bin")
    assert model.run(p.parse_args(["--scan", scan, "--repeats", "1", "--train-steps", "1", "--json"])) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["details"]["token_dim"] == int(load_checkpoint(checkpoint("pseudo"))["token_dim"]) != 512
    assert out["figures"]["inference_s_per_scan"] > 0 and out["figures"]["train_steps_per_s"] > 0
    assert model.run(p.parse_args(["--scan", scan, "--repeats", "1", "--train-steps", "1", "--json",
                                   "--ckpt", "random", "--token-dim", "64"])) == 0
    assert json.loads(capsys.readouterr().out)["details"]["token_dim"] == 64

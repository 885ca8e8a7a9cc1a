"""The end-to-end demo (sal_lite.experiments.demo, command sal_lite.commands.demo): report numbers equal a direct library computation;
bad input (empty / unknown-word query, mismatched checkpoint) gives a clear message."""
from __future__ import annotations

import argparse

import pytest
import torch

from sal_lite.commands import demo as demo_cmd
from sal_lite.experiments import demo
from sal_lite.data import load_sequence
from sal_lite.experiments.results import read_results
from sal_lite.lidar.engine import build_stages, get_config, pseudo_label_scan
from sal_lite.prompt.lps import evaluate_queries, evaluate_zero_shot

SCAN = "000012"


def _args(out, *extra):
    p = argparse.ArgumentParser()
    demo_cmd.add_arguments(p)
    return p.parse_args(["--scans", SCAN, "--out", str(out), "--no-progress", *extra])


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory):
    """One demo run on one scan without the SAL checkpoint (lifted baseline only: fast and
    independent of whether the shipped checkpoint is there yet)."""
    out = tmp_path_factory.mktemp("demo")
    old, demo.CKPT = demo.CKPT, out / "absent.pt"
    try:
        assert demo_cmd.run(_args(out)) == 0
    finally:
        demo.CKPT = old
    return out


def test_report_numbers_match_direct_computation(demo_run, samples_dir):
    seq = load_sequence(samples_dir / "kitti/sequences/00")
    frame = seq.frame(SCAN, images=True, labels=True)
    config = get_config("classroom")
    r = pseudo_label_scan(frame, build_stages(config), config)
    src = lambda f: (r.instance, r.tokens)  # noqa: E731
    report = (demo_run / "report.md").read_text()
    zs = read_results(demo_run / "results.json")["zero_shot"]
    for vocab in ("semantic_kitti", "super"):
        for frustum in (True, False):
            ref = 100 * evaluate_zero_shot(seq, src, vocab, frustum, scans=[SCAN]).pq_present
            row = f"lifted/{'frustum' if frustum else 'full'}"
            assert zs.value(row, f"{vocab}/pq") == pytest.approx(ref, abs=1e-9)
            assert f"{ref:4.1f}" in report
    q = evaluate_queries(seq, src, list(demo.QUERIES), scans=[SCAN])
    for name, pr in q.items():
        assert f"| lifted | {name} | {pr.tp} | {pr.fp} | {pr.fn} |" in report


def test_missing_checkpoint_is_reported_and_rest_runs(demo_run):
    report = (demo_run / "report.md").read_text()
    assert "shipped SAL checkpoint" in report and "absent" in report
    assert "| SAL |" not in report
    assert all((demo_run / f).stat().st_size > 1000 for f in ("zero_shot_bars.png", "queries.png"))


@pytest.mark.parametrize("text, msg", [("", "empty prompt"), ("qwxzy blorf", "only words unknown")])
def test_bad_query_message(tmp_path, text, msg):
    with pytest.raises(ValueError, match=msg):
        demo_cmd.run(_args(tmp_path, "--query", text))
    assert not (tmp_path / "report.md").exists()


def test_checkpoint_token_size_mismatch_message(tmp_path):
    from sal_lite.model.network import SALModel
    from sal_lite.model.presets import get_preset
    p = get_preset("classroom")
    ck = tmp_path / "d64.pt"
    torch.save({"model": SALModel(p.model, 64).state_dict(), "preset": p.to_dict(), "token_dim": 64}, ck)
    with pytest.raises(ValueError, match=r"token_dim 64.*D = 128"):
        demo_cmd.run(_args(tmp_path / "out", "--ckpt", str(ck)))


def test_sal_rows_match_direct_computation(tmp_path, samples_dir):
    """With a checkpoint given explicitly (the shipped pseudo-trained one, D = 128), the SAL rows
    of the report equal evaluate_zero_shot on the same checkpoint."""
    from sal_lite.data import samples
    from sal_lite.model.sources import checkpoint_source
    from sal_lite.tokens import get_encoder
    ck = samples.checkpoint("pseudo")
    assert demo_cmd.run(_args(tmp_path / "out", "--ckpt", str(ck))) == 0
    res = read_results(tmp_path / "out" / "results.json")
    seq = load_sequence(samples_dir / "kitti/sequences/00")
    src = checkpoint_source(ck, get_encoder())
    for vocab, frustum in (("semantic_kitti", False), ("super", True)):
        ref = evaluate_zero_shot(seq, src, vocab, frustum, scans=[SCAN])
        row = f"SAL/{'frustum' if frustum else 'full'}"
        assert res["zero_shot"].value(row, f"{vocab}/pq") == pytest.approx(100 * ref.pq_present, abs=1e-9)
        assert res["zero_shot"].value(row, f"{vocab}/miou") == pytest.approx(100 * ref.miou_present, abs=1e-9)
    ne = evaluate_zero_shot(seq, src, "super", False, prompt_engineering=False, scans=[SCAN])
    assert ne.pq_present > 0                                      # a non-trivial number is compared
    assert res["zero_shot_noeng"].value("SAL/full", "super/pq") == pytest.approx(100 * ne.pq_present, abs=1e-9)
    assert (tmp_path / "out" / "predictions" / f"{SCAN}.npz").is_file()


def test_scans_argument(samples_dir):
    seq = load_sequence(samples_dir / "kitti/sequences/00")
    assert demo.resolve_scans(seq, None) == list(demo.VAL_SCANS)
    assert demo.resolve_scans(seq, "2") == ["000012", "000013"]                  # a count: the first val scans
    assert demo.resolve_scans(seq, "000003,000015") == ["000003", "000015"]
    with pytest.raises(ValueError, match="000099"):
        demo.resolve_scans(seq, "000099")                                        # an id, not a count of 99



def test_samples_found_from_outside_the_checkout_after_a_build(tmp_path):
    """What ``pip install .`` installs (setup.py's build step, offline) carries data_samples/ inside the
    package, and an interpreter started in another folder, without $SAL_DATA_SAMPLES, finds them there."""
    import os
    import subprocess
    import sys
    from pathlib import Path
    root = Path(__file__).resolve().parents[1]
    lib, elsewhere = tmp_path / "lib", tmp_path / "elsewhere"
    elsewhere.mkdir()
    subprocess.run([sys.executable, "setup.py", "-q", "build", "--build-base", str(tmp_path / "build"),
                    "build_py", "--build-lib", str(lib)], cwd=root, check=True, capture_output=True)
    env = {k: v for k, v in os.environ.items() if k not in ("SAL_DATA_SAMPLES", "PYTHONPATH")} | {"PYTHONPATH": str(lib)}
    out = subprocess.run([sys.executable, "-c", "from sal_lite.data import samples; import sal_lite; "
                          "print(samples.kitti_sequence()); print(samples.pseudo_dir()); print(sal_lite.__file__)"],
                         cwd=elsewhere, env=env, check=True, capture_output=True, text=True).stdout.split()
    assert out[0] == str(lib / "sal_lite/data_samples/kitti/sequences/00") and out[2].startswith(str(lib))
    assert sorted(p.name for p in Path(out[1]).glob("*.npz")) == sorted(p.name for p in (root / "data_samples/pseudo/kitti/sequences/00/pseudo").glob("*.npz"))
    shipped = root / "data_samples/kitti/sequences/00/velodyne/000012.bin"
    assert (Path(out[0]) / "velodyne/000012.bin").read_bytes() == shipped.read_bytes()

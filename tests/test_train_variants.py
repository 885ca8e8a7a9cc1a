"""Table-1 training variants of the train CLI (paper §3.4, Table 1): naive / filter / FrankenFrustum / mix."""
from __future__ import annotations

import argparse

import numpy as np
import pytest
import torch

from sal_lite.model import train
from sal_lite.model.data import Sample
from sal_lite.model.losses import sample_points


def _args(*extra: str) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    train.add_arguments(p)
    return p.parse_args(["--data", "x", "--out", "y", *extra])


def test_cli_flags_map_to_preset_fields():
    naive = train.preset_for_args(_args("--no-frustum-filter", "--franken", "off")).train
    same = train.preset_for_args(_args("--franken", "same")).train
    default = train.preset_for_args(_args()).train
    assert (naive.frustum_filter, naive.franken_p) == (False, 0.0)
    assert (same.frustum_filter, same.franken_p, same.franken_mix_p) == (True, 1.0, 0.0)
    assert (default.franken_p, default.franken_mix_p) == (1.0, 0.5)          # preset default = mix, every step
    half = train.preset_for_args(_args("--franken", "mix", "--franken-p", "0.5")).train
    assert (half.franken_p, half.franken_mix_p) == (0.5, 0.5)                # the recipe before 2026-12-15
    with pytest.raises(ValueError, match="franken-p"):
        train.preset_for_args(_args("--franken", "off", "--franken-p", "0.5"))


def test_background_sampling_includes_unlabelled_points_only_when_asked():
    inst = torch.tensor([0] * 900 + [1] * 50 + [2] * 50)
    gen = torch.Generator().manual_seed(0)
    with_bg = sample_points(inst, 200, gen, background=True)
    without = sample_points(inst, 200, gen, background=False)
    assert (inst[without] > 0).all()
    n_bg = int((inst[with_bg] == 0).sum())
    assert 60 < n_bg <= 100                     # the uniform half (100) is ~90 % unlabelled


def test_naive_prepare_keeps_unlabelled_points_filter_removes_them():
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(500, 4)).astype(np.float32)
    inst = np.where(np.arange(500) < 100, np.arange(500) // 50 + 1, 0)
    s = Sample(pts, inst, None, "s", True)
    naive = train.preset_for_args(_args("--no-frustum-filter")).train
    filt = train.preset_for_args(_args("--franken", "off")).train
    assert len(train.prepare(s, rng, [s], naive).points) == 500
    out = train.prepare(s, rng, [s], filt)
    assert len(out.points) == 100 and (out.instance > 0).all()


def test_table1_variants_equal_their_cli_commands():
    """table1 / reproduce train in-process; the command line they record must train the same preset."""
    from sal_lite.experiments import partial_labels as table1
    for name in table1.VARIANTS:
        for epochs, streets in ((None, ()), (table1.SCALE_EPOCHS, table1.scale_streets())):
            cmd = table1.cli_command(name, "x.pt", streets=streets, epochs=epochs)
            p = argparse.ArgumentParser()
            train.add_arguments(p)
            args = p.parse_args(cmd[1:])
            assert train.preset_for_args(args) == table1.variant_preset(name, epochs=epochs), name
            assert args.labels == table1.VARIANTS[name][0]
            assert [str(s) for s in args.streets] == [str(s) for s in streets]
    assert table1.variant_preset("mix_notoken").train.loss_weights[3:] == (0.0, 0.0)
    assert table1.variant_preset("naive").train.frustum_filter is False
    # the seed runs of table1 --seeds: their recorded commands train the same preset with that seed
    for name in table1.SEEDED:
        cmd = table1.cli_command(name, table1.seed_checkpoint("runs/table1", name, 2), streets=table1.scale_streets(),
                                 epochs=table1.SCALE_EPOCHS, seed=2)
        p = argparse.ArgumentParser()
        train.add_arguments(p)
        args = p.parse_args(cmd[1:])
        assert train.preset_for_args(args) == table1.variant_preset(name, epochs=table1.SCALE_EPOCHS, seed=2)
        assert args.out == f"runs/table1/seeds/{name}_s2.pt" and table1.run_key(name, 2) == f"{name}@2"
    assert str(table1.seed_checkpoint("d", "mix")) == "d/mix.pt" and table1.run_key("mix") == "mix"
    assert table1._mean_std([20.9, 10.1, 15.9]) == (15.63, 5.4)                 # ddof 1: 5.405


def test_max_targets_keeps_the_largest_segments():
    """Targets beyond max_targets (the smallest) get no query; the loss then differs."""
    from sal_lite.model.losses import scan_loss
    torch.manual_seed(0)
    inst = torch.tensor([1] * 300 + [2] * 200 + [3] * 100)
    V, Q = 600, 4
    out = {"preds": [{"obj": torch.zeros(Q), "masks": torch.randn(Q, V), "tokens": torch.zeros(Q, 0)}],
           "point2voxel": torch.arange(V), "aux_tokens": None}
    w = (2.0, 5.0, 5.0, 0.0, 0.0)
    all3 = scan_loss(out, inst, None, w, 600, torch.Generator().manual_seed(0))[1]
    cap3 = scan_loss(out, inst, None, w, 600, torch.Generator().manual_seed(0), max_targets=3)[1]
    cap2 = scan_loss(out, inst, None, w, 600, torch.Generator().manual_seed(0), max_targets=2)[1]
    assert cap3 == all3 and cap2 != all3
    # with segment 3 dropped, a query whose mask is exactly segments 1 and 2 scores a perfect Dice
    m = torch.full((Q, V), -20.0)
    m[0, :300], m[1, 300:500] = 20.0, 20.0
    out["preds"][0]["masks"] = m
    assert scan_loss(out, inst, None, w, 600, torch.Generator().manual_seed(0), max_targets=2)[1]["dice"] < 1e-3
    assert scan_loss(out, inst, None, w, 600, torch.Generator().manual_seed(0))[1]["dice"] > 0.2


def test_target_and_width_flags():
    from sal_lite.model import train
    p = argparse.ArgumentParser()
    train.add_arguments(p)
    base = ["--data", "d", "--out", "o.pt"]
    assert train.preset_for_args(p.parse_args(base + ["--min-target-points", "20"])).train.min_target_points == 20
    t = train.preset_for_args(p.parse_args(base)).train
    assert (t.min_target_points, t.drop_non_targets) == (10, True)          # the classroom defaults
    m = train.preset_for_args(p.parse_args(base + ["--d-model", "128"])).model
    assert (m.d_model, m.ffn_dim, m.heads) == (128, 256, 4)
    with pytest.raises(ValueError, match="multiple of"):
        train.preset_for_args(p.parse_args(base + ["--d-model", "66"]))


def test_non_targets_leave_the_cloud_when_asked():
    """drop_non_targets: segments the loss would not target (< min_target_points, beyond the
    max_targets largest) are removed with the unlabelled points, their tokens with them."""
    from dataclasses import replace

    from sal_lite.model.augment import unlabel_non_targets
    rng = np.random.default_rng(0)
    sizes = [80, 30, 120, 60, 10]                              # ids 1..5; 2 and 5 are below 50 points
    inst = np.concatenate([np.full(n, i + 1) for i, n in enumerate(sizes)] + [np.zeros(40, int)])
    tok = np.eye(5, dtype=np.float32)                          # token row i marks segment i + 1
    s = Sample(rng.normal(size=(len(inst), 4)).astype(np.float32), inst, tok, "s", False)
    small = unlabel_non_targets(s, min_points=50)
    assert sorted(np.bincount(small.instance)[1:]) == [60, 80, 120] and (small.instance == 0).sum() == 80
    assert (small.tokens.argmax(1) == [0, 2, 3]).all()           # segments 1, 3, 4 keep their tokens, in order
    capped = unlabel_non_targets(s, min_points=50, max_targets=2)
    assert sorted(np.bincount(capped.instance)[1:]) == [80, 120]
    t = train.preset_for_args(_args("--franken", "off", "--min-target-points", "50")).train
    assert t.drop_non_targets                                  # the presets' default
    kept = train.prepare(s, rng, [s], t)
    assert len(kept.points) == 260 and kept.instance.max() == 3
    assert len(train.prepare(s, rng, [s], replace(t, min_target_points=11)).points) == 290   # the 10-point one goes
    keep = train.preset_for_args(_args("--franken", "off", "--min-target-points", "50", "--keep-non-targets")).train
    assert keep == replace(t, drop_non_targets=False)
    assert len(train.prepare(s, rng, [s], keep).points) == 300  # kept: small segments stay (as negatives)


def test_non_target_share_counts_points_in_small_segments_per_class():
    from sal_lite.experiments.partial_labels import non_target_share
    inst = np.array([1] * 60 + [2] * 10 + [3] * 20 + [0] * 5)     # segments of 60, 10 and 20 points
    sem = np.array([15] * 60 + [15] * 10 + [18] * 20 + [15] * 5)  # vegetation 60 + 10 (+ 5 unlabelled), pole 20
    got = non_target_share([inst, inst], [sem, sem], min_points=50)
    assert got == {15: (140, 20 / 140), 18: (40, 1.0)}
    assert non_target_share([inst], [sem], min_points=5) == {15: (70, 0.0), 18: (20, 0.0)}


def test_gt_frustum_labels_are_the_gt_inside_the_camera_only(samples_dir):
    from sal_lite.data import frustum_mask, load_sequence
    from sal_lite.model.data import load_samples
    seq_dir = samples_dir / "kitti/sequences/00"
    gt, part = load_samples(seq_dir, "gt", limit=1)[0], load_samples(seq_dir, "gt-frustum", limit=1)[0]
    fm = frustum_mask(load_sequence(seq_dir).frame(gt.scan_id, images=False))
    assert part.partial and not gt.partial and part.tokens is None
    assert (part.instance[~fm] == 0).all() and ((part.instance > 0) == ((gt.instance > 0) & fm)).all()
    # same partition inside the frustum: a one-to-one map between the two id sets
    pairs = {(a, b) for a, b in zip(gt.instance[fm & (gt.instance > 0)], part.instance[fm & (gt.instance > 0)])}
    assert len(pairs) == len({a for a, _ in pairs}) == len({b for _, b in pairs}) == int(part.instance.max())


def test_queries_flag_overrides_the_model_preset():
    assert train.preset_for_args(_args("--queries", "100")).model.num_queries == 100
    assert train.preset_for_args(_args()).model.num_queries == 300


def test_model_and_loss_overrides_reach_the_preset():
    p = train.preset_for_args(_args("--loss-points", "16384", "--pos-freqs", "0"))
    assert p.train.loss_points == 16384 and p.model.pos_freqs == 0
    q = train.preset_for_args(_args())
    assert q.train.loss_points == 16384 and q.model.pos_freqs == 10         # the classroom defaults


def test_stuff_widths_measure_how_far_a_stuff_segment_reaches_around_the_sensor():
    from types import SimpleNamespace

    from sal_lite.data.labels import STUFF_IDS, THING_IDS
    from sal_lite.experiments.partial_labels import stuff_widths
    az = np.radians(np.concatenate([np.linspace(0, 270, 400), np.linspace(300, 330, 300)]))
    pts = np.stack([10 * np.cos(az), 10 * np.sin(az), np.zeros_like(az), np.zeros_like(az)], 1).astype(np.float32)
    road, car = STUFF_IDS[0], THING_IDS[0]
    sem = np.array([road] * 400 + [car] * 300)
    frame = SimpleNamespace(points=pts, labels=(sem, np.zeros_like(sem)), scan_id="x")
    pred = np.array([1] * 400 + [2] * 300)                         # segment 1: the road, 270 deg; 2: a car
    assert stuff_widths([pred], [frame]) == pytest.approx([270.0], abs=0.5)
    assert len(stuff_widths([pred], [frame], min_points=500)) == 0
    half = np.array([1] * 200 + [3] * 200 + [2] * 300)             # the road cut into two wedges
    assert sorted(stuff_widths([half], [frame])) == pytest.approx([135.0, 135.0], abs=1.0)


def test_thing_spans_find_a_segment_that_merges_cars_around_the_sensor():
    from types import SimpleNamespace

    from sal_lite.data.labels import STUFF_IDS, THING_IDS
    from sal_lite.experiments.partial_labels import thing_spans
    az = np.radians(np.concatenate([np.linspace(0, 5, 100), np.linspace(180, 185, 100), np.linspace(90, 300, 400)]))
    pts = np.stack([10 * np.cos(az), 10 * np.sin(az), np.zeros_like(az), np.zeros_like(az)], 1).astype(np.float32)
    car, road = THING_IDS[0], STUFF_IDS[0]
    sem = np.array([car] * 200 + [road] * 400)
    inst = np.array([1] * 100 + [2] * 100 + [0] * 400)               # two cars, 180 deg apart
    frame = SimpleNamespace(points=pts, labels=(sem, inst), scan_id="x")
    apart = np.array([1] * 100 + [2] * 100 + [3] * 400)
    merged = np.array([1] * 200 + [3] * 400)
    a, m = thing_spans([apart], [frame]), thing_spans([merged], [frame])
    assert a["segments"] == 2 and a["median_width_deg"] == pytest.approx(5.0, abs=0.1) and a["merged"] == 0.0
    assert m["segments"] == 1 and m["median_width_deg"] == pytest.approx(185.0, abs=0.5) and m["merged"] == 1.0
    assert m["instances_per_segment"] == 2.0 and m["wider_than_30_deg"] == 1.0
    assert thing_spans([merged], [frame], min_points=300)["segments"] == 0   # the road is stuff, the cars too small


def test_stuff_purity_tells_a_clean_road_from_one_that_takes_in_the_sidewalk():
    from types import SimpleNamespace

    from sal_lite.data.labels import STUFF_IDS
    from sal_lite.experiments.partial_labels import stuff_purity
    road, sidewalk = STUFF_IDS[0], STUFF_IDS[2]
    sem = np.array([road] * 600 + [sidewalk] * 400)
    pts = np.zeros((1000, 4), np.float32)
    frame = SimpleNamespace(points=pts, labels=(sem, np.zeros_like(sem)), scan_id="x")
    clean = stuff_purity([np.array([1] * 600 + [2] * 400)], [frame])
    assert clean == {"segments_per_scan": 2.0, "purity": 1.0, "mixed": 0.0}
    wedges = np.array([1] * 300 + [2] * 300 + [2] * 100 + [3] * 300)   # the second piece: 300 road + 100 sidewalk
    w = stuff_purity([wedges], [frame])
    assert w["segments_per_scan"] == 3.0 and w["mixed"] == pytest.approx(1 / 3, abs=1e-3)
    assert w["purity"] == pytest.approx((1 + 0.75 + 1) / 3, abs=1e-3)
    assert stuff_purity([wedges], [frame], min_points=500)["segments_per_scan"] == 0.0


def test_sector_pq_finds_where_around_the_sensor_a_prediction_fails():
    from types import SimpleNamespace

    from sal_lite.data.labels import STUFF_IDS
    from sal_lite.experiments.partial_labels import sector_pq
    road, sidewalk = STUFF_IDS[0], STUFF_IDS[2]
    az = np.radians(np.arange(0, 360, 0.25))                                   # 1440 points, 360 per sector
    pts = np.stack([10 * np.cos(az), 10 * np.sin(az), np.zeros_like(az), np.zeros_like(az)], 1).astype(np.float32)
    deg = np.degrees(az)
    sem = np.where((deg % 90) < 45, road, sidewalk)                            # road and sidewalk in every sector
    frame = SimpleNamespace(points=pts, labels=(sem, np.zeros_like(sem)), scan_id="x")
    exact = np.where(sem == road, 1, 2)
    assert sector_pq([exact], [frame]) == {"front": 100.0, "left": 100.0, "back": 100.0, "right": 100.0}
    right = (deg >= 225) & (deg < 315)
    wedge = np.where(right, 3, exact)                                          # one wedge takes both classes on the right
    got = sector_pq([wedge], [frame])
    assert got["front"] == got["left"] == got["back"] == 100.0
    # on the right the wedge goes to one class (IoU 0.5 with it: no match) and the other class is missed
    assert got["right"] == 0.0


def test_thing_and_stuff_means_of_per_class_pq():
    """evaluate_on_street's ``full_things`` / ``full_stuff``: the evaluator's means over the present thing
    classes (SemanticKITTI learning ids 1-8) and stuff classes. A car and a road found exactly, a pole missed."""
    from types import SimpleNamespace

    from sal_lite.experiments.partial_labels import _agnostic, _full_split
    n = 60                                                        # segments count from 50 points
    sem = np.repeat(np.array([10, 40, 80], np.uint32), n)         # car, road, pole (original SemanticKITTI ids)
    inst = np.repeat(np.array([1, 0, 0], np.uint32), n)
    frame = SimpleNamespace(labels=sem | (inst << 16), scan_id="x")
    pred = np.repeat(np.array([1, 2, 0]), n)                      # the pole is not segmented
    m = _full_split(_agnostic([pred], [frame]))
    assert m["class_full"] == {"car": 100.0, "road": 100.0, "pole": 0.0}
    assert (m["full_things"], m["full_stuff"], m["full_present"]) == (100.0, 50.0, 66.67)


def test_stuff_by_range_counts_where_the_stuff_points_go_near_and_far_inside_and_outside_the_frustum():
    from types import SimpleNamespace

    from sal_lite.data.labels import STUFF_IDS
    from sal_lite.experiments.partial_labels import stuff_by_range
    road, sidewalk = STUFF_IDS[0], STUFF_IDS[2]
    r = np.array([2.0] * 100 + [8.0] * 100 + [8.0] * 100 + [30.0] * 50)      # metres from the sensor, along +x
    pts = np.stack([r, np.zeros_like(r), np.zeros_like(r), np.zeros_like(r)], 1).astype(np.float32)
    sem = np.array([road] * 100 + [road] * 100 + [sidewalk] * 100 + [road] * 50)
    frame = SimpleNamespace(points=pts, labels=(sem, np.zeros_like(sem)), scan_id="x")
    fr = np.array([False] * 100 + [True] * 250)                                # the near ring is outside the camera
    # near ring unsegmented; at 8 m the road's segment also takes 40 sidewalk points, 60 sidewalk points alone
    pred = np.array([0] * 100 + [1] * 100 + [1] * 40 + [2] * 60 + [1] * 50)
    got = stuff_by_range([pred], [frame], masks=[fr], bins=(0, 5, 10, 40))
    assert [row["points"] for row in got["outside"]] == [100, 0, 0]
    assert got["outside"][0] == {"range": "0-5 m", "points": 100, "unsegmented": 1.0, "own": 0.0, "other": 0.0}
    assert np.isnan(got["outside"][1]["own"])                                  # no points there: no share
    assert got["frustum"][1] == {"range": "5-10 m", "points": 200, "unsegmented": 0.0, "own": 0.8, "other": 0.2}
    assert got["frustum"][2] == {"range": "10-40 m", "points": 50, "unsegmented": 0.0, "own": 1.0, "other": 0.0}


def test_street_frames_name_the_scans_of_pooled_streets_and_find_their_label_files(tmp_path, monkeypatch):
    """evaluate_on_street's frames: one street keeps its scan ids, pooled streets name them <seed>_<scan>,
    and each frame's pseudo-label file is its own street's. Two fake streets point at the sample sequence."""
    from sal_lite.data import samples
    from sal_lite.experiments import partial_labels as t
    from sal_lite.experiments import streets as st

    def fake_street(seed, root, *a, **k):
        d = tmp_path / f"street{seed}"
        if not d.exists():
            st.sequence_of(d).parent.mkdir(parents=True)
            st.sequence_of(d).symlink_to(samples.kitti_sequence().resolve())
            st.pseudo_dir_of(d).parent.mkdir(parents=True)
            st.pseudo_dir_of(d).symlink_to(samples.pseudo_dir().resolve())
        return d
    monkeypatch.setattr(st, "street", fake_street)
    one = t.street_frames(5, tmp_path)
    n = len(one)
    assert n == len(samples.TRAIN_SCANS) + len(samples.VAL_SCANS) and one[0].scan_id == "000000"
    frames, files = t.street_frames([5, 6], tmp_path, with_label_files=True)
    assert len(frames) == len(files) == 2 * n
    assert [f.scan_id for f in frames[n - 1:n + 1]] == [f"5_{one[-1].scan_id}", "6_000000"]
    assert files[n] == st.pseudo_dir_of(tmp_path / "street6") / "000000.npz" and files[n].is_file()
    assert frames[n].labels is not None and np.array_equal(frames[n].points, one[0].points)


@pytest.mark.parametrize("flags", [("--franken-p", "1.5"), ("--queries", "0"),
                                   ("--loss-weights", "1", "1", "nan", "1", "1"), ("--lr", "-1"),
                                   ("--seed", "-1"), ("--threads", "-2"), ("--d-model", "0")])
def test_numeric_flags_checked_at_parse_time(flags, capsys):
    """A value out of range or not finite is an argparse error naming the flag, before anything runs."""
    with pytest.raises(SystemExit):
        _args(*flags)
    assert f"argument {flags[0]}: expected" in capsys.readouterr().err


@pytest.mark.parametrize("flags, words", [
    (("--resume", "--overwrite"), "not allowed with argument"),
    (("--force",), "--force only applies with --resume"),
    (("--labels", "gt", "--labels-root", "x"), "--labels-root"),
    (("--loss-weights", "0", "0", "0", "0", "0"), "at least one weight"),
    (("--labels", "gt", "--no-frustum-filter"), "--no-frustum-filter: acts on partially labelled scans only"),
])
def test_unused_or_contradictory_flags_are_refused(flags, words, capsys):
    try:
        train.preset_for_args(_args(*flags))
    except ValueError as e:
        assert words in str(e)
    except SystemExit:
        assert words in capsys.readouterr().err
    else:
        raise AssertionError(f"{flags} accepted")


@pytest.mark.parametrize("flag", ["--ema", "--token-temperature", "--ignore-non-targets", "--small-as-one",
                                  "--franken-inward", "--franken-slide", "--seq-labels", "--seq-radius", "--seq-p",
                                  "--seq-best-view", "--seq-min-fragment"])
def test_options_removed_after_pre_cleanup_are_no_train_flags(flag, capsys):
    """Off in both presets, measured and not adopted (docs/research_log.md, git tag pre-cleanup)."""
    with pytest.raises(SystemExit):
        _args(flag, "1")
    assert f"unrecognized arguments: {flag}" in capsys.readouterr().err


def test_only_the_refit_variants_are_refitted_and_their_command_says_so(monkeypatch, tmp_path):
    """table1 refits the REFIT variants (ours) after training, and records the refit-tokens line that
    does the same (its defaults are refit_token_head's); Table 2 rows (train_variant without refit) are not."""
    import inspect
    from sal_lite.experiments import partial_labels as table1
    from sal_lite.model import token_refit
    seen = []
    monkeypatch.setattr(table1, "run_jobs", lambda todo, jobs: seen.extend(todo) or {})
    table1.train_variants(["mix", "gt", "filter"], "seq", "pseudo", tmp_path, extra_seeds=(1,))
    assert {(j["name"], j["seed"]): j["refit"] for j in seen} == {
        ("mix", 0): True, ("gt", 0): False, ("filter", 0): False, ("mix", 1): True, ("gt", 1): False}
    assert inspect.signature(table1.train_variant).parameters["refit"].default is False
    line = table1.table1_command("mix", "runs/table1/mix.pt", table1.scale_streets(), table1.SCALE_EPOCHS)
    train_part, refit_part = line.split("; ")
    assert train_part == "python -m sal_lite " + " ".join(
        table1.cli_command("mix", "runs/table1/mix.pt", streets=table1.scale_streets(), epochs=table1.SCALE_EPOCHS))
    p = argparse.ArgumentParser()
    token_refit.add_arguments(p)
    args = p.parse_args(refit_part.split()[4:])
    defaults = inspect.signature(token_refit.refit_token_head).parameters
    assert args.ckpt == args.out == "runs/table1/mix.pt" and args.overwrite
    keys = ("rotations", "steps", "seed", "namer", "namer_steps", "sharpen")
    assert tuple(getattr(args, k) for k in keys) == tuple(defaults[k].default for k in keys)
    assert [str(s) for s in args.streets] == [str(s) for s in table1.scale_streets()]
    assert "; " not in table1.table1_command("gt", "runs/table1/gt.pt")

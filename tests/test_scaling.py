"""Paper Table 2 on the classroom recipe (sal_lite.experiments.scaling): the rows' definitions."""
import argparse
import math

from sal_lite.data.labels import CLASS_NAMES, STUFF_IDS, THING_IDS
from sal_lite.experiments import partial_labels as table1
from sal_lite.experiments import scaling
from sal_lite.experiments.streets import SCANS_PER_STREET, TRAIN_STREETS, VAL_STREETS
from sal_lite.model import train


def _steps(name: str) -> int:
    _, _, streets, epochs = scaling.ROWS[name]
    scans = table1.TRAIN_IDS + SCANS_PER_STREET * len(streets)
    return math.ceil(scans / table1.variant_preset("mix").train.batch_size) * epochs


def test_rows_equal_their_train_commands():
    """Each row's recorded command line trains the preset the row trains in-process (queries included)."""
    for name, (variant, queries, streets, epochs) in scaling.ROWS.items():
        cmd = scaling.command(name, f"runs/table2/{name}.pt").split()[3:]
        p = argparse.ArgumentParser()
        train.add_arguments(p)
        args = p.parse_args(cmd[1:])
        preset = train.preset_for_args(args)
        assert preset == table1.variant_preset(variant, epochs=epochs, queries=scaling.row_queries(name),
                                               extra=scaling.ROW_EXTRA.get(name)), name
        assert preset.model.num_queries == queries and args.labels == table1.VARIANTS[variant][0]
        assert len(args.streets) == len(streets)
    # the 300-query rows are Table 1's shipped rows, trained by Table 1's own command
    for name in ("gt", "mix"):
        assert scaling.row_queries(name) is None
        assert scaling.checkpoint("runs/table2", name).name == f"{table1.SHIPPED[name]}.pt"
        assert scaling.command(name).endswith(f"--out runs/table1/{name}.pt")
        assert scaling.command(name, "x.pt") == "python -m sal_lite " + " ".join(
            table1.cli_command(name, "x.pt", streets=table1.scale_streets(), epochs=table1.SCALE_EPOCHS))


def test_bigtrain_doubles_the_data_at_the_same_steps():
    assert len(scaling.ROWS["bigtrain"][2]) == 2 * len(TRAIN_STREETS)
    assert set(TRAIN_STREETS) < set(scaling.BIG_STREETS) and not set(scaling.BIG_STREETS) & set(VAL_STREETS)
    assert _steps("mix") == 1020 and abs(_steps("bigtrain") - _steps("mix")) / _steps("mix") < 0.05


def test_long_rows_train_twice_the_steps_with_the_lr_drop_at_three_quarters():
    for name in ("gt_long", "mix_long"):
        variant, queries, streets, epochs = scaling.ROWS[name]
        assert (queries, streets, _steps(name)) == (300, TRAIN_STREETS, 2 * _steps(variant)) and _steps(name) == 2040
        t = table1.variant_preset(variant, epochs=epochs).train
        assert (t.epochs, t.lr_drop) == (20, 15) and scaling.row_queries(name) is None
        assert table1.variant_preset(variant, epochs=table1.SCALE_EPOCHS).train.lr_drop == 7   # the shipped: 7 of 10


def test_row_overrides_change_only_the_supervision_of_their_variant():
    """Each row's ROW_EXTRA is a change of supervision only (``variant_preset`` applies exactly it); the
    sparse rows are the recipe shipped until 2026-12-21, ``mix_pts`` / ``mix_small`` each one half of
    today's denser supervision over it, and an override the train CLI cannot set is refused."""
    import pytest
    from dataclasses import replace
    for name, extra in scaling.ROW_EXTRA.items():
        variant, queries, streets, epochs = scaling.ROWS[name]
        base = table1.variant_preset(variant, epochs=epochs)
        assert table1.variant_preset(variant, epochs=epochs, extra=extra) == replace(base, train=replace(base.train, **extra))

    def sup(name):
        variant, _, _, epochs = scaling.ROWS[name]
        t = table1.variant_preset(variant, epochs=epochs, extra=scaling.ROW_EXTRA.get(name)).train
        return t.loss_points, t.min_target_points, t.max_targets
    assert sup("mix") == (16384, 10, 0) and sup("gt") == (16384, 10, 0)                # the shipped: dense
    assert sup("mix_sparse") == sup("mix_q100") == sup("bigtrain") == sup("mix_long") == (4096, 50, 100)
    assert (table1.PAPER_FF_TARGETS, table1.FF_TARGETS) == (100, 0)        # paper Table 1 "300 / 100"; ours uncapped
    assert sup("gt_sparse") == sup("gt_q100") == sup("gt_long") == (4096, 50, 0)
    assert sup("mix_pts") == (16384, 50, 100) and sup("mix_small") == (4096, 10, 0)
    for name in ("mix_sparse", "gt_sparse", "mix_pts", "mix_small", "mix", "gt"):
        assert (scaling.ROWS[name][1:3], _steps(name)) == ((300, TRAIN_STREETS), 1020)
    with pytest.raises(ValueError, match="no train flag"):
        table1.cli_command("mix", "x.pt", extra={"lr": 1e-3})


def test_shipped_table2_holds_every_row_and_agrees_with_table1():
    """The shipped Table 2 file: every row, its recorded settings, and the 300-query rows equal to Table 1's
    (the same shipped checkpoints, evaluated on the same 12 validation scans)."""
    from sal_lite.data import samples
    t2 = table1.load_result(samples.asset(samples.TABLE2_FILE))["scaling"]
    t1 = table1.load_result()["partial_labels"]
    assert t2.variants == list(scaling.ROWS)
    for name, (_, queries, streets, _) in scaling.ROWS.items():
        info = t2.row(name).info
        assert info["queries"] == queries and info["train_streets"] == len(streets)
        assert info["command"] == scaling.command(name) and "/work/" not in info["command"]   # repo-relative paths
    for name in ("gt", "mix"):
        for m in ("full/pq_present", "frustum/pq_present", "full/pq_all"):
            assert t2.value(name, m) == t1.value(name, m), (name, m)
    assert t2.row("bigtrain").info["steps"] == 990 and t2.row("mix").info["steps"] == 1020
    assert t2.row("gt_long").info["steps"] == t2.row("mix_long").info["steps"] == 2040
    for name in scaling.ROWS:                 # things / stuff: means of the per-class values over the classes present
        cls = t2.row(name).nested("class_full")
        for key, ids in (("pq_things", THING_IDS), ("pq_stuff", STUFF_IDS)):
            vals = [v for n, v in cls.items() if CLASS_NAMES.index(n) + 1 in ids]
            assert abs(t2.value(name, f"full/{key}") - sum(vals) / len(vals)) < 0.01, (name, key)


def test_fresh_streets_scores_every_row_and_the_labels(tmp_path, monkeypatch):
    """``table2 --fresh``: on a "street" (here the sample sequence and its shipped pseudo-labels) every
    trained row is scored full-cloud and in the frustum, the labels in the frustum, and the file holds
    what Table 1's evaluator gives for the same predictions."""
    import json

    from sal_lite.data import frustum_mask, load_sequence
    from sal_lite.data import samples
    d = tmp_path / "street7"
    (d / "data" / "sequences").mkdir(parents=True)
    (d / "pseudo" / "sequences" / "00").mkdir(parents=True)
    (d / "data" / "sequences" / "00").symlink_to(samples.kitti_sequence().resolve())
    (d / "pseudo" / "sequences" / "00" / "pseudo").symlink_to((samples.pseudo_root() / "sequences" / "00" / "pseudo").resolve())
    monkeypatch.setattr(scaling, "street", lambda seed, root: d)
    res = scaling.fresh_streets([7], tmp_path / "runs", tmp_path, names=("mix", "gt"))["scaling_fresh"]
    assert res.variants == ["pseudo_labels", "mix", "gt"]
    seq = load_sequence(samples.kitti_sequence())
    frames = [seq.frame(s, images=False, labels=True) for s in seq.scan_ids]
    preds = table1.predict_frames(scaling.checkpoint(tmp_path / "runs", "mix"), frames)
    assert res.value("mix", "7/frustum") == table1.pq_dict(preds, frames, [frustum_mask(f) for f in frames])["pq_present"]
    assert res.value("mix", "7/full") == table1.pq_dict(preds, frames)["pq_present"]
    assert res.value("gt", "7/full") > res.value("mix", "7/full") > 0 and 0 < res.value("pseudo_labels", "7/frustum") <= 100
    saved = json.loads((tmp_path / "runs" / "table2_fresh.json").read_text())
    assert saved["meta"]["streets"] == [7]


def test_table2_orderings_compare_rows_trained_with_one_supervision():
    """The paper's Table 2 orderings (queries, data) compare rows of the same recipe: the query and data rows
    were trained with the sparse recipe, so their 300-query side is ``*_sparse``, not today's shipped rows."""
    from sal_lite.experiments.paper import ORDERINGS

    def rows(ref):
        return [ref.row] + (rows(ref.minus) if ref.minus is not None else [])
    for o in (o for o in ORDERINGS if o.group.startswith("scaling")):
        names = rows(o.a) + rows(o.b)
        sup = set()
        for name in names:
            variant, _, _, epochs = scaling.ROWS[name]
            t = table1.variant_preset(variant, epochs=epochs, extra=scaling.ROW_EXTRA.get(name)).train
            sup.add((t.loss_points, t.min_target_points))
        assert sup == {(4096, 50)}, (o.name, names)

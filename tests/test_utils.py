"""Shared helpers (``sal_lite.utils``): safe checkpoint loading, output-folder checks, argparse types."""
from __future__ import annotations

import argparse
import os
from pathlib import Path

import pytest
import torch

from sal_lite import utils
from sal_lite.utils import ensure_writable_dir, load_checkpoint, make_dirs, positive_int, read_text

ASSETS = Path(__file__).resolve().parents[1] / "sal_lite" / "assets"


@pytest.mark.parametrize("name", ["liteclip.pt", "sal_classroom_gt.pt", "sal_classroom_pseudo.pt"])
def test_shipped_checkpoints_load_weights_only(name):
    ck = load_checkpoint(ASSETS / name, "checkpoint")
    assert isinstance(ck, dict) and all(isinstance(k, str) for k in ck)


def test_training_state_loads_weights_only(tmp_path):
    """A resume checkpoint holds optimiser and lr-scheduler state (a Counter of milestones)."""
    m = torch.nn.Linear(2, 2)
    opt = torch.optim.AdamW(m.parameters())
    sched = torch.optim.lr_scheduler.MultiStepLR(opt, [3], 0.1)
    torch.save({"model": m.state_dict(), "optimizer": opt.state_dict(), "scheduler": sched.state_dict()},
               tmp_path / "s.pt")
    assert load_checkpoint(tmp_path / "s.pt", "state")["scheduler"]["milestones"] == {3: 1}


def test_a_checkpoint_that_is_not_a_dict_is_refused(tmp_path):
    torch.save([torch.zeros(2)], tmp_path / "l.pt")
    with pytest.raises(ValueError, match=r"l\.pt: expected a thing \(a dict\), got a list"):
        load_checkpoint(tmp_path / "l.pt", "thing")


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_read_only_out_is_refused(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        with pytest.raises(PermissionError, match=r"--out .*ro/sub: expected a writable folder"):
            ensure_writable_dir(ro / "sub")
    finally:
        ro.chmod(0o700)


def test_out_folder_is_created_and_probe_removed(tmp_path):
    out = ensure_writable_dir(tmp_path / "a" / "b")
    assert out.is_dir() and list(out.iterdir()) == []


@pytest.mark.parametrize("text, ok", [("1", 1), ("12", 12), ("0", None), ("-1", None), ("x", None)])
def test_positive_int(text, ok):
    if ok is None:
        with pytest.raises(argparse.ArgumentTypeError, match="positive integer"):
            positive_int(text)
    else:
        assert positive_int(text) == ok


@pytest.mark.parametrize("kind, text, ok", [
    ("nonneg_int", "0", 0), ("nonneg_int", "-3", None), ("nonneg_int", "2.5", None),
    ("seed_int", "4294967295", 4294967295), ("seed_int", "4294967296", None), ("seed_int", "-1", None),
    ("positive_float", "1e-9", 1e-9), ("positive_float", "0", None), ("positive_float", "inf", None),
    ("nonneg_float", "0", 0.0), ("nonneg_float", "nan", None), ("probability", "1", 1.0),
    ("probability", "1.01", None), ("probability", "nan", None), ("fraction_below_1", "0.999", 0.999),
    ("fraction_below_1", "1", None), ("point_columns_int", "4", 4), ("point_columns_int", "3", None),
    ("positive_int", str(10 ** 30), 10 ** 30)])
def test_number_types_check_range_and_finiteness(kind, text, ok):
    parse = getattr(utils, kind)
    if ok is None:
        with pytest.raises(argparse.ArgumentTypeError, match=rf"expected .*, got '{text}'"):
            parse(text)
    else:
        assert parse(text) == ok


def test_float_in_and_int_at_least_name_their_range():
    with pytest.raises(argparse.ArgumentTypeError, match=r"expected a number in \(0, 1\], got '0'"):
        utils.float_in(0, 1, lo_open=True)("0")
    assert utils.float_in(0.01, 4)("4") == 4.0
    with pytest.raises(argparse.ArgumentTypeError, match=r"an integer >= 8 \(why\), got '7'"):
        utils.int_at_least(8, "why")("7")


def test_read_text_names_a_binary_file(tmp_path):
    (tmp_path / "calib.txt").write_bytes(b"\xff\x00")
    with pytest.raises(ValueError, match=r"calib\.txt: expected text, got a binary file \(byte 0xff at offset 0"):
        read_text(tmp_path / "calib.txt", "text")


def test_make_dirs_names_the_file_in_the_way(tmp_path):
    (tmp_path / "a").write_text("x")
    for target in (tmp_path / "a", tmp_path / "a" / "b" / "c"):
        with pytest.raises(NotADirectoryError, match=rf"cannot create this folder, {tmp_path / 'a'} is a file"):
            make_dirs(target)
    assert make_dirs(tmp_path / "b" / "c").is_dir()

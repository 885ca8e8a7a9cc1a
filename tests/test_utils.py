"""Shared helpers (``sal_lite.utils``): safe checkpoint loading, output-folder checks, argparse types."""
from __future__ import annotations

import argparse
import os
from pathlib import Path

import pytest
import torch

from sal_lite.utils import ensure_writable_dir, load_checkpoint, positive_int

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

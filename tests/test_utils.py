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


def test_claim_out_dir_accepts_new_empty_and_own_folders_only(tmp_path):
    import json

    from sal_lite.utils import OUT_MARKER, claim_out_dir
    new = claim_out_dir(tmp_path / "new" / "deeper", "predict")                  # created, marker written
    assert json.loads((new / OUT_MARKER).read_text()) == {"command": "predict", "settings": None}
    (new / "sequences" / "00").mkdir(parents=True)                               # empty folders: still empty
    assert claim_out_dir(new, "synth") == new                                    # only the marker there
    (new / "sequences" / "00" / "a.bin").write_bytes(b"x")
    assert claim_out_dir(new, "synth") == new                                    # synth's own now
    with pytest.raises(FileExistsError, match=r"new/deeper: expected an empty or new folder, found 1 file written "
                                              r"by 'synth' \(sequences/00/a\.bin\); --overwrite writes"):
        claim_out_dir(new, "predict", own=("sequences/*",))                     # another command's marker wins
    assert claim_out_dir(new, "predict", overwrite=True) == new
    old = tmp_path / "old"                                                       # no marker: own patterns decide
    (old / "pseudo").mkdir(parents=True)
    (old / "pseudo" / "1.npz").write_bytes(b"x")
    assert claim_out_dir(old, "demo", own=("pseudo/*.npz",)) == old
    (old / "notes.txt").write_text("mine")
    (old / OUT_MARKER).unlink()
    with pytest.raises(FileExistsError, match=r"found 2 files \(notes\.txt, pseudo/1\.npz\)"):
        claim_out_dir(old, "demo", own=("pseudo/*.npz",))


def test_claim_out_dir_settings_and_many_files(tmp_path):
    from sal_lite.utils import claim_out_dir
    claim_out_dir(tmp_path / "s", "synth", settings={"seed": 0, "scans": 4})
    (tmp_path / "s" / "f").write_text("x")
    assert claim_out_dir(tmp_path / "s", "synth", settings={"seed": 0, "scans": 4})
    with pytest.raises(FileExistsError, match=r"written by 'synth' with other settings \(scans: 4 -> 2; seed: 0 -> 1\)"):
        claim_out_dir(tmp_path / "s", "synth", settings={"seed": 1, "scans": 2})
    many = tmp_path / "many"
    many.mkdir()
    for i in range(1001):
        (many / f"{i:04d}.txt").write_text("")
    with pytest.raises(FileExistsError, match=r"found 1000\+ files \(0000\.txt, 0001\.txt, 0002\.txt, …\)"):
        claim_out_dir(many, "tour")


@pytest.mark.parametrize("text, single, ok", [
    ("CAM_FRONT", True, True), ("image_2", False, True), ("cams/front", False, True), ("cams/front", True, False),
    ("../x", False, False), ("a/../../b", False, False), ("/etc", False, False), ("C:x", False, False),
    ("", False, False), (".", False, False), ("a\\b", True, False)])
def test_relative_name(text, single, ok):
    from sal_lite.utils import relative_name
    if ok:
        assert relative_name(text, "where", single) == text
    else:
        with pytest.raises(ValueError, match=r"^where: .* is not a"):
            relative_name(text, "where", single)


def test_inside_follows_symlinks(tmp_path):
    from sal_lite.utils import inside
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "link").symlink_to(tmp_path)
    assert inside(tmp_path / "out" / "a" / "b", tmp_path / "out", "--out")
    with pytest.raises(ValueError, match=r"--out: .*link/x would be written outside"):
        inside(tmp_path / "out" / "link" / "x", tmp_path / "out", "--out")


@pytest.mark.parametrize("rel, pattern, ok", [
    ("a.png", "*.png", True), ("image_2/a.png", "*.png", False), ("sequences/00/pseudo/1.npz", "sequences/*/pseudo/*.npz", True),
    ("sequences/00/velodyne/1.bin", "sequences/*/pseudo/*.npz", False), ("data/sequences/00/x.bin", "data/**", True),
    ("database/x", "data/**", False)])
def test_own_file_patterns(rel, pattern, ok):
    from sal_lite.utils import _matches
    assert _matches(rel, pattern) is ok


def test_output_lock_refuses_a_live_holder_and_takes_over_a_dead_or_broken_one(tmp_path, capsys):
    import json
    import socket
    import subprocess
    import sys

    from sal_lite.errors import UserError
    from sal_lite.utils import OutputLock
    with OutputLock(tmp_path) as lock:
        assert json.loads(lock.path.read_text())["pid"] == os.getpid()
        with pytest.raises(UserError, match=rf"another run is writing into it \(pid {os.getpid()} on "):
            OutputLock(tmp_path).__enter__()
    assert not lock.path.exists()
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    lock.path.write_text(json.dumps({"pid": dead.pid, "host": socket.gethostname(), "command": "x"}))
    with OutputLock(tmp_path):
        pass
    lock.path.write_text("{half")
    with OutputLock(tmp_path):
        pass
    err = capsys.readouterr().err
    assert f"(pid {dead.pid} is gone)" in err and "(unreadable)" in err
    assert list(tmp_path.iterdir()) == []

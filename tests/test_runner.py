"""Pseudo-label file format and the dataset runner: resume, shards, kill-and-resume."""
from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from test_engine import fake_stages, make_frame  # noqa: E402

from sal_lite.data.kitti import write_frame, write_rig  # noqa: E402
from sal_lite.lidar.engine import get_config, pseudo_label_scan  # noqa: E402
from sal_lite.lidar.pseudo_io import pseudo_path, read_pseudo, write_pseudo  # noqa: E402
from sal_lite.lidar.runner import find_tasks, parse_shard, read_timings, run_dataset  # noqa: E402

CFG = get_config("classroom")


def make_dataset(root: Path, n_scans: int = 4) -> Path:
    seq = root / "sequences" / "00"
    for i in range(n_scans):
        frame, _ = make_frame(seed=i)
        frame.scan_id = f"{i:06d}"
        write_frame(seq, frame)
    write_rig(seq, frame.cameras)
    return root


def test_pseudo_io_round_trip_and_validation(tmp_path):
    inst = np.array([0, 2, 1, 1, 0, 2], np.int32)
    tok = np.arange(6, dtype=np.float32).reshape(2, 3)
    p = write_pseudo(tmp_path / "a.npz", inst, tok, {"seed": 0})
    i2, t2, s2 = read_pseudo(p, 6)
    assert i2.tolist() == inst.tolist() and t2.tolist() == tok.tolist() and s2 == {"seed": 0}
    with pytest.raises(ValueError, match=r"a\.npz.*6 entries, expected 7"):
        read_pseudo(p, 7)
    with pytest.raises(ValueError, match=r"b\.npz.*not contiguous"):
        write_pseudo(tmp_path / "b.npz", np.array([0, 1, 3]), np.zeros((2, 3)), {})
    with pytest.raises(ValueError, match=r"c\.npz.*3 rows, expected K = 2"):
        write_pseudo(tmp_path / "c.npz", inst, np.zeros((3, 3)), {})
    (tmp_path / "d.npz").write_bytes(p.read_bytes()[:100])          # truncated file
    with pytest.raises(ValueError, match=r"d\.npz.*truncated or corrupt"):
        read_pseudo(tmp_path / "d.npz")


def test_runner_matches_engine_and_resumes(tmp_path):
    data = make_dataset(tmp_path / "data", 3)
    out = tmp_path / "out"
    s = run_dataset(data, out, CFG, progress=False, stages_factory=fake_stages)
    assert (s["processed"], s["skipped"]) == (3, 0)
    frame, _ = make_frame(seed=1)
    ref = pseudo_label_scan(frame, fake_stages(), CFG)
    inst, tok, settings = read_pseudo(pseudo_path(out, "00", "000001"), len(frame.points))
    np.testing.assert_array_equal(inst, ref.instance)
    np.testing.assert_allclose(tok, ref.tokens, rtol=1e-6)     # PNG round trip keeps the colours
    assert settings["config"]["refine"] == "replace" and "timings" not in settings
    assert set(read_timings(out)) == {"00/000000", "00/000001", "00/000002"}       # logged beside
    assert "dbscan" in read_timings(out)["00/000001"]
    mtimes = [p.stat().st_mtime_ns for p in sorted(out.rglob("*.npz"))]
    s = run_dataset(data, out, CFG, progress=False, stages_factory=fake_stages)
    assert (s["processed"], s["skipped"]) == (0, 3)
    assert mtimes == [p.stat().st_mtime_ns for p in sorted(out.rglob("*.npz"))]
    with pytest.raises(RuntimeError, match="different settings"):
        run_dataset(data, out, get_config("classroom", refine="filter"), progress=False,
                    stages_factory=fake_stages)


def test_shards_partition_the_dataset(tmp_path):
    data = make_dataset(tmp_path / "data", 5)
    tasks = find_tasks(data)
    parts = [tasks[k::3] for k in range(3)]
    assert sorted(sum(parts, [])) == tasks and sum(map(len, parts)) == 5
    s = run_dataset(data, tmp_path / "out", CFG, shard=(1, 2), progress=False, stages_factory=fake_stages)
    got = sorted(p.stem for p in (tmp_path / "out").rglob("*.npz"))
    assert s["processed"] == 2 and got == ["000001", "000003"]
    with pytest.raises(ValueError, match="0 <= K < N"):
        parse_shard("2/2")


KILL_SCRIPT = """
import sys, functools
sys.path.insert(0, {tests!r})
from test_engine import fake_stages
from sal_lite.lidar.engine import get_config
from sal_lite.lidar.runner import run_dataset
run_dataset({data!r}, {out!r}, get_config("classroom"), progress=False,
            stages_factory=functools.partial(fake_stages, delay_s=1.5))
"""


def test_killed_run_resumes_without_redoing_or_corruption(tmp_path):
    data = make_dataset(tmp_path / "data", 4)
    out = tmp_path / "out"
    script = KILL_SCRIPT.format(tests=str(Path(__file__).parent), data=str(data), out=str(out))
    proc = subprocess.Popen([sys.executable, "-c", script], start_new_session=True)
    first = pseudo_path(out, "00", "000000")
    deadline = time.time() + 120
    while not first.exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)                 # killed during scan 2 (each scan >= 1.5 s)
    proc.wait()
    done = sorted(p.name for p in out.rglob("*.npz") if not p.name.startswith("."))
    assert 1 <= len(done) < 4, done
    mtime = first.stat().st_mtime_ns
    folder = first.parent                             # also: a stale temp file and a corrupt file
    (folder / ".000002.npz.abc123.tmp.npz").write_bytes(b"PK\x03\x04 half")
    (folder / "000003.npz").write_bytes(first.read_bytes()[:200])
    s = run_dataset(data, out, CFG, progress=False, stages_factory=fake_stages)
    assert s["skipped"] == len(done) and s["processed"] == 4 - len(done)
    assert first.stat().st_mtime_ns == mtime          # finished scans are not redone
    for i in range(4):
        frame, _ = make_frame(seed=i)
        inst, _, _ = read_pseudo(pseudo_path(out, "00", f"{i:06d}"), len(frame.points))
        assert inst.max() == 2                        # every file complete and valid
    assert not list(folder.glob(".*.tmp*"))           # our stale temp file was cleaned up


def test_parallel_workers_give_the_same_files(tmp_path):
    data = make_dataset(tmp_path / "data", 3)
    run_dataset(data, tmp_path / "a", CFG, workers=1, progress=False, stages_factory=fake_stages)
    s = run_dataset(data, tmp_path / "b", CFG, workers=2, progress=False, stages_factory=fake_stages)
    assert s["processed"] == 3
    for p in sorted((tmp_path / "a").rglob("*.npz")):
        a, b = read_pseudo(p), read_pseudo(tmp_path / "b" / p.relative_to(tmp_path / "a"))
        np.testing.assert_array_equal(a[0], b[0])
        np.testing.assert_array_equal(a[1], b[1])


def test_cli_on_two_sample_scans(samples_dir, tmp_path, capsys):
    """``python -m sal_lite pseudo-label`` argument handling with the real offline backends."""
    import argparse
    from sal_lite.lidar import runner
    seq = _copy_sample_scans(samples_dir, tmp_path, 2) / "sequences" / "00"
    p = argparse.ArgumentParser()
    runner.add_arguments(p)
    args = p.parse_args(["--data", str(tmp_path / "data"), "--out", str(tmp_path / "out"),
                         "--refine", "filter", "--no-progress"])
    assert runner.run(args) == 0
    assert "2 scans written, 0 already done (of 2)" in capsys.readouterr().out
    inst, tok, settings = read_pseudo(pseudo_path(tmp_path / "out", "00", "000001"),
                                      (seq / "velodyne" / "000001.bin").stat().st_size // 16)
    assert settings["config"]["refine"] == "filter" and len(tok) == inst.max()


def test_changed_scan_is_redone(tmp_path):
    data = make_dataset(tmp_path / "data", 2)
    out = tmp_path / "out"
    run_dataset(data, out, CFG, progress=False, stages_factory=fake_stages)
    frame, _ = make_frame(seed=7)                     # replace scan 1 by another scene
    frame.scan_id = "000001"
    write_frame(data / "sequences" / "00", frame)
    s = run_dataset(data, out, CFG, progress=False, stages_factory=fake_stages)
    assert (s["processed"], s["skipped"]) == (1, 1)
    inst, _, _ = read_pseudo(pseudo_path(out, "00", "000001"), len(frame.points))
    np.testing.assert_array_equal(inst, pseudo_label_scan(frame, fake_stages(), CFG).instance)


def test_a_broken_scan_is_reported_and_the_rest_done(tmp_path):
    data = make_dataset(tmp_path / "data", 3)
    (data / "sequences" / "00" / "image_2" / "000001.png").unlink()
    s = run_dataset(data, tmp_path / "out", CFG, progress=False, stages_factory=fake_stages)
    assert s["processed"] == 2 and [f["scan"] for f in s["failed"]] == ["00/000001"]
    assert "000001.png" in s["failed"][0]["error"]             # the message names the file
    assert not pseudo_path(tmp_path / "out", "00", "000001").exists()


def test_changed_image_is_redone(tmp_path):
    data = make_dataset(tmp_path / "data", 2)
    out = tmp_path / "out"
    run_dataset(data, out, CFG, progress=False, stages_factory=fake_stages)
    png = data / "sequences" / "00" / "image_2" / "000000.png"
    from sal_lite.data.kitti import read_image, write_image
    img = read_image(png)
    img[:, :100] = 0                                   # the left box disappears from the image
    write_image(png, img)
    s = run_dataset(data, out, CFG, progress=False, stages_factory=fake_stages)
    assert (s["processed"], s["skipped"]) == (1, 1)
    assert read_pseudo(pseudo_path(out, "00", "000000"))[0].max() == 1


def test_pseudo_io_rejects_other_versions_and_dtypes(tmp_path):
    ok = dict(instance=np.array([0, 1], np.int32), tokens=np.zeros((1, 2), np.float32),
              settings=np.array("{}"))
    np.savez(tmp_path / "v2.npz", version=np.int64(2), **ok)
    with pytest.raises(ValueError, match=r"v2\.npz.*version 2"):
        read_pseudo(tmp_path / "v2.npz")
    np.savez(tmp_path / "f64.npz", version=np.int64(1), **(ok | {"tokens": np.zeros((1, 2))}))
    with pytest.raises(ValueError, match=r"f64\.npz.*float64"):
        read_pseudo(tmp_path / "f64.npz")
    np.savez(tmp_path / "nokey.npz", instance=ok["instance"])
    with pytest.raises(ValueError, match=r"nokey\.npz.*missing keys"):
        read_pseudo(tmp_path / "nokey.npz")


def test_new_model_weights_are_noticed(tmp_path):
    data = make_dataset(tmp_path / "data", 1)
    out = tmp_path / "out"
    w = tmp_path / "clip.pt"
    w.write_bytes(b"weights v1")
    cfg = get_config("classroom", clip_checkpoint=str(w))
    run_dataset(data, out, cfg, progress=False, stages_factory=fake_stages)
    assert run_dataset(data, out, cfg, progress=False, stages_factory=fake_stages)["skipped"] == 1
    w.write_bytes(b"weights v2")                     # same path, new weights
    s = run_dataset(data, out, cfg, progress=False, stages_factory=fake_stages)
    assert (s["processed"], s["skipped"]) == (1, 0)
    settings = read_pseudo(pseudo_path(out, "00", "000000"))[2]
    import hashlib
    assert settings["models"]["clip_weights"] == hashlib.sha256(b"weights v2").hexdigest()


def test_five_column_dataset_via_layout_json(tmp_path):
    """Scans with 5 float32 columns (layout.json) give the same pseudo-labels as their 4-column
    copy, and a second run verifies and skips them (the point count comes from layout.json)."""
    from sal_lite.data.kitti import write_layout
    four = make_dataset(tmp_path / "four", 2)
    five = make_dataset(tmp_path / "five", 2)
    seq = five / "sequences" / "00"
    for f in sorted((seq / "velodyne").glob("*.bin")):
        pts = np.fromfile(f, np.float32).reshape(-1, 4)
        np.c_[pts, np.arange(len(pts), dtype=np.float32)].tofile(f)          # + a ring column
    write_layout(seq, 5)
    run_dataset(four, tmp_path / "o4", CFG, progress=False, stages_factory=fake_stages)
    s = run_dataset(five, tmp_path / "o5", CFG, progress=False, stages_factory=fake_stages)
    assert s["processed"] == 2 and not s["failed"]
    for sid in ("000000", "000001"):
        a = read_pseudo(pseudo_path(tmp_path / "o4", "00", sid))[0]
        b = read_pseudo(pseudo_path(tmp_path / "o5", "00", sid))[0]
        assert np.array_equal(a, b) and a.max() > 0
    again = run_dataset(five, tmp_path / "o5", CFG, progress=False, stages_factory=fake_stages)
    assert (again["processed"], again["skipped"]) == (0, 2)


def test_temp_files_of_live_writers_are_kept(tmp_path):
    """Temp names carry host and pid: a writer never deletes another live writer's file."""
    import socket

    from sal_lite.utils import remove_stale_temps, temp_prefix
    target = tmp_path / "000001.npz"
    assert str(os.getpid()) in temp_prefix(target)
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    host = socket.gethostname()
    live = tmp_path / f".000001.npz.{host}.{os.getpid()}.ab12cd34.tmp.npz"
    gone = tmp_path / f".000001.npz.{host}.{dead.pid}.ef56gh78.tmp.npz"
    old = tmp_path / ".000001.npz.abc123.tmp.npz"              # naming before host/pid
    other = tmp_path / ".000001.npz.otherhost.1.ij90kl12.tmp.npz"
    for f in (live, gone, old, other):
        f.write_bytes(b"PK half")
    assert sorted(remove_stale_temps(target)) == sorted([gone, old])
    assert live.exists() and other.exists()


def _descendants(pid: int) -> list[int]:
    """Pids of all descendants of ``pid`` (from /proc/<pid>/task/*/children)."""
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        for f in Path(f"/proc/{p}/task").glob("*/children"):
            try:
                kids = [int(k) for k in f.read_text().split()]
            except OSError:
                continue
            out += kids
            todo += kids
    return out


def _alive(pid: int) -> bool:
    """True if ``pid`` exists and is not a zombie."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="needs Linux /proc")
def test_workers_die_when_the_parent_is_killed(tmp_path, samples_dir):
    """``pseudo-label --workers 2`` killed with SIGKILL (parent only): no worker outlives it
    by more than 5 s (PR_SET_PDEATHSIG, parent-pid watch)."""
    _copy_sample_scans(samples_dir, tmp_path, 8)
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "sal_lite", "pseudo-label", "--data", str(tmp_path / "data"),
                             "--out", str(out), "--workers", "2", "--no-progress"],
                            cwd=Path(__file__).resolve().parents[1], start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            env=os.environ | {"OMP_NUM_THREADS": "1"})
    try:
        deadline = time.time() + 240                      # both workers set up and working
        while len(list(out.rglob("0*.npz"))) < 2 and time.time() < deadline and proc.poll() is None:
            time.sleep(0.1)
        kids = _descendants(proc.pid)
        assert proc.poll() is None and len(kids) >= 2, "the run ended before it could be killed"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        t0 = time.time()
        while any(map(_alive, kids)) and time.time() - t0 < 5:
            time.sleep(0.05)
        assert not [k for k in kids if _alive(k)], "workers outlived their killed parent"
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)       # the group started above, if anything is left


def _copy_sample_scans(samples_dir, tmp_path, n: int) -> Path:
    """The first ``n`` scans (bin + image) and calib.txt of the KITTI-like sample under
    ``tmp_path/data/sequences/00``; skips when the sample is absent. Returns the data root."""
    import shutil
    src = samples_dir / "kitti" / "sequences" / "00"
    if not (src / "velodyne").is_dir():
        pytest.skip(f"sample sequence not found at {src}")
    seq = tmp_path / "data" / "sequences" / "00"
    for sub in ("velodyne", "image_2"):
        (seq / sub).mkdir(parents=True)
        for p in sorted((src / sub).iterdir())[:n]:
            shutil.copy(p, seq / sub / p.name)
    shutil.copy(src / "calib.txt", seq / "calib.txt")
    return tmp_path / "data"


def test_a_scan_no_camera_sees_is_written_empty_and_counted(tmp_path):
    """A scan entirely behind the camera is legitimate: a warning, an empty file, and the
    summary counts it among the empty scans (the CLI prints that count)."""
    data = make_dataset(tmp_path / "data", 2)
    f = data / "sequences" / "00" / "velodyne" / "000001.bin"
    pts = np.fromfile(f, np.float32).reshape(-1, 4)
    pts[:, 0] = -np.abs(pts[:, 0]) - 1.0                       # every point behind the front camera
    pts.tofile(f)
    s = run_dataset(data, tmp_path / "out", CFG, progress=False, stages_factory=fake_stages)
    assert (s["processed"], s["empty"]) == (2, 1) and s["warnings"] >= 1
    inst, _, _ = read_pseudo(pseudo_path(tmp_path / "out", "00", "000001"), len(pts))
    assert not inst.any()


# --------------------------------------------------------------------------- --out, lock, signals, bytes
def _cli(*argv: str) -> tuple[int, str]:
    """``python -m sal_lite`` in-process -> (exit code, stderr)."""
    import io
    from contextlib import redirect_stderr, redirect_stdout

    from sal_lite.cli import main
    err = io.StringIO()
    with redirect_stderr(err), redirect_stdout(io.StringIO()):
        code = main(list(argv))
    return code, err.getvalue()


def _npz_bytes(out: Path) -> dict[str, bytes]:
    return {p.relative_to(out).as_posix(): p.read_bytes() for p in sorted(out.rglob("*.npz"))}


@pytest.fixture(scope="module")
def three_scans(tmp_path_factory):
    """(data root with 3 sample scans, --out of a clean in-process CLI run over them, one
    torch thread as in a worker)."""
    import torch

    from conftest import SAMPLES
    tmp = tmp_path_factory.mktemp("three")
    data = _copy_sample_scans(SAMPLES, tmp, 3)
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        code, err = _cli("pseudo-label", "--data", str(data), "--out", str(tmp / "clean"), "--no-progress")
    finally:
        torch.set_num_threads(n)
    assert code == 0, err
    return data, tmp / "clean"


def test_two_clean_runs_give_byte_identical_files(three_scans, tmp_path, one_torch_thread):
    """Same input, same seed -> the same .npz bytes (no timings inside, fixed zip dates);
    the timings are in logs/pseudo_label_timings.jsonl."""
    data, clean = three_scans
    code, err = _cli("pseudo-label", "--data", str(data), "--out", str(tmp_path / "again"), "--no-progress")
    assert code == 0, err
    a, b = _npz_bytes(clean), _npz_bytes(tmp_path / "again")
    assert len(a) == 3 and a == b
    assert set(read_timings(clean)) == {"00/000000", "00/000001", "00/000002"}


def _interrupt_pseudo_label(data: Path, out: Path, to_group: bool) -> tuple[int, str]:
    """Run ``pseudo-label --workers 2`` in a subprocess and send SIGINT once its first file is written,
    to the whole process group or to the main process only; -> (exit code, stderr)."""
    proc = subprocess.Popen([sys.executable, "-m", "sal_lite", "pseudo-label", "--data", str(data), "--out", str(out),
                             "--workers", "2", "--no-progress"], cwd=Path(__file__).resolve().parents[1],
                            start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            env=os.environ | {"OMP_NUM_THREADS": "1"})
    try:
        deadline = time.time() + 300
        while not list(out.rglob("0*.npz")) and time.time() < deadline and proc.poll() is None:
            time.sleep(0.05)
        assert proc.poll() is None, "the run ended before it could be interrupted"
        (os.killpg if to_group else os.kill)(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=300)
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
    return proc.returncode, err

@pytest.mark.skipif(not hasattr(signal, "pthread_sigmask"), reason="needs POSIX signal masks")
def test_ctrl_c_to_the_group_stops_cleanly_and_the_rerun_completes(three_scans, tmp_path, one_torch_thread):
    """SIGINT to the whole process group of ``pseudo-label --workers 2``: exit 130, one
    'interrupted:' line, no traceback (workers ignore it), no temp files; the rerun resumes
    and gives the clean run's bytes."""
    import re
    data, clean = three_scans
    out = tmp_path / "out"
    returncode, err = _interrupt_pseudo_label(data, out, to_group=True)
    assert returncode == 130, err
    assert "Traceback" not in err and "error" not in err.lower(), err
    lines = [ln for ln in err.splitlines() if "interrupted" in ln]
    assert len(lines) == 1 and re.fullmatch(
        r"interrupted: [123] of 3 scans written; rerun the same command to resume", lines[0]), err
    assert not list(out.rglob(".*.tmp*")) and not list(out.glob(".sal_lite.lock*"))
    code, err = _cli("pseudo-label", "--data", str(data), "--out", str(out), "--no-progress")
    assert code == 0, err
    assert _npz_bytes(out) == _npz_bytes(clean)


@pytest.mark.skipif(not hasattr(signal, "pthread_sigmask"), reason="needs POSIX signal masks")
def test_sigint_to_the_main_process_alone_starts_no_further_scan(samples_dir, tmp_path):
    """SIGINT to the parent of ``pseudo-label --workers 2`` only (not its workers) once the first of
    6 scans is written: only the scans already in the workers finish (at most one per worker, no
    backlog queued behind them; both workers may have finished their first scan by then): at most
    4 of 6 written (with the old backlog of 2 per worker, 6), exit 130, one line, no temp files."""
    import re
    data = _copy_sample_scans(samples_dir, tmp_path, 6)
    out = tmp_path / "out"
    returncode, err = _interrupt_pseudo_label(data, out, to_group=False)
    assert returncode == 130 and "Traceback" not in err, err
    lines = [ln for ln in err.splitlines() if "interrupted" in ln]
    assert len(lines) == 1 and re.fullmatch(r"interrupted: [1-4] of 6 scans written; rerun the same command to resume",
                                            lines[0]), err
    assert len(list(out.rglob("0*.npz"))) <= 4 and not list(out.rglob(".*.tmp*"))


def test_a_second_run_into_the_same_out_is_refused_until_the_first_is_gone(tmp_path, capsys):
    """The lock file names the live holder; a dead holder's lock is taken over with a note."""
    import json
    import socket
    data = make_dataset(tmp_path / "data", 2)
    out = tmp_path / "out"
    other = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        out.mkdir()
        (out / ".sal_lite.lock.shard0of1").write_text(json.dumps(
            {"pid": other.pid, "host": socket.gethostname(), "command": "python -m sal_lite pseudo-label ..."}))
        with pytest.raises(RuntimeError, match=rf"another run is writing into it \(pid {other.pid} on "
                                               rf"{socket.gethostname()}: python -m sal_lite pseudo-label"):
            run_dataset(data, out, CFG, progress=False, stages_factory=fake_stages)
        assert not list(out.rglob("*.npz"))
        s = run_dataset(data, out, CFG, shard=(1, 2), progress=False, stages_factory=fake_stages)
        assert s["processed"] == 1                     # another shard has its own lock
    finally:
        other.kill()
        other.wait()
    capsys.readouterr()
    s = run_dataset(data, out, CFG, progress=False, stages_factory=fake_stages)
    assert (s["processed"], s["skipped"]) == (1, 1)
    assert f"taking over the stale lock {out / '.sal_lite.lock.shard0of1'} (pid {other.pid} is gone)" \
        in capsys.readouterr().err
    assert not list(out.glob(".sal_lite.lock*"))


def test_out_with_other_files_is_refused(tmp_path):
    """A folder holding files pseudo-label did not write is refused before any work
    (--overwrite writes into it); one it wrote, marker or not, is resumed."""
    data = make_dataset(tmp_path / "data", 2)
    out = tmp_path / "out"
    (out / "sequences" / "00" / "velodyne").mkdir(parents=True)
    (out / "sequences" / "00" / "velodyne" / "000000.bin").write_bytes(b"\0" * 16)
    with pytest.raises(FileExistsError, match=r"--out .*out: expected an empty or new folder, found 1 file "
                                              r"\(sequences/00/velodyne/000000\.bin\); --overwrite"):
        run_dataset(data, out, CFG, progress=False, stages_factory=fake_stages)
    assert not list(out.rglob("*.npz"))
    assert run_dataset(data, out, CFG, overwrite=True, progress=False, stages_factory=fake_stages)["processed"] == 2
    legacy = tmp_path / "legacy"                        # written before the marker file existed
    run_dataset(data, legacy, CFG, progress=False, stages_factory=fake_stages)
    (legacy / ".sal_lite_out.json").unlink()
    assert run_dataset(data, legacy, CFG, progress=False, stages_factory=fake_stages)["skipped"] == 2


TERM_SCRIPT = """
import sys, functools
sys.path.insert(0, {tests!r})
from test_engine import fake_stages
from sal_lite.errors import Interrupted
from sal_lite.lidar.engine import get_config
from sal_lite.lidar.runner import run_dataset
try:
    run_dataset({data!r}, {out!r}, get_config("classroom"), progress=False,
                stages_factory=functools.partial(fake_stages, delay_s=1.5))
except Interrupted as e:
    print(f"interrupted: {{e}}", file=sys.stderr)
    sys.exit(128 + e.signum)
"""


def test_sigterm_finishes_the_current_scan_and_stops(tmp_path):
    """SIGTERM once scan 1 of 4 is written (in-process): the scan in progress, if scan 2 had
    started, is finished and written, no further one is started; Interrupted(SIGTERM) says N of 4
    with N the files written, 1 or 2 by when the signal lands (the CLI exits 143); the summary is written."""
    import json
    import re
    data = make_dataset(tmp_path / "data", 4)
    out = tmp_path / "out"
    script = TERM_SCRIPT.format(tests=str(Path(__file__).parent), data=str(data), out=str(out))
    proc = subprocess.Popen([sys.executable, "-c", script], start_new_session=True, stderr=subprocess.PIPE, text=True)
    first = pseudo_path(out, "00", "000000")
    deadline = time.time() + 120
    while not first.exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    m = re.search(r"interrupted: ([12]) of 4 scans written; rerun the same command to resume", err)
    assert "Traceback" not in err and m, err
    n = int(m.group(1))
    assert sorted(p.name for p in out.rglob("*.npz")) == ["000000.npz", "000001.npz"][:n]
    summary = json.loads((out / "logs" / "pseudo_label_shard0of1.json").read_text())
    assert summary["interrupted"] == signal.SIGTERM and summary["processed"] == n


def test_out_may_be_the_data_root(tmp_path):
    """``--out`` = ``--data`` (pseudo/ beside the scans, train's default labels root) is allowed."""
    data = make_dataset(tmp_path / "data", 2)
    assert run_dataset(data, data, CFG, progress=False, stages_factory=fake_stages)["processed"] == 2
    assert pseudo_path(data, "00", "000001").is_file()


def test_files_with_timings_inside_still_read(tmp_path):
    """A file of an older version (timings in its settings, np.savez's real entry dates) reads
    as before; read_timings takes its timings from it when the log has none."""
    path = pseudo_path(tmp_path, "00", "000007")
    path.parent.mkdir(parents=True)
    np.savez_compressed(path, instance=np.array([0, 1], np.int32), tokens=np.ones((1, 4), np.float32),
                        version=np.int64(1), settings=np.array('{"timings": {"masks": 1.5, "total": 2.0}}'))
    inst, tok, settings = read_pseudo(path, 2)
    assert inst.tolist() == [0, 1] and settings["timings"]["masks"] == 1.5
    assert read_timings(tmp_path) == {"00/000007": {"masks": 1.5, "total": 2.0}}


def test_same_content_same_bytes(tmp_path):
    """write_pseudo's bytes depend on the arrays and settings only (fixed zip entry dates)."""
    import zipfile
    a = write_pseudo(tmp_path / "a.npz", np.array([0, 1, 1], np.int32), np.ones((1, 3), np.float32), {"x": 1})
    time.sleep(2.1)                                      # zip dates have 2 s resolution
    b = write_pseudo(tmp_path / "b.npz", np.array([0, 1, 1], np.int32), np.ones((1, 3), np.float32), {"x": 1})
    assert a.read_bytes() == b.read_bytes()
    assert {i.date_time for i in zipfile.ZipFile(a).infolist()} == {(1980, 1, 1, 0, 0, 0)}


def _exit_now(image):
    os._exit(3)                                          # a worker killed mid-scan (OOM, segfault)


def test_a_dying_worker_fails_the_scans_not_the_run(tmp_path):
    """A broken pool: every scan not written is reported as failed, the run returns."""
    import functools
    data = make_dataset(tmp_path / "data", 5)
    s = run_dataset(data, tmp_path / "out", CFG, workers=2, progress=False,
                    stages_factory=functools.partial(fake_stages, generate=_exit_now))
    assert s["processed"] == 0 and len(s["failed"]) == 5
    assert all("BrokenProcessPool" in f["error"] for f in s["failed"])

"""Small shared helpers: atomic file writes, safe checkpoint loading, output checks,
argparse types, seeding, timing.

Used by every stage that writes files (no output file is ever left half-written:
data is written to a temporary file in the same folder, flushed, then renamed) and by
every loader of a torch checkpoint (:func:`load_checkpoint`: tensors and plain values
only, a checkpoint never runs code).
"""
from __future__ import annotations

import argparse
import contextlib
import glob
import math
import os
import random
import socket
import tempfile
import time
import warnings
from pathlib import Path
from typing import Callable, Iterator

import numpy as np


def atomic_write(path: str | os.PathLike, write: Callable[[str], None] | bytes) -> Path:
    """Write ``path`` atomically: ``write(tmp_path)`` (or the given bytes) then rename.

    The temporary file lives beside ``path`` so the rename is atomic on POSIX.
    On any error the temporary file is removed and ``path`` is untouched.
    """
    path = Path(path)
    make_dirs(path.parent)
    fd, tmp = tempfile.mkstemp(prefix=temp_prefix(path), suffix=".tmp" + path.suffix, dir=path.parent)
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # mkstemp creates 0600; give the file normal permissions
    try:
        if isinstance(write, (bytes, bytearray)):
            with open(tmp, "wb") as f:
                f.write(write)
        else:
            write(tmp)
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    return path


def make_dirs(path: str | os.PathLike) -> Path:
    """``path.mkdir(parents=True, exist_ok=True)``; a file where a folder should be raises
    NotADirectoryError naming that file (not the OS's "[Errno 17] File exists")."""
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        blocker = next((p for p in [path, *path.parents] if p.exists() and not p.is_dir()), path)
        raise NotADirectoryError(f"{path}: cannot create this folder, {blocker} is a file") from None
    return path


def temp_prefix(path: str | os.PathLike) -> str:
    """``.<name>.<host>.<pid>.``: the start of this process's temporary files for ``path``
    (:func:`atomic_write` adds a random part), so writers never share a temp file name."""
    return f".{Path(path).name}.{socket.gethostname()}.{os.getpid()}."


def remove_stale_temps(path: str | os.PathLike) -> list[Path]:
    """Delete leftover temp files of ``path`` whose writer is gone; returns those deleted.

    A temp file of a live process of this host (another writer of the same scan) is kept;
    one of a dead process, or in an older naming without host and pid, is deleted. Temp
    files of other hosts are kept (their writers cannot be checked from here).
    """
    path, gone = Path(path), []
    mine = f".{path.name}.{socket.gethostname()}."
    for tmp in path.parent.glob(f".{glob.escape(path.name)}.*.tmp*"):
        fields = tmp.name[len(path.name) + 2:].split(".")   # [host..., pid, random, "tmp", ...]
        if tmp.name.startswith(mine):
            pid = tmp.name[len(mine):].split(".")[0]
            if pid.isdigit() and _alive(int(pid)):
                continue                                   # a live writer of this host
        elif fields[1:2] != ["tmp"]:
            continue                                       # another host's writer
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
            gone.append(tmp)
    return gone


def _alive(pid: int) -> bool:
    """True if a process ``pid`` exists on this host."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def load_checkpoint(path: str | os.PathLike, kind: str, map_location: str = "cpu") -> dict:
    """Load a torch checkpoint with ``weights_only=True`` (tensors, dicts, lists, numbers,
    strings: a crafted pickle cannot run code) -> the checkpoint dict.

    kind: what the file should be, for messages (e.g. ``"SAL model checkpoint"``).
    Raises FileNotFoundError / IsADirectoryError, or ValueError naming the file for a
    pickle that needs other objects (refused), a corrupt / truncated file, or a non-dict.
    """
    import pickle

    import torch
    path = Path(path)
    if path.is_dir():
        raise IsADirectoryError(f"{path}: expected a {kind} file, got a directory")
    if not path.is_file():
        raise FileNotFoundError(f"{path}: {kind} not found")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")                    # pickle-protocol notes
            ck = torch.load(path, map_location=map_location, weights_only=True)
    except PermissionError:
        raise
    except Exception as e:  # noqa: BLE001 - any failure to unpickle the bytes means a bad file
        if isinstance(e, pickle.UnpicklingError) and "GLOBAL" in str(e):
            raise ValueError(f"{path}: expected a {kind} (tensors and plain values only), got a "
                             f"pickle that needs other objects ({_unpickle_reason(e)}); refused: "
                             f"loading it could run code") from None
        why = _unpickle_reason(e) if isinstance(e, pickle.UnpicklingError) else _first_sentence(e)
        raise ValueError(f"{path}: expected a {kind} written by torch.save, got an unreadable "
                         f"file (truncated or corrupt: {why})") from None
    if not isinstance(ck, dict):
        raise ValueError(f"{path}: expected a {kind} (a dict), got a {type(ck).__name__}")
    return ck


def from_settings(make: Callable[[], object], path: str | os.PathLike, kind: str):
    """``make()``: a config or model built from a checkpoint's stored settings; a setting missing,
    unknown or of another type (TypeError / KeyError / ValueError there) raises ValueError naming
    ``path``, not a traceback."""
    try:
        return make()
    except (TypeError, KeyError, ValueError, AttributeError) as e:
        raise ValueError(f"{path}: expected a {kind} with settings this version reads, got "
                         f"{type(e).__name__}: {_first_sentence(e)}") from None


def load_state(module, state, path: str | os.PathLike, kind: str) -> None:
    """``module.load_state_dict(state)`` after checking that ``state`` has every tensor of
    ``module`` with the same shape, no other, and finite values; otherwise a ValueError naming
    ``path`` and the first tensor that does not fit (in the model's order), not torch's list."""
    import torch
    want = module.state_dict()
    if not isinstance(state, dict):
        raise ValueError(f"{path}: expected a {kind} holding a dict of tensors, got a {type(state).__name__}")
    head = f"{path}: expected a {kind} matching its config,"
    for name, w in want.items():
        if name not in state:
            raise ValueError(f"{head} tensor {name} {tuple(w.shape)} is missing ({len(want)} in the model, "
                             f"{len(state)} in the file)")
        got = state[name]
        if not isinstance(got, torch.Tensor):
            raise ValueError(f"{head} tensor {name} is a {type(got).__name__}")
        if tuple(got.shape) != tuple(w.shape):
            raise ValueError(f"{head} tensor {name} has shape {tuple(got.shape)}, the model wants {tuple(w.shape)}")
        if got.is_floating_point() and not torch.isfinite(got).all():
            raise ValueError(f"{head} tensor {name} has NaN or inf values")
    extra = [k for k in state if k not in want]
    if extra:
        raise ValueError(f"{head} tensor {extra[0]} is not in the model ({len(extra)} such)")
    module.load_state_dict(state)


def _first_sentence(e: Exception) -> str:
    """The first sentence of an exception's message (its type name if empty), <= 100 chars."""
    text = " ".join(str(e).split()).split(". ")[0]
    return (text or type(e).__name__)[:100]


def _unpickle_reason(e: Exception) -> str:
    """The informative line of torch's weights-only unpickling error (e.g. the blocked global)."""
    lines = [ln.strip() for ln in str(e).splitlines() if ln.strip()]
    useful = [ln for ln in lines if not ln.startswith(("Weights only load failed", "Please file",
                                                         "Check the documentation"))]
    reason = useful[-1] if useful else "not a torch checkpoint"
    return reason.replace("WeightsUnpickler error: ", "").split(" was not an allowed")[0][:100]


def read_text(path: str | os.PathLike, expected: str) -> str:
    """The UTF-8 text of ``path``; a binary file raises ValueError naming it and ``expected``
    (what the file should hold), not the codec's message."""
    try:
        return Path(path).read_text()
    except UnicodeDecodeError as e:
        raise ValueError(f"{path}: expected {expected}, got a binary file (byte 0x{e.object[e.start]:02x} at "
                         f"offset {e.start} is not UTF-8 text)") from None


def ensure_writable_dir(path: str | os.PathLike, what: str = "--out") -> Path:
    """Create folder ``path`` (and parents) and prove it writable with a probe file; -> path.

    Called by every command that writes, before any computation. Raises NotADirectoryError
    (``path`` or a parent is a file) or PermissionError naming ``what`` and the path.
    """
    path = Path(path)
    for p in [path, *path.parents]:
        if p.exists() and not p.is_dir():
            raise NotADirectoryError(f"{what} {path}: expected a folder, but {p} is a file")
    try:
        path.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".write_probe.", dir=path)
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        raise PermissionError(f"{what} {path}: expected a writable folder, got "
                              f"{e.strerror or type(e).__name__}") from None
    return path


def ensure_writable_file(path: str | os.PathLike, what: str = "--out") -> Path:
    """Check that file ``path`` can be written (its folder via :func:`ensure_writable_dir`,
    and ``path`` itself not a folder); -> path. Nothing is written to ``path``."""
    path = Path(path)
    if path.is_dir():
        raise IsADirectoryError(f"{what} {path}: expected a file path, got a folder")
    ensure_writable_dir(path.parent, what=f"{what} {path}: its folder")
    return path


def _number_type(cast: type, what: str, lo: float | None = None, hi: float | None = None,
                 lo_open: bool = False, hi_open: bool = False) -> Callable[[str], int | float]:
    """An argparse type: ``cast(text)``, finite, within ``lo`` .. ``hi`` (open or closed ends);
    otherwise an ``ArgumentTypeError`` "expected <what>, got <text>" (argparse names the flag)."""
    def parse(text: str) -> int | float:
        try:
            v = cast(text)
        except (TypeError, ValueError):
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        if not math.isfinite(v) or (lo is not None and (v <= lo if lo_open else v < lo)) \
                or (hi is not None and (v >= hi if hi_open else v > hi)):
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
        return v
    parse.__name__ = what
    return parse


#: argparse types of the numeric flags of every command (a bad value: "argument --flag: expected ..., got ...")
positive_int = _number_type(int, "a positive integer (>= 1)", lo=1)          # --workers, --limit, --scans ...
nonneg_int = _number_type(int, "an integer >= 0", lo=0)                      # counts where 0 means off / all
seed_int = _number_type(int, "a seed, an integer in [0, 2**32 - 1]", lo=0, hi=2**32 - 1)
point_columns_int = _number_type(int, "an integer >= 4 (x y z remission, then any extra columns)", lo=4)
positive_float = _number_type(float, "a finite number > 0", lo=0, lo_open=True)
nonneg_float = _number_type(float, "a finite number >= 0", lo=0)
probability = _number_type(float, "a probability in [0, 1]", lo=0, hi=1)
fraction_below_1 = _number_type(float, "a number in [0, 1)", lo=0, hi=1, hi_open=True)  # dropout, EMA decay


def float_in(lo: float, hi: float, lo_open: bool = False) -> Callable[[str], float]:
    """argparse type: a number in [lo, hi] (``lo_open``: (lo, hi])."""
    return _number_type(float, f"a number in {'(' if lo_open else '['}{lo:g}, {hi:g}]", lo=lo, hi=hi, lo_open=lo_open)


def torch_device(text: str) -> str:
    """argparse type: a torch device this machine has (``cpu``, ``cuda``, ``cuda:1``, ``mps``)."""
    import torch
    try:
        dev = torch.device(text)
    except (RuntimeError, ValueError):
        raise argparse.ArgumentTypeError(f"expected a torch device (cpu, cuda, cuda:N, mps), got {text!r}") from None
    have = {"cpu": True, "cuda": torch.cuda.is_available() and (dev.index or 0) < torch.cuda.device_count(),
            "mps": torch.backends.mps.is_available()}.get(dev.type, False)
    if not have:
        raise argparse.ArgumentTypeError(f"expected a device this machine has, got {text!r} "
                                         f"({torch.cuda.device_count()} CUDA devices)")
    return text


def int_at_least(n: int, note: str = "") -> Callable[[str], int]:
    """argparse type: an integer >= ``n`` (``note``, e.g. why, in the message)."""
    return _number_type(int, f"an integer >= {n}" + (f" ({note})" if note else ""), lo=n)


def seed_everything(seed: int) -> np.random.Generator:
    """Seed python, numpy and torch (if imported); return a numpy Generator."""
    random.seed(seed)
    np.random.seed(seed % (2**32))
    try:
        import torch
        torch.manual_seed(seed)
    except ImportError:  # pragma: no cover
        pass
    return np.random.default_rng(seed)


@contextlib.contextmanager
def timer(store: dict[str, float], key: str) -> Iterator[None]:
    """Add the wall time of the block (seconds) to ``store[key]``."""
    t0 = time.perf_counter()
    try:
        yield
    finally:
        store[key] = store.get(key, 0.0) + time.perf_counter() - t0

"""Small shared helpers: atomic file writes, safe checkpoint loading, output checks
(writable, not someone else's, not written by two runs at once), deferred SIGINT / SIGTERM,
argparse types, seeding, timing.

Used by every stage that writes files (no output file is ever left half-written:
data is written to a temporary file in the same folder, flushed, then renamed) and by
every loader of a torch checkpoint (:func:`load_checkpoint`: tensors and plain values
only, a checkpoint never runs code).
"""
from __future__ import annotations

import argparse
import contextlib
import fnmatch
import glob
import json
import math
import os
import signal
import sys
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


#: the file in an output folder that names the command which created it (see :func:`claim_out_dir`)
OUT_MARKER = ".sal_lite_out.json"
#: the lock file of a run writing into an output folder (see :class:`OutputLock`)
LOCK_NAME = ".sal_lite.lock"
_MAX_LISTED = 1000                     # files counted in a refusal before "1000+"


def claim_out_dir(path: str | os.PathLike, command: str, overwrite: bool = False,
                  own: tuple[str, ...] = (), settings: dict | None = None, what: str = "--out",
                  flag: str = "--overwrite") -> Path:
    """Make ``path`` this command's output folder, refusing another's; -> path.

    Called by every command that writes a folder, before any computation. Creates the
    folder (:func:`ensure_writable_dir`) and accepts it when it has no files (empty
    sub-folders, :data:`OUT_MARKER` and lock files do not count), when its
    :data:`OUT_MARKER` names ``command`` (a folder this command created: a rerun, a
    resume) and, if ``settings`` is given, the same settings (JSON values: a rerun with other
    ones would mix two outputs), when every file matches one of the ``own`` patterns
    (relative POSIX paths, see :func:`_matches`: the files this command writes, for folders
    made before the marker existed) and no marker names another command, or when
    ``overwrite``. Then (re)writes the marker. Otherwise raises FileExistsError naming the
    folder, how many files it has and the first few (or the settings that differ): nothing
    is written.
    """
    path = ensure_writable_dir(path, what)
    marker = path / OUT_MARKER
    owner, had = _marker(marker)
    want = json.loads(json.dumps(settings)) if settings is not None else None
    files = [] if owner == command else _files(path)
    if owner == command and want is not None and had != want and not overwrite:
        diff = [f"{k}: {(had or {}).get(k)} -> {want.get(k)}" for k in sorted(set(had or {}) | set(want))
                if (had or {}).get(k) != want.get(k)]
        raise FileExistsError(f"{what} {path}: written by '{command}' with other settings ({'; '.join(diff[:4])}); "
                              f"use another {what}, or {flag} writes into it anyway")
    if files and not overwrite and (owner is not None or not own or not all(
            any(_matches(f, pat) for pat in own) for f in files)):
        n = f"{len(files)}+" if len(files) >= _MAX_LISTED else str(len(files))
        shown = ", ".join(files[:3]) + (", …" if len(files) > 3 else "")
        by = f" written by '{owner}'" if owner else ""
        raise FileExistsError(f"{what} {path}: expected an empty or new folder, found {n} "
                              f"file{'s' if len(files) != 1 else ''}{by} ({shown}); "
                              f"{flag} writes into it anyway")
    if (owner, had) != (command, want):
        atomic_write(marker, json.dumps({"command": command, "settings": want}).encode() + b"\n")
    return path


def _matches(rel: str, pattern: str) -> bool:
    """Whether relative path ``rel`` matches ``pattern``: ``DIR/**`` = anything below DIR,
    else :func:`fnmatch.fnmatchcase` with ``*`` inside one path part (``*.png``: top level only)."""
    if pattern.endswith("/**"):
        return rel.startswith(pattern[:-2])
    return rel.count("/") == pattern.count("/") and fnmatch.fnmatchcase(rel, pattern)


def _marker(marker: Path) -> tuple[str | None, dict | None]:
    """(command, settings) named by an output folder's marker file ((None, None): no
    marker, or an unreadable one)."""
    try:
        d = json.loads(marker.read_text())
        return str(d["command"]), d.get("settings")
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return None, None


def _files(path: Path) -> list[str]:
    """Relative POSIX paths of the files under ``path`` (at most :data:`_MAX_LISTED`), without
    the marker, its temp files and the lock files (``.sal_lite.lock*``)."""
    found = []
    for root, dirs, names in os.walk(path):
        dirs.sort()
        for name in sorted(names):
            if name == OUT_MARKER or name.startswith((LOCK_NAME, f".{OUT_MARKER}.", ".write_probe.")):
                continue
            found.append(Path(root, name).relative_to(path).as_posix())
            if len(found) >= _MAX_LISTED:
                return found
    return found


class OutputLock:
    """A lock file (``folder / name``) held while a run writes into ``folder``.

    ``with OutputLock(out): ...`` creates the file atomically with this process's pid,
    host and command line; a second run finds it and raises :class:`~sal_lite.errors.UserError`
    naming the holder. A lock of a dead process of this host (a killed run) is taken over,
    with a note on stderr. The file is removed on exit if it is still this process's.
    """

    def __init__(self, folder: str | os.PathLike, name: str = LOCK_NAME, what: str = "--out"):
        self.path, self.what = Path(folder) / name, what
        self.me = {"pid": os.getpid(), "host": socket.gethostname(), "command": " ".join(sys.argv)}

    def __enter__(self) -> "OutputLock":
        from .errors import UserError
        for _ in range(3):
            if self._create():
                return self
            holder = self._holder()
            if holder is None and not self.path.exists():          # released meanwhile: try again
                continue
            if holder is not None and (holder.get("host") != self.me["host"] or _alive(holder["pid"])):
                raise UserError(f"{self.what} {self.path.parent}: another run is writing into it (pid "
                                f"{holder['pid']} on {holder.get('host')}: {holder.get('command', '?')}; "
                                f"lock {self.path}); wait for it to finish, or delete the lock if that run is gone")
            print(f"note: taking over the stale lock {self.path} (" + (
                  f"pid {holder['pid']} is gone)" if holder else "unreadable)"), file=sys.stderr)
            with contextlib.suppress(FileNotFoundError):
                self.path.unlink()
        raise UserError(f"{self.what} {self.path.parent}: could not take the lock {self.path}")

    def _create(self) -> bool:
        """Create the lock with its content in one step (a hard link of a written temp file;
        where links are not supported, an exclusive create); False if it exists."""
        tmp = self.path.with_name(f"{self.path.name}.{self.me['host']}.{self.me['pid']}.tmp")
        tmp.write_text(json.dumps(self.me))
        try:
            os.link(tmp, self.path)
            return True
        except FileExistsError:
            return False
        except OSError:                                            # no hard links here
            try:
                fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
            except FileExistsError:
                return False
            with os.fdopen(fd, "w") as f:
                f.write(json.dumps(self.me))
            return True
        finally:
            tmp.unlink()

    def _holder(self) -> dict | None:
        try:
            holder = json.loads(self.path.read_text())
            ok = isinstance(holder, dict) and isinstance(holder.get("pid"), int) and holder["pid"] > 0
            return holder if ok else None
        except (OSError, ValueError):
            return None

    def __exit__(self, *exc) -> None:
        if self._holder() == self.me:
            with contextlib.suppress(FileNotFoundError):
                self.path.unlink()


class DeferredSignals:
    """Hold SIGINT / SIGTERM while a loop runs, so that it stops between items.

    ``with DeferredSignals() as sig: for item in items: if sig.pending(): break; ...``.
    In the main thread a handler records the first signal in :attr:`signum` instead of
    raising (threads started earlier, e.g. torch's, can receive it); the signals are also
    blocked in this thread, so that child processes started inside the block begin with
    them blocked (see :func:`ignore_signals_in_worker`), and :meth:`pending` collects them.
    At exit the handlers and the mask are restored; signals still pending are consumed
    (they were the same request; the first is kept in :attr:`signum`).
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self):
        import threading
        self.signum: int | None = None
        self.mask = hasattr(signal, "pthread_sigmask") and hasattr(signal, "sigtimedwait")
        self.handlers = threading.current_thread() is threading.main_thread()

    def _record(self, signum: int, frame=None) -> None:
        if self.signum is None:
            self.signum = signum

    def __enter__(self) -> "DeferredSignals":
        if self.handlers:
            self._old_handlers = {s: signal.signal(s, self._record) for s in self.SIGNALS}
        if self.mask:
            self._old_mask = signal.pthread_sigmask(signal.SIG_BLOCK, self.SIGNALS)
        return self

    def pending(self, timeout: float = 0.0) -> int | None:
        """The signal received so far (waiting up to ``timeout`` s for one), None if none."""
        if self.mask:
            got = signal.sigtimedwait(self.SIGNALS, timeout)
            if got is not None:
                self._record(got.si_signo)
        elif timeout:
            time.sleep(timeout)
        return self.signum

    def __exit__(self, *exc) -> None:
        if self.mask:
            while (got := signal.sigtimedwait(self.SIGNALS, 0)) is not None:
                self._record(got.si_signo)
            signal.pthread_sigmask(signal.SIG_SETMASK, self._old_mask)
        if self.handlers:
            for s, h in self._old_handlers.items():
                signal.signal(s, h)


def ignore_signals_in_worker() -> None:
    """In a worker process: ignore SIGINT / SIGTERM (the parent, with :class:`DeferredSignals`,
    decides when to stop) and unblock them (the mask is inherited from the parent)."""
    for s in DeferredSignals.SIGNALS:
        signal.signal(s, signal.SIG_IGN)
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_UNBLOCK, DeferredSignals.SIGNALS)


def relative_name(text: object, where: str, single: bool = False) -> str:
    """``text`` if it is a relative path inside its folder (no absolute path, drive, ``..``,
    empty or ``.`` part; ``single``: also no separator at all, a plain file / folder name);
    else ValueError naming ``where``. Used for names read from data files (camera names,
    image folders) before they become paths."""
    from pathlib import PurePosixPath, PureWindowsPath
    s = str(text)
    parts = s.replace("\\", "/").split("/")
    bad = (not s or s != s.strip() or "\0" in s or PurePosixPath(s).is_absolute()
           or PureWindowsPath(s).drive or any(p in ("", ".", "..") for p in parts)
           or (single and len(parts) > 1))
    if bad:
        kind = "a plain name (no '/', '\\' or '..')" if single else "a relative path inside the folder (no '..', not absolute)"
        raise ValueError(f"{where}: {s!r} is not {kind}")
    return s


def inside(path: str | os.PathLike, root: str | os.PathLike, where: str) -> Path:
    """``path`` if it resolves (symlinks followed) inside ``root``; else ValueError naming ``where``."""
    p, r = Path(path).resolve(), Path(root).resolve()
    if p != r and r not in p.parents:
        raise ValueError(f"{where}: {path} would be written outside {root}")
    return Path(path)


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

"""Output directories that are never half-written (docs/reliability.md).

A command that writes a directory (`formation simulate --out`, `formation codegen --out`) writes
every file into a staging directory beside it, ``.<name>.partial-XXXX``, and swaps that directory
into place at the end (`replace_directory`): one ``renameat2(RENAME_EXCHANGE)`` where the kernel
offers it, else two renames with SIGINT and SIGTERM held back in between; the previous contents are
removed after the swap.  So a reader of ``<name>`` sees the old output or the new one, never a mix.

* `exclusive_lock` - ``.<name>.lock`` beside the output, an ``fcntl.flock`` held for the whole run:
  a second run into the same directory refuses at once with one line (`OutputError` naming the
  option), rather than waiting behind the first or racing it.  The lock file is removed on release
  (the holder unlinks it while holding it; a process that opened the old file retries).
* `interruptible` - while in force, SIGTERM raises `Interrupted` as SIGINT raises KeyboardInterrupt,
  so ``finally`` blocks run and the staging directory goes; `signals_deferred` holds both back
  over a critical section (the swap) and delivers them after it.
* `output_directory` - all of it: check the destination, lock it, remove stale staging left by a
  killed run, yield the staging directory, swap it in (or discard it: nothing changed).

A directory that exists, is not empty and lacks the command's marker file (``summary.json``,
``codegen.json``) is refused rather than replaced: ``--out .`` must not swap a user's folder away.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import os
import shutil
import signal
import tempfile
import threading
from dataclasses import dataclass
from pathlib import Path

from ..exceptions import Interrupted, OutputError

__all__ = [
    "OutputDirectory",
    "check_destination",
    "exclusive_lock",
    "interruptible",
    "output_directory",
    "replace_directory",
    "signals_deferred",
    "umask",
    "write_atomic",
]

_SIGNALS = (signal.SIGINT, signal.SIGTERM)
_AT_FDCWD = -100
_RENAME_EXCHANGE = 2
_deferral = {"depth": 0, "pending": None}


def umask() -> int:
    """The process's file-creation mask.

    Returns
    -------
    int
        The mask (e.g. 0o022).
    """
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_atomic(path: Path, text: str) -> None:
    """Write text to path through a temporary file in the same directory and a rename.

    Parameters
    ----------
    path : pathlib.Path
        The file; its directory must exist.
    text : str
        The contents (UTF-8).
    """
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        os.chmod(tmp, 0o666 & ~umask())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


# --------------------------------------------------------------------------- signals


def _on_signal(signum, frame):
    if _deferral["depth"]:
        _deferral["pending"] = signum
        return
    raise Interrupted(signum)


def _main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


@contextlib.contextmanager
def interruptible():
    """SIGINT and SIGTERM raise `Interrupted` in the main thread while in force; the previous
    handlers come back at the end (a no-op outside the main thread)."""
    if not _main_thread():
        yield
        return
    previous = {s: signal.signal(s, _on_signal) for s in _SIGNALS}
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler if handler is not None else signal.SIG_DFL)


@contextlib.contextmanager
def signals_deferred():
    """Hold SIGINT and SIGTERM back over a critical section; one that arrived is raised as
    `Interrupted` when the section ends (under `interruptible`; the default handlers are held by
    the thread's signal mask)."""
    masked = _main_thread() and hasattr(signal, "pthread_sigmask")
    old_mask = signal.pthread_sigmask(signal.SIG_BLOCK, set(_SIGNALS)) if masked else None
    _deferral["depth"] += 1
    try:
        yield
    finally:
        if masked:
            signal.pthread_sigmask(signal.SIG_SETMASK, old_mask)
        _deferral["depth"] -= 1
        pending, _deferral["pending"] = _deferral["pending"], None
        if pending is not None and not _deferral["depth"]:
            raise Interrupted(pending)


# --------------------------------------------------------------------------- the swap


def _exchange(a: Path, b: Path) -> bool:
    """Swap two existing paths in one system call (Linux renameat2); False where not offered."""
    fn = getattr(ctypes.CDLL(None, use_errno=True), "renameat2", None)
    if fn is None:
        return False
    if fn(_AT_FDCWD, os.fsencode(str(a)), _AT_FDCWD, os.fsencode(str(b)), _RENAME_EXCHANGE) == 0:
        return True
    code = ctypes.get_errno()
    if code in (errno.ENOENT, errno.EINVAL, errno.ENOSYS, errno.EOPNOTSUPP, errno.EPERM):
        return False
    raise OSError(code, os.strerror(code), str(b))


def replace_directory(new, dest) -> None:
    """Put the directory `new` at `dest` in one step and remove what was there.

    Parameters
    ----------
    new : str or os.PathLike
        A complete directory on the same file system as dest (beside it).
    dest : str or os.PathLike
        Absent, or a directory: afterwards it holds exactly the contents of `new`.
    """
    new, dest = Path(new), Path(dest)
    old = None
    try:
        with signals_deferred():  # a signal that arrives now is raised after the swap
            if dest.is_dir() and _exchange(new, dest):
                old = new  # the exchange left the previous contents at the staging path
            else:
                try:
                    os.rename(new, dest)
                except OSError as exc:
                    if exc.errno not in (errno.ENOTEMPTY, errno.EEXIST):
                        raise
                    old = Path(tempfile.mkdtemp(prefix=f".{dest.name}.old-", dir=dest.parent))
                    os.rename(dest, old)
                    os.rename(new, dest)
    finally:
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)


# --------------------------------------------------------------------------- the destination


def check_destination(dest, key: str = "--out", marker: str | None = None) -> Path:
    """Can `dest` be replaced by a staged directory?  Creates its parent if needed.

    Parameters
    ----------
    dest : str or os.PathLike
        The output directory (may not exist yet).
    key : str
        The option named in the error.
    marker : str, optional
        A file every output of the command holds: an existing non-empty `dest` without it is
        refused rather than replaced.

    Returns
    -------
    pathlib.Path
        The destination (a symbolic link to a directory resolved: its target is replaced).
    """
    dest = Path(dest)
    if dest.is_symlink() and dest.is_dir():
        dest = dest.resolve()
    try:
        for p in (dest, *dest.parents):
            if p.exists():
                if not p.is_dir():
                    raise OutputError(key, f"cannot write to {dest} ({p} is not a directory)")
                break
        dest.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=dest.parent, prefix=".probe."):
            pass
        foreign = marker is not None and dest.is_dir() and any(dest.iterdir()) and not (dest / marker).exists()
    except OSError as exc:
        if isinstance(exc, OutputError):
            raise
        raise OutputError(key, f"cannot write to {dest} ({exc.strerror or exc.__class__.__name__})") from None
    if foreign:
        raise OutputError(
            key,
            f"{dest} holds files that are not a previous output (no {marker}): not replacing them; "
            "choose a new or empty directory",
        )
    return dest


@contextlib.contextmanager
def exclusive_lock(dest, key: str = "--out", wait: bool = False):
    """Hold ``.<name>.lock`` beside `dest` for the block; if another process holds it, `OutputError`
    at once (its pid is in the message), or wait for it.  Without fcntl (not POSIX) no lock is taken.

    Parameters
    ----------
    dest : str or os.PathLike
        The output directory the lock is for.
    key : str
        The option named in the error.
    wait : bool
        Wait for the holder instead of refusing (the compiled-controller cache: a second process
        building the same entry waits and then finds it built).
    """
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX
        yield
        return
    dest = Path(dest)
    lock = dest.parent / f".{dest.name}.lock"
    while True:
        fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o666 & ~umask())
        try:
            fcntl.flock(fd, fcntl.LOCK_EX if wait else fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.read(fd, 32).decode(errors="replace").strip() or "?"
            os.close(fd)
            raise OutputError(
                key, f"{dest} is being written by another run (pid {holder}); wait for it or choose another directory"
            ) from None
        try:
            same = os.fstat(fd).st_ino == os.stat(lock).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)  # the previous holder removed this file after we opened it: take the new one
    try:
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        yield
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(lock)
        os.close(fd)


def _remove_stale(dest: Path) -> None:
    """Staging and old directories of a killed run (only called while holding the lock)."""
    for pattern in (f".{dest.name}.partial-*", f".{dest.name}.old-*"):
        for p in dest.parent.glob(pattern):
            shutil.rmtree(p, ignore_errors=True)


@dataclass
class OutputDirectory:
    """The staging directory of one output: write into `path`; `discard()` keeps the destination
    as it was (nothing changed)."""

    path: Path
    destination: Path
    discarded: bool = False

    def discard(self) -> None:
        """Do not swap: the destination keeps its contents."""
        self.discarded = True


@contextlib.contextmanager
def output_directory(dest, key: str = "--out", marker: str | None = None, seed: bool = False, lock: bool = True):
    """Stage a whole output directory and swap it into place when the block ends normally.

    Parameters
    ----------
    dest : str or os.PathLike
        The output directory.
    key : str
        The option named in errors.
    marker : str, optional
        The file every output of the command holds (see `check_destination`).
    seed : bool
        Start the staging directory as a copy of dest (outputs that are updated, not rewritten:
        the code generator reuses unchanged files).
    lock : bool
        Hold `exclusive_lock` for the whole block (and remove a killed run's staging).

    Yields
    ------
    OutputDirectory
        Its `path` is the staging directory.  On an exception or a signal it is removed and dest
        keeps its previous contents.
    """
    dest = check_destination(dest, key, marker)
    with exclusive_lock(dest, key) if lock else contextlib.nullcontext():
        if lock:
            _remove_stale(dest)
        stage = Path(tempfile.mkdtemp(prefix=f".{dest.name}.partial-", dir=dest.parent))
        try:
            os.chmod(stage, 0o777 & ~umask())
            if seed and dest.is_dir():
                shutil.copytree(dest, stage, symlinks=True, dirs_exist_ok=True)
            out = OutputDirectory(stage, dest)
            yield out
            if not out.discarded:
                replace_directory(stage, dest)
        finally:
            shutil.rmtree(stage, ignore_errors=True)

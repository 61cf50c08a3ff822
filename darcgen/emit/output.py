"""The one output transaction: a command's rendered files to disk all at once, or not at all.

A command renders every file in memory and hands them to :func:`write_tree`, which writes them
into a fresh directory beside the target and swaps it in (one atomic exchange where Linux has
renameat2, two renames elsewhere), so readers see the old set or the new one, never a mix. A
directory that holds files darcgen would not write is refused, so a mistyped ``--out .`` cannot
replace someone's work. Around that:

- writers of one target take turns (``fcntl.flock`` on ``.<name>.lock`` beside it, removed by
  the writer that holds it), so concurrent runs leave one complete set and no litter (what a
  writer killed by SIGKILL left beside the target is removed by the next one);
- SIGINT and SIGTERM are held while the transaction runs and delivered when it is done, so an
  interrupt cannot leave a half-swapped target or a temporary behind;
- an ``--out`` that is a symbolic link is written through: the directory it points to is
  replaced, the link is kept;
- files are created 0666 and a new directory 0777, less the umask; a replaced directory keeps
  its permission bits (a 0555 target stays 0555).

Text is UTF-8 with ``\n`` line ends; bytes are written as they are.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import fcntl
import glob
import os
import shutil
import signal
import stat
import sys
import tempfile
import threading
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path

from ..exceptions import OutputError

#: Left behind when a generated NumPy module is imported from its directory; safe to drop.
_DISPOSABLE = frozenset({"__pycache__"})
#: The signals that stop a command: a transaction holds them until it is done, a process pool
#: starts its processes with them blocked.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
#: renameat2(2): swap two paths atomically (Linux >= 3.15).
_AT_FDCWD, _RENAME_EXCHANGE = -100, 2


def write_tree(files: Mapping[str, str | bytes], out: str | os.PathLike[str],
               owned: Iterable[str] | None = None) -> None:  # fmt: skip
    """Make directory ``out`` hold exactly ``files`` (name -> text or bytes), atomically.

    Parameters
    ----------
    files
        Rendered files (plain names, no directories).
    out
        Target directory; created with its parents if missing. A symbolic link is followed
        (its target is replaced, the link kept).
    owned
        Names darcgen may replace in an existing ``out`` (every file any backend writes for
        this design name; default the names of ``files``); anything else there makes the
        write fail untouched.

    Raises
    ------
    OutputError
        ``out`` is a file, holds foreign files, or cannot be written.
    """
    for fname in files:
        if not _plain_name(fname):
            raise OutputError(f"cannot write {fname!r}: a file name must be a plain name (no "
                              "directory part, '.', '..' or NUL); pass the directory as out")
    target = Path(os.path.realpath(out)) if os.path.islink(out) else Path(out).absolute()
    _writable_ancestor(out, target)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        with _locked(target), held_signals():
            _transaction(files, target, set(files if owned is None else owned))
    except OutputError:
        raise
    except OSError as exc:
        raise OutputError(f"cannot write to {out}: {exc.strerror or exc}") from exc


def check_writable(out: str | os.PathLike[str], owned: Iterable[str]) -> None:
    """Refuse, before any work, an ``out`` that :func:`write_tree` would refuse or could not
    replace: one that holds foreign files, is not a directory, or has no writable ancestor.

    Raises
    ------
    OutputError
        Naming the path and the fix.
    """
    target = Path(os.path.realpath(out))
    _refuse_foreign(target, set(owned))
    _writable_ancestor(out, target)


def _writable_ancestor(out: str | os.PathLike[str], target: Path) -> None:
    """Refuse a ``target`` whose nearest existing ancestor is no writable directory (a file:
    ``--out notes.txt/run`` failed in mkdir as 'cannot write to notes.txt/run: File exists')."""
    parent = target.parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir() or not os.access(parent, os.W_OK | os.X_OK):
        raise OutputError(f"cannot write to {out}: {parent} is not a writable directory; "
                          "choose another --out")  # fmt: skip


def _plain_name(fname: object) -> bool:
    """A name that stays inside the staging directory: one path component, not . or .."""
    return (isinstance(fname, str) and fname not in ("", ".", "..") and "\0" not in fname
            and os.sep not in fname and (os.altsep or os.sep) not in fname)


def _transaction(files: Mapping[str, str | bytes], target: Path, owned: set[str]) -> None:
    """Stage ``files`` beside ``target`` and swap them in (the caller holds lock and signals)."""
    _refuse_foreign(target, owned)
    for kind in ("new", "old"):  # what a writer killed outright (SIGKILL) left: none runs now
        for leftover in target.parent.glob(f".{glob.escape(target.name)}.{kind}-*"):
            _discard(leftover)
    mode = stat.S_IMODE(target.stat().st_mode) if target.exists() else 0o777 & ~_umask()
    staging = Path(tempfile.mkdtemp(prefix=f".{target.name}.new-", dir=target.parent))
    try:
        for fname, data in files.items():
            _put(staging / fname, data)
        os.chmod(staging, mode)
        _swap(staging, target)
    finally:
        _discard(staging)


@contextlib.contextmanager
def _locked(target: Path) -> Iterator[None]:
    """Hold ``.<name>.lock`` beside ``target``; the holder removes it when done.

    A writer that waited on a lock file another writer has since removed (or replaced) holds
    a lock on nothing, so it takes the lock again on the file now at that path.
    """
    path = target.parent / f".{target.name}.lock"
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o600)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
            held = os.fstat(fd)
            with contextlib.suppress(FileNotFoundError):
                now = os.stat(path, follow_symlinks=False)
                if (now.st_dev, now.st_ino) == (held.st_dev, held.st_ino):
                    break
        except BaseException:
            os.close(fd)
            raise
        os.close(fd)
    try:
        yield
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(path)
        os.close(fd)


@contextlib.contextmanager
def held_signals() -> Iterator[None]:
    """Record SIGINT and SIGTERM instead of acting on them; deliver the first one at the end
    (for steps that must finish once begun: a transaction, starting a process pool).

    Python runs signal handlers in the main thread only, so replacing them there holds a signal
    whichever thread the kernel delivers it to; elsewhere (no handlers can be set) nothing is
    held.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught: list[int] = []
    previous = {s: signal.signal(s, lambda signum, frame: caught.append(signum))
                for s in STOP_SIGNALS}  # fmt: skip
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        if caught:
            signal.raise_signal(caught[0])


def _put(path: Path, data: str | bytes) -> None:
    if isinstance(data, bytes):
        path.write_bytes(data)
        return
    with open(path, "w", encoding="utf-8", newline="\n") as fh:
        fh.write(data)


def stale_files(files: Mapping[str, str], out: str | os.PathLike[str],
                owned: Iterable[str]) -> list[str]:  # fmt: skip
    """What differs between ``out`` and a fresh render: one message per file, empty if none."""
    target = Path(out)
    problems = []
    for fname, text in files.items():
        path = target / fname
        try:
            current = path.read_bytes()
        except OSError:
            problems.append(f"{path}: missing")
            continue
        if current != text.encode("utf-8"):
            problems.append(f"{path}: stale (differs from a fresh render)")
    if target.is_dir():
        for extra in sorted(set(os.listdir(target)) & set(owned) - set(files)):
            problems.append(f"{target / extra}: not produced by this command any more")
    return problems


def _refuse_foreign(target: Path, owned: set[str]) -> None:
    if not target.exists():
        return
    if not target.is_dir():
        raise OutputError(f"{target} exists and is not a directory")
    foreign = sorted(set(os.listdir(target)) - owned - _DISPOSABLE)
    if foreign:
        raise foreign_files(target, foreign)


def foreign_files(target: Path, foreign: Iterable[str]) -> OutputError:
    """The refusal of a ``target`` holding ``foreign`` files: someone's, or darcgen's for
    another design name or command (so not 'files darcgen did not write')."""
    return OutputError(f"{target} holds files this write does not replace ({', '.join(foreign)}; "
                       "not this command's files for this name): choose an empty directory "
                       "or one this command wrote")  # fmt: skip


def _swap(staging: Path, target: Path) -> None:
    """Put ``staging`` at ``target``; an existing target ends up at ``staging`` (to discard).

    One atomic exchange where the system has one; elsewhere the target is moved aside, which
    leaves a moment without it (never a mix) and is undone if the second rename fails.
    """
    if not target.exists():
        os.rename(staging, target)
        return
    if _exchange(staging, target):
        return
    old = Path(tempfile.mkdtemp(prefix=f".{target.name}.old-", dir=staging.parent))
    os.rmdir(old)
    os.rename(target, old)
    try:
        os.rename(staging, target)
    except OSError:
        os.rename(old, target)
        raise
    os.rename(old, staging)


def _exchange(a: Path, b: Path) -> bool:
    """renameat2(a, b, RENAME_EXCHANGE); False where the system or file system lacks it."""
    if not sys.platform.startswith("linux"):
        return False
    renameat2 = getattr(ctypes.CDLL(None, use_errno=True), "renameat2", None)
    if renameat2 is None:  # a C library older than glibc 2.28
        return False
    renameat2.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p,
                          ctypes.c_uint]  # fmt: skip
    if renameat2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    code = ctypes.get_errno()
    if code in (errno.ENOSYS, errno.EINVAL, errno.EOPNOTSUPP):
        return False
    raise OSError(code, os.strerror(code), str(b))


def _discard(path: Path) -> None:
    """Remove a staged or replaced directory, read-only ones too."""
    if not os.path.lexists(path):
        return
    with contextlib.suppress(OSError):
        os.chmod(path, 0o700)
    shutil.rmtree(path, ignore_errors=True)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask

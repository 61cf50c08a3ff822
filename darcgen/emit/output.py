"""The one atomic writer: rendered files to disk all at once, and checks against a render.

A generated directory is never half-written: the files go into a fresh directory next to the
target, which then replaces the target by renames (:func:`write_tree`). A directory that holds
files darcgen would not write is refused, so a mistyped ``--out .`` cannot replace someone's
work. A single file (a study's results, a figure) is written to a temporary file beside it and
renamed over it (:func:`write_file`). Text is UTF-8 with ``\n`` line ends; bytes are written
as they are.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Iterable, Mapping
from pathlib import Path

from ..exceptions import OutputError

#: Left behind when a generated NumPy module is imported from its directory; safe to drop.
_DISPOSABLE = frozenset({"__pycache__"})


def write_tree(files: Mapping[str, str | bytes], out: str | os.PathLike[str],
               owned: Iterable[str] | None = None) -> None:  # fmt: skip
    """Make directory ``out`` hold exactly ``files`` (name -> text or bytes), atomically.

    Parameters
    ----------
    files
        Rendered files (plain names, no directories).
    out
        Target directory; created with its parents if missing.
    owned
        Names darcgen may replace in an existing ``out`` (every file any backend writes for
        this design name; default the names of ``files``); anything else there makes the
        write fail untouched.

    Raises
    ------
    OutputError
        ``out`` is a file, holds foreign files, or cannot be written.
    """
    target = Path(out)
    foreign = _foreign(target, set(files if owned is None else owned))
    if foreign:
        raise OutputError(
            f"{target} holds files darcgen did not write ({', '.join(foreign)}); "
            "choose an empty or darcgen-generated directory"
        )
    parent = target.absolute().parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(prefix=f".{target.name}.new-", dir=parent))
    except OSError as exc:
        raise OutputError(f"cannot write to {target}: {exc.strerror or exc}") from exc
    try:
        os.chmod(staging, 0o777 & ~_umask())
        for fname, data in files.items():
            _put(staging / fname, data)
        _swap(staging, target)
    except OSError as exc:
        raise OutputError(f"cannot write to {target}: {exc.strerror or exc}") from exc
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def write_file(path: str | os.PathLike[str], data: str | bytes) -> None:
    """Replace file ``path`` by ``data`` atomically (readers see the old file or the new one).

    Raises
    ------
    OutputError
        The directory of ``path`` is missing or cannot be written.
    """
    target = Path(path)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", dir=target.parent)
        os.close(fd)
    except OSError as exc:
        raise OutputError(f"cannot write to {target.parent}: {exc.strerror or exc}") from exc
    try:
        os.chmod(tmp, 0o666 & ~_umask())
        _put(Path(tmp), data)
        os.replace(tmp, target)
    except OSError as exc:
        raise OutputError(f"cannot write {target}: {exc.strerror or exc}") from exc
    finally:
        Path(tmp).unlink(missing_ok=True)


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


def _foreign(target: Path, owned: set[str]) -> list[str]:
    if not target.exists():
        return []
    if not target.is_dir():
        raise OutputError(f"{target} exists and is not a directory")
    return sorted(set(os.listdir(target)) - owned - _DISPOSABLE)


def _swap(staging: Path, target: Path) -> None:
    """Rename ``staging`` to ``target``, moving an existing target aside first (a directory
    cannot be renamed over a non-empty one) and back if the second rename fails."""
    if not target.exists():
        os.rename(staging, target)
        return
    old = Path(tempfile.mkdtemp(prefix=f".{target.name}.old-", dir=staging.parent))
    os.rmdir(old)
    os.rename(target, old)
    try:
        os.rename(staging, target)
    except OSError:
        os.rename(old, target)
        raise
    shutil.rmtree(old, ignore_errors=True)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask

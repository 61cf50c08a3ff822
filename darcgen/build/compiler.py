"""The one way darcgen runs a C compiler: discovery, the flags of every build, the cache.

Three kinds of build exist (a shared library for ctypes, a standalone driver executable, a
Cortex-M4F object file); all of them go through :func:`run_compiler`, so a compiler that cannot
be started or rejects the code is reported the same way, and every flag set lives here.
Shared libraries land in a content-addressed cache (:func:`compile_shared`), so an unchanged
design is compiled once per machine.  The cache is code that will run, so it trusts nothing it
finds: the directory must be private to the user, and an entry is loaded only from a file
descriptor whose bytes match the digest written with it (:func:`load_shared`); anything else
is discarded and rebuilt.  A build is atomic and leaves no temporaries, even when interrupted.
"""

from __future__ import annotations

import contextlib
import ctypes
import hashlib
import hmac
import logging
import os
import re
import secrets
import shlex
import shutil
import signal
import stat
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from pathlib import Path

from ..exceptions import CompilerError

__all__ = [
    "DEFAULT_FLAGS",
    "FLOAT_FLAGS",
    "SANITIZE_FLAGS",
    "STRICT_FLAGS",
    "cache_dir",
    "compile_shared",
    "find_compiler",
    "load_shared",
    "read_sources",
    "run_compiler",
    "write_sources",
]

log = logging.getLogger(__name__)

#: Flags of the shared libraries loaded through ctypes.  ``-ffp-contract=off`` forbids fused
#: multiply-adds, so compiled C rounds like NumPy does and the two agree to ~1e-15; the two
#: ``-Werror=`` flags turn the mistakes that silently corrupt a ctypes call (a float/double
#: pointer mix-up, an undeclared function) into compile errors on every compiler version.
DEFAULT_FLAGS: tuple[str, ...] = (
    "-O2",
    "-std=c99",
    "-Wall",
    "-Wextra",
    "-pedantic",
    "-ffp-contract=off",
    "-Werror=incompatible-pointer-types",
    "-Werror=implicit-function-declaration",
)
#: Warnings the generated C must be clean of (contract of the C backend).
STRICT_FLAGS: tuple[str, ...] = (
    "-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Werror", "-ffp-contract=off",
)  # fmt: skip
#: Added for a float build: nothing may be promoted to double.
FLOAT_FLAGS: tuple[str, ...] = ("-Wdouble-promotion",)
#: The sanitizer build: any report aborts the run.
SANITIZE_FLAGS: tuple[str, ...] = (
    "-O1", "-g", "-fsanitize=address,undefined", "-fno-sanitize-recover=all",
    "-fno-omit-frame-pointer",
)  # fmt: skip

#: Macro defined for a float build (``float_build=True``).  Generated code and the harness
#: select ``float`` as their real type when it is set.
FLOAT_MACRO = "DARCGEN_FLOAT"

#: Bumped whenever the cache layout or the harness changes meaning, to invalidate old entries.
_CACHE_VERSION = "2"

_CANDIDATES = ("gcc", "clang", "cc")


# -- compiler discovery and the cache ---------------------------------------------------------


def find_compiler() -> str | None:
    """Return the C compiler command to use, or None when there is none.

    The ``CC`` environment variable wins (it may carry a launcher, e.g. ``"ccache gcc"``), then
    ``gcc``, ``clang`` and ``cc`` on ``PATH``.  None, rather than an exception, lets callers
    fall back to the NumPy controller on machines without a toolchain.

    Returns
    -------
    str or None
        A command line (split with :func:`shlex.split` before use) or None.
    """
    env = os.environ.get("CC", "").strip()
    if env:
        words = shlex.split(env)
        if words and shutil.which(words[0]):
            return env
        log.warning("CC=%r is not an executable on PATH; looking for gcc, clang, cc", env)
    for name in _CANDIDATES:
        path = shutil.which(name)
        if path:
            return path
    return None


def cache_dir() -> Path:
    """The directory of compiled libraries: ``$DARCGEN_CACHE`` or ``~/.cache/darcgen``."""
    env = os.environ.get("DARCGEN_CACHE")
    return Path(env).expanduser() if env else Path.home() / ".cache" / "darcgen"


def _compiler_identity(cc: str) -> str:
    """A cheap fingerprint of the compiler (resolved path, size, mtime).

    Asking the compiler for ``--version`` would cost a process start on every cache hit; the
    binary's identity changes whenever the compiler is upgraded, which is what matters.
    """
    words = shlex.split(cc)
    parts = []
    for word in words:
        resolved = shutil.which(word)
        if resolved:
            real = os.path.realpath(resolved)
            st = os.stat(real)
            parts.append(f"{real}:{st.st_size}:{st.st_mtime_ns}")
        else:
            parts.append(word)
    return " ".join(parts)


def read_sources(sources: Mapping[str, str] | Iterable[str | os.PathLike[str]]) -> dict[str, str]:
    if isinstance(sources, Mapping):
        files = {str(k): str(v) for k, v in sources.items()}
    else:
        if isinstance(sources, str | os.PathLike):
            sources = [sources]
        files = {}
        for item in sources:
            path = Path(item)
            try:
                files[path.name] = path.read_text()
            except OSError as exc:
                raise CompilerError(f"cannot read C source {path}: {exc}") from exc
    for fname in files:
        if Path(fname).name != fname:
            raise CompilerError(f"source name {fname!r} must be a plain file name, no directories")
    if not any(f.endswith(".c") for f in files):
        raise CompilerError(f"no .c file among the sources {sorted(files)}")
    return files


def _first_error_line(stderr: str) -> str:
    """The first line that says what failed: a compiler's error, or the linker's undefined
    symbol (which precedes collect2's bare "ld returned 1 exit status")."""
    lines = [ln.strip() for ln in stderr.splitlines() if ln.strip()]
    for ln in lines:
        if "error" in ln.lower() or "undefined reference" in ln:
            return ln
    return lines[0] if lines else "(no diagnostic output)"


def _lib_suffix() -> str:
    if sys.platform == "darwin":
        return ".dylib"
    if sys.platform.startswith("win"):
        return ".dll"
    return ".so"


def _run_compiler(cmd: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    """The one place a compiler process is started (tests patch it to prove cache hits).

    The compiler gets a process group of its own, so an interrupt kills it together with the
    processes it starts (cc1, as, ld), not only the driver, and none of them is left writing
    into a directory that is being removed. Its own temporaries (gcc's cc*.s) go to ``cwd``
    too (TMPDIR, and TMP and TEMP for Windows compilers): a killed compiler cannot remove
    them, the caller's removal of ``cwd`` does.
    """
    env = {**os.environ, "TMPDIR": str(cwd), "TMP": str(cwd), "TEMP": str(cwd)}
    with subprocess.Popen(cmd, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                          text=True, start_new_session=True, env=env) as proc:  # fmt: skip
        try:
            out, err = proc.communicate()
        except BaseException:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
            raise
    return subprocess.CompletedProcess(cmd, proc.returncode, out, err)


class _Terminated(SystemExit):
    """SIGTERM as an exception, so a build unwinds (compiler killed, temporaries removed) and
    the process then exits with the shell's status for it, 128 + SIGTERM."""


def _raise_terminated(signum: int, frame: object) -> None:
    raise _Terminated(128 + signum)


@contextlib.contextmanager
def _sigterm_unwinds() -> Iterator[None]:
    """Turn SIGTERM into :class:`_Terminated` while a build runs.

    Only where SIGTERM has its default action (which kills without running ``finally``) and
    only in the main thread (the one Python runs handlers in); a handler the program set stays.
    """
    if (threading.current_thread() is not threading.main_thread()
            or signal.getsignal(signal.SIGTERM) != signal.SIG_DFL):  # fmt: skip
        yield
        return
    signal.signal(signal.SIGTERM, _raise_terminated)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)


def run_compiler(cc: str, args: Sequence[str], cwd: Path, what: str) -> str:
    """Run compiler ``cc`` (a command line, e.g. ``"ccache gcc"``) with ``args`` in ``cwd``.

    SIGTERM and SIGINT while it runs kill the compiler's whole process group and unwind the
    caller (SIGTERM as ``SystemExit(143)``), so its temporaries are removed.

    Returns
    -------
    str
        The compiler's standard output.

    Raises
    ------
    CompilerError
        The compiler cannot be started, or it rejected ``what`` (the message holds its first
        error line; ``exc.stderr`` its whole output).
    """
    cmd = [*shlex.split(cc), *args]
    try:
        with _sigterm_unwinds():
            proc = _run_compiler(cmd, cwd)
    except OSError as exc:
        raise CompilerError(f"cannot run C compiler {cc!r}: {exc}") from exc
    if proc.returncode != 0:
        err = CompilerError(f"C compiler {cc!r} rejected {what}: {_first_error_line(proc.stderr)}")
        err.stderr = proc.stderr  # type: ignore[attr-defined]
        raise err
    if proc.stderr.strip():
        log.debug("compiler warnings for %s:\n%s", what, proc.stderr)
    return proc.stdout


def write_sources(files: Mapping[str, str], workdir: str | os.PathLike[str]) -> Path:
    """Write ``files`` (plain name -> text) into ``workdir`` (created) for a compiler run."""
    work = Path(workdir)
    work.mkdir(parents=True, exist_ok=True)
    for fname, text in files.items():
        (work / fname).write_text(text)
    return work


# -- the verified cache -------------------------------------------------------------------------

_FIX = "set DARCGEN_CACHE to a directory you own that only you can write"
#: The file beside the library, in each entry, that holds its digest.
_DIGEST_FILE = "sha256"
#: Temporaries older than this are left by a build killed with SIGKILL and are swept away.
_STALE_SECONDS = 3600.0
#: Opened without following a symlink, and without blocking on a planted FIFO.
_OPEN_FLAGS = os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC


class _BadEntry(Exception):
    """Why a cache entry must not be loaded (it is discarded and rebuilt)."""


def _unsafe(st: os.stat_result, kind: Callable[[int], bool], what: str) -> str | None:
    """Why a cache directory or file with status ``st`` must not be trusted, or None.

    Anyone who can write it (another user, a group) could make this process run their code.
    """
    if stat.S_ISLNK(st.st_mode):
        return "is a symlink"
    if not kind(st.st_mode):
        return f"is not a {what}"
    if st.st_uid != os.geteuid():
        return f"is owned by uid {st.st_uid}, not by you (uid {os.geteuid()})"
    if st.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
        return f"is group or world writable (mode {stat.S_IMODE(st.st_mode):04o})"
    return None


def _private_dir(root: Path) -> Path:
    """Create the cache directory ``root`` with mode 0700, or check that an existing one is
    private; one that is not is refused, not repaired (its contents cannot be trusted)."""
    try:
        root.parent.mkdir(parents=True, exist_ok=True)
        with contextlib.suppress(FileExistsError):
            os.mkdir(root, 0o700)
        st = os.lstat(root)
    except OSError as exc:
        raise CompilerError(f"cannot create the cache directory {root} ({exc.strerror}): "
                            f"{_FIX}") from exc  # fmt: skip
    why = _unsafe(st, stat.S_ISDIR, "directory")
    if why:
        raise CompilerError(f"cache directory {root} {why}: {_FIX}")
    return root


def _digest(entry: str, data: bytes) -> bytes:
    """The digest of a library's bytes, bound to its entry so an entry cannot be swapped in for
    another design's."""
    return hashlib.sha256(entry.encode() + b"\0" + data).hexdigest().encode()


def _read_private(name: str, dir_fd: int) -> tuple[int, bytes]:
    """Open ``name`` in the directory ``dir_fd`` as a private regular file: (descriptor, bytes)."""
    try:
        fd = os.open(name, _OPEN_FLAGS, dir_fd=dir_fd)
    except OSError as exc:
        raise _BadEntry(f"{name}: {exc.strerror}") from exc
    try:
        why = _unsafe(os.fstat(fd), stat.S_ISREG, "regular file")
        if why:
            raise _BadEntry(f"{name} {why}")
        chunks = []
        while chunk := os.read(fd, 1 << 20):
            chunks.append(chunk)
    except BaseException:
        os.close(fd)
        raise
    return fd, b"".join(chunks)


def _verified(entry: Path, lib: str) -> int:
    """A descriptor of the library of ``entry`` whose bytes match the entry's digest.

    Every check is made on descriptors opened without following symlinks, so the file checked
    is the file whose descriptor is returned.
    """
    try:
        dir_fd = os.open(entry, _OPEN_FLAGS | os.O_DIRECTORY)
    except OSError as exc:  # a symlink, a plain file, ...
        raise _BadEntry(f"not a directory ({exc.strerror})") from exc
    try:
        why = _unsafe(os.fstat(dir_fd), stat.S_ISDIR, "directory")
        if why:
            raise _BadEntry(why)
        fd, data = _read_private(lib, dir_fd)
        try:
            digest_fd, recorded = _read_private(_DIGEST_FILE, dir_fd)
            os.close(digest_fd)
            if not hmac.compare_digest(recorded.strip(), _digest(entry.name, data)):
                raise _BadEntry(f"{lib} does not match its digest")
        except BaseException:
            os.close(fd)
            raise
    finally:
        os.close(dir_fd)
    return fd


def _open_entry(entry: Path, lib: str) -> bool:
    """Whether ``entry`` holds a good library; a bad entry is discarded (so a corrupt or
    planted entry heals on the rebuild)."""
    if not os.path.lexists(entry):
        return False
    try:
        os.close(_verified(entry, lib))
        return True
    except _BadEntry as exc:
        log.warning("cache entry %s is discarded and rebuilt: %s", entry, exc)
    trash = entry.with_name(f".trash-{secrets.token_hex(8)}")
    try:
        os.rename(entry, trash)  # one atomic step: no reader sees a half-deleted entry
    except FileNotFoundError:
        return False
    except OSError as exc:
        raise CompilerError(f"cannot remove the bad cache entry {entry} ({exc.strerror}): "
                            f"{_FIX}") from exc  # fmt: skip
    _remove(trash)
    return False


def _remove(path: Path) -> None:
    if stat.S_ISDIR(os.lstat(path).st_mode):
        shutil.rmtree(path, ignore_errors=True)
    else:
        os.unlink(path)


def _sweep(root: Path) -> None:
    """Remove the temporaries of builds killed with SIGKILL (the only exit without cleanup)."""
    now = time.time()
    for path in root.iterdir():
        if path.name.startswith((".build-", ".trash-")):
            with contextlib.suppress(OSError):
                if now - path.lstat().st_mtime > _STALE_SECONDS:
                    _remove(path)


def _fsync(path: Path, flags: int = os.O_RDONLY) -> None:
    fd = os.open(path, flags)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _build(files: Mapping[str, str], name: str, cc: str, flags: Sequence[str], entry: Path,
           lib: str) -> None:  # fmt: skip
    """Compile into a private temporary directory beside ``entry`` and rename it into place.

    The temporary directory is removed on every exit, SIGTERM and Ctrl-C included.  Two
    builders of one entry are safe: the rename of a directory onto a complete entry fails, and
    the loser loads the winner's entry.
    """
    root = entry.parent
    _sweep(root)
    with _sigterm_unwinds():
        build = Path(tempfile.mkdtemp(prefix=".build-", dir=root))
        try:
            staged = build / "entry"
            staged.mkdir(mode=0o700)
            c_files = sorted(f for f in files if f.endswith(".c"))
            out = os.path.join("..", staged.name, lib)
            run_compiler(cc, [*flags, "-fPIC", "-shared", "-o", out, *c_files, "-lm"],
                         write_sources(files, build / "src"), name)  # fmt: skip
            if not (staged / lib).is_file():
                raise CompilerError(f"C compiler {cc!r} wrote no library for {name}")
            os.chmod(staged / lib, 0o700)
            _fsync(staged / lib)
            fd = os.open(staged / _DIGEST_FILE, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
            try:
                os.write(fd, _digest(entry.name, (staged / lib).read_bytes()) + b"\n")
                os.fsync(fd)
            finally:
                os.close(fd)
            _fsync(staged)
            for _ in range(3):
                with contextlib.suppress(OSError):  # a concurrent builder's entry is there
                    os.rename(staged, entry)
                if _open_entry(entry, lib):
                    _fsync(root)
                    return
            raise CompilerError(f"cannot install the cache entry {entry}: {_FIX}")
        finally:
            shutil.rmtree(build, ignore_errors=True)


def compile_shared(
    sources: Mapping[str, str] | Iterable[str | os.PathLike[str]],
    name: str,
    cc: str | None = None,
    flags: Sequence[str] = DEFAULT_FLAGS,
    float_build: bool = False,
    *,
    cache: str | os.PathLike[str] | None = None,
) -> Path:
    """Compile C sources into a shared library in the content-addressed cache.

    The entry's name carries the sha256 of everything that determines the library's bytes
    (source names and texts, compiler identity, flags, float build), so a cache hit needs no
    compiler and a changed design can never load a stale library.  The entry is a directory
    holding the library and the digest of its bytes; an entry that is not a private directory,
    holds a symlink or a file of someone else's, or whose library does not match its digest is
    discarded and rebuilt.  Load the library with :func:`load_shared`, which checks it again.

    Parameters
    ----------
    sources
        ``{filename: text}`` (headers included so that ``#include "name.h"`` resolves), or paths
        to the files.  Every ``.c`` file is compiled; other files are only made available.
    name
        Library base name (``<name>-<hash>/<name>.so``).
    cc
        Compiler command; default :func:`find_compiler`.
    flags
        Compiler flags; ``-fPIC -shared -o <out> ... -lm`` are always added.
    float_build
        Define ``DARCGEN_FLOAT`` so the code is built with ``float`` as its real type.
    cache
        Cache directory; default :func:`cache_dir`.  It must be owned by the user and writable
        by nobody else; it is created with mode 0700.

    Returns
    -------
    pathlib.Path
        The shared library.

    Raises
    ------
    CompilerError
        No compiler, unreadable sources, the compiler rejected the code (the message holds the
        compiler's first error line; ``exc.stderr`` holds its whole output), or a cache
        directory that is a symlink, someone else's, or writable by others.
    """
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", name):
        raise CompilerError(f"library name {name!r} must be a C identifier")
    files = read_sources(sources)
    cc = cc or find_compiler()
    if cc is None:
        raise CompilerError("no C compiler found: set CC or install gcc or clang")
    all_flags = [*flags, *([f"-D{FLOAT_MACRO}=1"] if float_build else [])]

    digest = hashlib.sha256()
    for part in (_CACHE_VERSION, name, _compiler_identity(cc), "\0".join(all_flags), sys.platform):
        digest.update(part.encode())
        digest.update(b"\0\1")
    for fname in sorted(files):
        digest.update(fname.encode() + b"\0" + files[fname].encode() + b"\0\1")
    root = _private_dir(Path(cache) if cache is not None else cache_dir())
    entry = root / f"{name}-{digest.hexdigest()[:32]}"
    lib = name + _lib_suffix()
    if not _open_entry(entry, lib):
        _build(files, name, cc, all_flags, entry, lib)
    return entry / lib


def load_shared(library: str | os.PathLike[str]) -> ctypes.CDLL:
    """Load a library of the cache (from :func:`compile_shared`) after checking it once more.

    The check runs on a descriptor that stays open until the library is loaded, and the loaded
    path must still name that file, so nothing swapped in after the check runs (only someone
    who can already write the private cache directory could try).

    Parameters
    ----------
    library
        The path :func:`compile_shared` returned.

    Returns
    -------
    ctypes.CDLL
        The loaded library.

    Raises
    ------
    CompilerError
        The entry fails its check (it changed after it was built: build it again), or the
        library cannot be loaded.
    """
    path = Path(library)
    try:
        fd = _verified(path.parent, path.name)
    except _BadEntry as exc:
        raise CompilerError(f"cache entry {path.parent} fails its check ({exc}): build it "
                            "again") from exc  # fmt: skip
    try:
        try:
            loaded = ctypes.CDLL(str(path))
        except OSError as exc:
            raise CompilerError(f"cannot load the compiled library {path}: {exc}") from exc
        checked = os.fstat(fd)
        try:
            now = os.stat(path)
        except OSError:
            now = None
        if now is None or (checked.st_dev, checked.st_ino) != (now.st_dev, now.st_ino):
            raise CompilerError(f"cache entry {path.parent} changed while it was loaded: {_FIX}")
    finally:
        os.close(fd)
    return loaded

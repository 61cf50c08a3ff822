"""The one way darcgen runs a C compiler: discovery, the flags of every build, the cache.

Three kinds of build exist (a shared library for ctypes, a standalone driver executable, a
Cortex-M4F object file); all of them go through :func:`run_compiler`, so a compiler that cannot
be started or rejects the code is reported the same way, and every flag set lives here.
Shared libraries land in a content-addressed cache (:func:`compile_shared`), so an unchanged
design is compiled once per machine and concurrent builds cannot corrupt it.
"""

from __future__ import annotations

import hashlib
import logging
import os
import re
import shlex
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path

from ..exceptions import CompilerError

__all__ = [
    "ARM_FLAGS",
    "DEFAULT_FLAGS",
    "FLOAT_FLAGS",
    "SANITIZE_FLAGS",
    "STRICT_FLAGS",
    "cache_dir",
    "compile_shared",
    "find_compiler",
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
#: The Cortex-M4F cross build of a float design (single-precision FPU, stack usage per function).
ARM_FLAGS: tuple[str, ...] = (
    "-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard", "-O2",
    "-fstack-usage", "-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Werror",
    "-Wdouble-promotion",
)  # fmt: skip

#: Macro defined for a float build (``float_build=True``).  Generated code and the harness
#: select ``float`` as their real type when it is set.
FLOAT_MACRO = "DARCGEN_FLOAT"

#: Bumped whenever the cache layout or the harness changes meaning, to invalidate old entries.
_CACHE_VERSION = "1"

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
    lines = [ln.strip() for ln in stderr.splitlines() if ln.strip()]
    for ln in lines:
        if "error" in ln.lower():
            return ln
    return lines[0] if lines else "(no diagnostic output)"


def _lib_suffix() -> str:
    if sys.platform == "darwin":
        return ".dylib"
    if sys.platform.startswith("win"):
        return ".dll"
    return ".so"


def _run_compiler(cmd: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    """The one place a compiler process is started (tests patch it to prove cache hits)."""
    return subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, check=False)


def run_compiler(cc: str, args: Sequence[str], cwd: Path, what: str) -> str:
    """Run compiler ``cc`` (a command line, e.g. ``"ccache gcc"``) with ``args`` in ``cwd``.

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

    The library's file name carries the sha256 of everything that determines its bytes (source
    names and texts, compiler identity, flags, float build), so a cache hit needs no compiler and
    a changed design can never load a stale library.  The compiler writes into a private
    temporary directory and the result is moved into place with :func:`os.replace`, so readers
    and concurrent builders only ever see complete libraries.

    Parameters
    ----------
    sources
        ``{filename: text}`` (headers included so that ``#include "name.h"`` resolves), or paths
        to the files.  Every ``.c`` file is compiled; other files are only made available.
    name
        Library base name (``<name>-<hash>.so``).
    cc
        Compiler command; default :func:`find_compiler`.
    flags
        Compiler flags; ``-fPIC -shared -o <out> ... -lm`` are always added.
    float_build
        Define ``DARCGEN_FLOAT`` so the code is built with ``float`` as its real type.
    cache
        Cache directory; default :func:`cache_dir`.

    Returns
    -------
    pathlib.Path
        The shared library.

    Raises
    ------
    CompilerError
        No compiler, unreadable sources, or the compiler rejected the code (the message holds the
        compiler's first error line; ``exc.stderr`` holds its whole output).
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
    root = Path(cache) if cache is not None else cache_dir()
    target = root / f"{name}-{digest.hexdigest()[:32]}{_lib_suffix()}"
    if target.exists():
        return target

    root.mkdir(parents=True, exist_ok=True)
    build = Path(tempfile.mkdtemp(prefix=f".build-{name}-", dir=root))
    try:
        write_sources(files, build)
        out = build / f"out{_lib_suffix()}"
        c_files = sorted(f for f in files if f.endswith(".c"))
        run_compiler(cc, [*all_flags, "-fPIC", "-shared", "-o", out.name, *c_files, "-lm"],
                     build, name)  # fmt: skip
        if not out.exists():
            raise CompilerError(f"C compiler {cc!r} wrote no library for {name}")
        os.replace(out, target)
    finally:
        shutil.rmtree(build, ignore_errors=True)
    return target



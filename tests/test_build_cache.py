"""The compiled-library cache trusts nothing it finds (darcgen.build.compiler): a planted,
symlinked, truncated or random entry is never loaded and is rebuilt; a cache directory others
can write is refused in one line; an interrupted build leaves no compiler and no temporaries;
concurrent builders of one entry both succeed and leave one entry."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from darcgen.build import compiler
from darcgen.build.compiler import compile_shared, load_shared
from darcgen.build.ctypes_controller import CController
from darcgen.exceptions import CompilerError
from darcgen.shape import Shape

HELLO = {"hello.c": "int hello_answer(void) { return 42; }\n"}
ROOT = Path(__file__).resolve().parent.parent


def _planted(tmp_path: Path, marker: Path) -> bytes:
    """A library that answers like HELLO but whose constructor writes ``marker`` when loaded."""
    src = tmp_path / "planted.c"
    src.write_text(textwrap.dedent(f"""\
        #include <stdio.h>
        __attribute__((constructor)) static void plant(void)
        {{
            FILE *f = fopen("{marker}", "w");
            if (f) fclose(f);
        }}
        int hello_answer(void) {{ return 42; }}
        """))  # fmt: skip
    out = tmp_path / "planted.so"
    subprocess.run([compiler.find_compiler() or "cc", "-shared", "-fPIC", "-o", str(out), str(src)],
                   check=True)  # fmt: skip
    return out.read_bytes()


def _entry_files(cache: Path) -> list[str]:
    """Every name in the cache, one level into each entry."""
    names = []
    for path in sorted(cache.iterdir()):
        names.append(path.name)
        if path.is_dir() and not path.is_symlink():
            names += [f"{path.name}/{p.name}" for p in sorted(path.iterdir())]
    return names


def _load(cache: Path):
    """HELLO from the cache, the way CController.from_sources gets a library."""
    return load_shared(compile_shared(HELLO, "hello", cache=cache))


def _no_compiler(cmd, cwd):
    raise AssertionError("the compiler must not run on a cache hit")


# -- entries that must not be loaded ----------------------------------------------------------


def test_planted_library_is_not_loaded_and_is_rebuilt(tmp_path, requires_cc):
    cache, marker = tmp_path / "cache", tmp_path / "planted-ran"
    lib = compile_shared(HELLO, "hello", cache=cache)
    good = lib.read_bytes()
    lib.write_bytes(_planted(tmp_path, marker))  # the digest beside it is now wrong
    loaded = _load(cache)
    assert loaded.hello_answer() == 42 and not marker.exists()
    assert lib.read_bytes() == good  # rebuilt in place
    assert _entry_files(cache) == [lib.parent.name, f"{lib.parent.name}/{lib.name}",
                                   f"{lib.parent.name}/sha256"]  # fmt: skip


def test_planted_library_with_an_unbound_digest_is_not_loaded(tmp_path, requires_cc):
    """A sidecar holding the plain sha256 of the planted bytes does not pass: the digest is
    bound to the entry it belongs to."""
    import hashlib

    cache, marker = tmp_path / "cache", tmp_path / "planted-ran"
    lib = compile_shared(HELLO, "hello", cache=cache)
    planted = _planted(tmp_path, marker)
    lib.write_bytes(planted)
    (lib.parent / "sha256").write_text(hashlib.sha256(planted).hexdigest() + "\n")
    assert _load(cache).hello_answer() == 42
    assert not marker.exists()


@pytest.mark.parametrize("where", ["entry", "library"])
def test_symlinked_entry_is_not_loaded_and_is_rebuilt(tmp_path, where, requires_cc):
    """A symlink to a library with a correct digest is still refused: only the link was
    planted, and its target could change after the check."""
    cache, marker = tmp_path / "cache", tmp_path / "planted-ran"
    lib = compile_shared(HELLO, "hello", cache=cache)
    entry = lib.parent
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir(mode=0o700)
    planted = _planted(tmp_path, marker)
    (elsewhere / lib.name).write_bytes(planted)
    (elsewhere / "sha256").write_bytes(compiler._digest(entry.name, planted))
    if where == "entry":
        for path in entry.iterdir():
            path.unlink()
        entry.rmdir()
        entry.symlink_to(elsewhere)
    else:
        lib.unlink()
        lib.symlink_to(elsewhere / lib.name)
        (entry / "sha256").write_bytes(compiler._digest(entry.name, planted))
    assert _load(cache).hello_answer() == 42
    assert not marker.exists()
    assert not entry.is_symlink() and not lib.is_symlink() and lib.is_file()
    assert (elsewhere / lib.name).read_bytes() == planted  # the link's target is not touched


@pytest.mark.parametrize("damage", ["truncated", "random", "empty", "fifo", "no digest",
                                    "world writable", "plain file"])  # fmt: skip
def test_damaged_entry_heals(tmp_path, monkeypatch, damage, requires_cc):
    cache = tmp_path / "cache"
    lib = compile_shared(HELLO, "hello", cache=cache)
    good = lib.read_bytes()
    if damage == "truncated":
        lib.write_bytes(good[: len(good) // 2])
    elif damage == "random":
        lib.write_bytes(os.urandom(len(good)))
    elif damage == "empty":
        lib.write_bytes(b"")
    elif damage == "fifo":  # opening it for reading must not block
        lib.unlink()
        os.mkfifo(lib)
    elif damage == "no digest":
        (lib.parent / "sha256").unlink()
    elif damage == "world writable":
        lib.chmod(0o666)
    else:
        for path in lib.parent.iterdir():
            path.unlink()
        lib.parent.rmdir()
        lib.parent.write_bytes(good)
    assert _load(cache).hello_answer() == 42
    assert lib.read_bytes() == good and (lib.stat().st_mode & 0o077) == 0
    assert [p.name for p in cache.iterdir()] == [lib.parent.name]  # nothing else left
    monkeypatch.setattr(compiler, "_run_compiler", _no_compiler)
    assert compile_shared(HELLO, "hello", cache=cache) == lib  # healed: a plain hit again


def test_an_entry_changed_after_its_build_is_not_loaded(tmp_path, requires_cc):
    """load_shared checks again: an entry tampered with between build and load is refused."""
    marker = tmp_path / "planted-ran"
    lib = compile_shared(HELLO, "hello", cache=tmp_path / "cache")
    lib.write_bytes(_planted(tmp_path, marker))
    with pytest.raises(CompilerError, match=r"fails its check \(hello.so does not match its "
                       r"digest\): build it again") as info:  # fmt: skip
        load_shared(lib)
    assert not marker.exists() and "\n" not in str(info.value)


def test_a_library_that_cannot_be_loaded_is_one_compiler_error(tmp_path):
    junk = tmp_path / "junk.so"
    junk.write_bytes(os.urandom(256))
    with pytest.raises(CompilerError, match="cannot load the library") as info:
        CController(junk, Shape(2, 1, 1), "fk")
    assert "None" not in str(info.value) and "\n" not in str(info.value)


# -- the cache directory ----------------------------------------------------------------------


def test_cache_directory_is_created_private(tmp_path, requires_cc):
    cache = tmp_path / "a" / "cache"
    compile_shared(HELLO, "hello", cache=cache)
    assert (cache.stat().st_mode & 0o777) == 0o700


@pytest.mark.parametrize("problem", ["world writable", "group writable", "symlink",
                                     "someone else's", "a file"])  # fmt: skip
def test_unsafe_cache_directory_is_refused_in_one_line(tmp_path, monkeypatch, problem):
    cache = tmp_path / "cache"
    cache.mkdir(mode=0o700)
    rule = {"world writable": "group or world writable", "group writable": "group or world",
            "symlink": "is a symlink", "someone else's": "is owned by uid",
            "a file": "is not a directory"}[problem]  # fmt: skip
    if problem == "world writable":
        cache.chmod(0o777)
    elif problem == "group writable":
        cache.chmod(0o770)
    elif problem == "symlink":
        link = tmp_path / "link"
        link.symlink_to(cache)
        cache = link
    elif problem == "someone else's":
        uid = os.geteuid()
        monkeypatch.setattr(compiler.os, "geteuid", lambda: uid + 1)
    else:
        cache.rmdir()
        cache.write_text("")
    monkeypatch.setattr(compiler, "_run_compiler", _no_compiler)
    before = _entry_files(tmp_path)
    with pytest.raises(CompilerError) as info:
        compile_shared(HELLO, "hello", cc="cc", cache=cache)
    message = str(info.value)
    assert rule in message and "set DARCGEN_CACHE to a directory you own" in message
    assert "\n" not in message and str(cache) in message
    assert _entry_files(tmp_path) == before  # nothing written


def test_default_cache_is_refused_too(tmp_path, monkeypatch):
    cache = tmp_path / "shared"
    cache.mkdir(mode=0o700)
    cache.chmod(0o777)
    monkeypatch.setenv("DARCGEN_CACHE", str(cache))
    with pytest.raises(
        CompilerError, match=r"group or world writable \(mode 0777\): set DARCGEN_CACHE"
    ):
        compile_shared(HELLO, "hello", cc="cc")


# -- interrupted and concurrent builds --------------------------------------------------------


def _busy_source(functions: int) -> str:
    """C source that keeps the compiler busy at -O2, longer the more ``functions``."""
    return (
        "".join(
            f"double big_{i}(double x) {{ double s = 0; for (int j = 0; j < {i % 7 + 3}; j++) "
            f"s += x * j / (1.0 + s * s + {i}.0); return s; }}\n"
            for i in range(functions)
        )
        + "int big_answer(void) { return 42; }\n"
    )


_BUILDER = """
import sys, time
from pathlib import Path
from darcgen.build import compiler
compiles, real = [], compiler._run_compiler
compiler._run_compiler = lambda cmd, cwd: compiles.append(cwd) or real(cmd, cwd)
go = Path(sys.argv[3])
while not go.exists():
    time.sleep(0.005)
path = compiler.compile_shared({"big.c": Path(sys.argv[1]).read_text()}, "big", cache=sys.argv[2])
lib = compiler.load_shared(path)
print(lib.big_answer(), len(compiles))
"""


def _start(tmp_path: Path, cache: Path, go: Path, functions: int) -> subprocess.Popen[str]:
    src = tmp_path / "big.c"
    src.write_text(_busy_source(functions))
    return subprocess.Popen([sys.executable, "-c", _BUILDER, str(src), str(cache), str(go)],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)  # fmt: skip


def _processes_in(directory: Path) -> list[int]:
    """Processes whose working directory is inside ``directory`` (the compiler and its cc1)."""
    found = []
    for proc in Path("/proc").iterdir():
        if proc.name.isdigit():
            try:
                cwd = os.readlink(proc / "cwd")
            except OSError:
                continue
            if cwd.startswith(str(directory) + os.sep):
                found.append(int(proc.name))
    return found


def _alive(pids: list[int]) -> list[int]:
    """Those of ``pids`` still running (not gone, not a zombie waiting to be reaped)."""
    alive = []
    for pid in pids:
        try:
            state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if state != "Z":
            alive.append(pid)
    return alive


@pytest.mark.skipif(not Path("/proc/self/cwd").exists(), reason="needs /proc (Linux)")
@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_signal_during_compile_leaves_no_compiler_and_no_temporaries(tmp_path, signum,
                                                                     requires_cc):  # fmt: skip
    cache, go = tmp_path / "cache", tmp_path / "go"
    go.touch()
    proc = _start(tmp_path, cache, go, 6000)  # killed long before it ends
    deadline = time.monotonic() + 60
    while len(_processes_in(cache)) < 2:  # the driver and cc1 are at work in .build-*/src
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.01)
    assert [p.name for p in cache.iterdir() if p.name.startswith(".build-")]
    compiling = _processes_in(cache)
    proc.send_signal(signum)
    proc.wait(timeout=30)
    deadline = time.monotonic() + 1  # SIGKILLed before the builder exited: only reaping is left
    while (_processes_in(cache) or _alive(compiling)) and time.monotonic() < deadline:
        time.sleep(0.02)
    assert _processes_in(cache) == [] and _alive(compiling) == []
    # SIGTERM unwinds as SystemExit(143); Ctrl-C as KeyboardInterrupt, re-raised as the signal
    assert proc.returncode == (128 + signum if signum == signal.SIGTERM else -signum)
    assert list(cache.iterdir()) == []


@pytest.mark.skipif(not hasattr(os, "fork"), reason="needs POSIX processes")
def test_two_processes_build_one_entry(tmp_path, requires_cc):
    cache, go = tmp_path / "cache", tmp_path / "go"
    procs = [_start(tmp_path, cache, go, 200) for _ in range(2)]  # a second or so each
    time.sleep(0.5)  # both are waiting for the start signal
    go.touch()
    results = [p.communicate(timeout=120) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], results
    assert [out.split() for out, _ in results] == [["42", "1"], ["42", "1"]]  # both compiled
    (entry,) = cache.iterdir()
    assert sorted(p.name for p in entry.iterdir()) == ["big.so", "sha256"]


def test_the_loser_of_a_build_race_loads_the_winners_entry(tmp_path, monkeypatch, requires_cc):
    """Deterministic version of the race: a competitor installs the entry while we compile."""
    cache, calls = tmp_path / "cache", []
    real = compiler._run_compiler

    def racing(cmd, cwd):
        calls.append(cwd)
        if len(calls) == 1:
            winner.append(compile_shared(HELLO, "hello", cache=cache))  # installs first
        return real(cmd, cwd)

    winner: list[Path] = []
    monkeypatch.setattr(compiler, "_run_compiler", racing)
    assert _load(cache).hello_answer() == 42
    assert len(calls) == 2 and winner
    assert _entry_files(cache) == [winner[0].parent.name, f"{winner[0].parent.name}/hello.so",
                                   f"{winner[0].parent.name}/sha256"]  # fmt: skip


def test_stale_temporaries_of_a_killed_build_are_swept(tmp_path, requires_cc):
    cache = tmp_path / "cache"
    cache.mkdir(mode=0o700)
    old, fresh = cache / ".build-old", cache / ".build-fresh"
    for path in (old, fresh):
        path.mkdir()
        (path / "x.c").write_text("int x;\n")
    then = time.time() - 2 * compiler._STALE_SECONDS
    os.utime(old, (then, then))
    lib = compile_shared(HELLO, "hello", cache=cache)
    assert sorted(p.name for p in cache.iterdir()) == sorted([".build-fresh", lib.parent.name])

"""One output transaction (darcgen.emit.output.write_tree): all files or none, whatever happens.

Modes and the umask, read-only targets, ``--out`` symbolic links, concurrent writers (the lock),
a signal during the swap, a failed write, the exchange-free fallback, and every command's
files going through it (the VCM study's figures and report included).
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
import threading
import time
from pathlib import Path

import pytest

from darcgen.cli import main
from darcgen.emit import output
from darcgen.exceptions import OutputError
from darcgen.study import report

SET_A = {"a.txt": "first\n", "b.png": b"\x89PNG-1"}
SET_B = {"a.txt": "second\n", "b.png": b"\x89PNG-2"}
OWNED = ["a.txt", "b.png"]


def litter(parent: Path, keep: set[str]) -> list[str]:
    """Whatever is in ``parent`` besides ``keep``: temporaries, old sets, lock files."""
    return sorted(set(os.listdir(parent)) - keep)


def contents(out: Path) -> dict[str, bytes]:
    return {name: (out / name).read_bytes() for name in sorted(os.listdir(out))}


def as_bytes(files: dict[str, str | bytes]) -> dict[str, bytes]:
    return {k: v.encode() if isinstance(v, str) else v for k, v in sorted(files.items())}


@pytest.fixture
def umask_027():
    previous = os.umask(0o027)
    yield 0o027
    os.umask(previous)


def test_new_files_and_directory_honour_the_umask(tmp_path: Path, umask_027: int) -> None:
    out = tmp_path / "o"
    output.write_tree(SET_A, out, OWNED)
    assert oct(out.stat().st_mode & 0o777) == oct(0o777 & ~umask_027)
    for name in OWNED:  # text and bytes (a PNG) alike: 0640, not 0600
        assert oct((out / name).stat().st_mode & 0o777) == oct(0o666 & ~umask_027)


def test_a_replaced_directory_keeps_its_mode(tmp_path: Path) -> None:
    out = tmp_path / "o"
    output.write_tree(SET_A, out, OWNED)
    out.chmod(0o555)
    try:
        output.write_tree(SET_B, out, OWNED)
        assert oct(out.stat().st_mode & 0o777) == "0o555"  # not 0755
        assert contents(out) == as_bytes(SET_B)
        assert litter(tmp_path, {"o"}) == []
    finally:
        out.chmod(0o755)


def test_a_symlinked_out_is_written_through(tmp_path: Path) -> None:
    real = tmp_path / "real"
    output.write_tree(SET_A, real, OWNED)
    link = tmp_path / "link"
    link.symlink_to("real")
    output.write_tree(SET_B, link, OWNED)
    assert link.is_symlink() and os.readlink(link) == "real"  # the link is kept
    assert real.is_dir() and not real.is_symlink()
    assert contents(real) == as_bytes(SET_B)
    assert litter(tmp_path, {"real", "link"}) == []  # no .link.old-* left
    dangling = tmp_path / "dangling"
    dangling.symlink_to(tmp_path / "made" / "here")
    output.write_tree(SET_A, dangling, OWNED)
    assert contents(tmp_path / "made" / "here") == as_bytes(SET_A) and dangling.is_symlink()


def test_a_failed_write_leaves_the_old_set_and_no_litter(tmp_path: Path, monkeypatch) -> None:
    out = tmp_path / "o"
    output.write_tree(SET_A, out, OWNED)
    calls = []

    def full_disk(path: Path, data: str | bytes) -> None:
        calls.append(path)
        if len(calls) == 2:
            raise OSError(28, "No space left on device")
        path.write_bytes(data if isinstance(data, bytes) else data.encode())

    monkeypatch.setattr(output, "_put", full_disk)
    with pytest.raises(OutputError, match="cannot write to .*o: No space left on device"):
        output.write_tree(SET_B, out, OWNED)
    assert contents(out) == as_bytes(SET_A) and litter(tmp_path, {"o"}) == []


def test_without_an_atomic_exchange_the_fallback_swaps_whole_sets(tmp_path: Path,
                                                                  monkeypatch) -> None:  # fmt: skip
    monkeypatch.setattr(output, "_exchange", lambda a, b: False)
    out = tmp_path / "o"
    output.write_tree(SET_A, out, OWNED)
    output.write_tree(SET_B, out, OWNED)
    assert contents(out) == as_bytes(SET_B) and litter(tmp_path, {"o"}) == []


def test_a_failed_exchange_leaves_the_old_set(tmp_path: Path, monkeypatch) -> None:
    out = tmp_path / "o"
    output.write_tree(SET_A, out, OWNED)

    def broken(a: Path, b: Path) -> bool:
        raise OSError(5, "Input/output error")

    monkeypatch.setattr(output, "_exchange", broken)
    with pytest.raises(OutputError, match="Input/output error"):
        output.write_tree(SET_B, out, OWNED)
    assert contents(out) == as_bytes(SET_A) and litter(tmp_path, {"o"}) == []


def test_what_a_killed_writer_left_is_removed_by_the_next(tmp_path: Path) -> None:
    """SIGKILL, the one exit without cleanup, can leave a staging directory or a moved-aside old
    set (and a lock file); the next writer, holding the lock, removes them."""
    for name in (".o.new-k1l1ed", ".o.old-k1l1ed"):
        (tmp_path / name).mkdir()
        (tmp_path / name / "a.txt").write_text("half")
    (tmp_path / ".o.lock").write_text("")
    (tmp_path / ".other.new-x").mkdir()  # another target's: not touched
    output.write_tree(SET_A, tmp_path / "o", OWNED)
    assert litter(tmp_path, {"o"}) == [".other.new-x"]


def test_the_exchange_swaps_two_directories(tmp_path: Path) -> None:
    (tmp_path / "x").mkdir()
    (tmp_path / "x" / "1").write_text("x")
    (tmp_path / "y").mkdir()
    if not output._exchange(tmp_path / "x", tmp_path / "y"):
        pytest.skip("no renameat2(RENAME_EXCHANGE) here (the fallback is tested above)")
    assert os.listdir(tmp_path / "y") == ["1"] and os.listdir(tmp_path / "x") == []


def test_a_signal_during_the_transaction_is_delivered_after_it(tmp_path: Path,
                                                               monkeypatch) -> None:  # fmt: skip
    """SIGTERM while files are being staged: the new set lands whole, then the signal acts."""
    out = tmp_path / "o"
    output.write_tree(SET_A, out, OWNED)
    real_put = output._put

    def put_then_signal(path: Path, data: str | bytes) -> None:
        real_put(path, data)
        os.kill(os.getpid(), signal.SIGTERM)  # arrives in the middle of the transaction

    class Stopped(BaseException):
        pass

    def stop(signum: int, frame: object) -> None:
        raise Stopped

    monkeypatch.setattr(output, "_put", put_then_signal)
    previous = signal.signal(signal.SIGTERM, stop)
    try:
        with pytest.raises(Stopped):
            output.write_tree(SET_B, out, OWNED)
        assert signal.getsignal(signal.SIGTERM) is stop  # the program's handler is back
    finally:
        signal.signal(signal.SIGTERM, previous)
    assert contents(out) == as_bytes(SET_B) and litter(tmp_path, {"o"}) == []


def test_a_writer_waits_for_the_lock_holder(tmp_path: Path) -> None:
    out = tmp_path / "o"
    done = threading.Event()
    writer = threading.Thread(target=lambda: (output.write_tree(SET_A, out, OWNED), done.set()))
    with output._locked(out.absolute()):
        assert (tmp_path / ".o.lock").exists()
        writer.start()
        time.sleep(0.5)
        assert not done.is_set() and not out.exists()  # blocked on the lock
    writer.join(10)
    assert done.is_set() and contents(out) == as_bytes(SET_A)
    assert litter(tmp_path, {"o"}) == []  # the lock file is removed


def _writer(out: str, ident: int, rounds: int) -> None:
    for i in range(rounds):
        tag = f"{ident}-{i}"
        output.write_tree({"a.txt": tag, "b.png": tag.encode(), "c.txt": tag * 50}, out,
                          ["a.txt", "b.png", "c.txt"])  # fmt: skip


def _read_set(out: Path) -> tuple[bytes, bytes]:
    """a.txt and b.png of the one directory at ``out`` when it is opened."""
    fd = os.open(out, os.O_RDONLY | os.O_DIRECTORY)
    try:
        return tuple(_read_at(fd, name) for name in ("a.txt", "b.png"))  # type: ignore[return-value]
    finally:
        os.close(fd)


def _read_at(dir_fd: int, name: str) -> bytes:
    fd = os.open(name, os.O_RDONLY, dir_fd=dir_fd)
    try:
        return os.read(fd, 1 << 16)
    finally:
        os.close(fd)


def test_concurrent_writers_leave_one_complete_set_and_no_litter(tmp_path: Path) -> None:
    out = tmp_path / "o"
    ctx = multiprocessing.get_context("fork")
    writers = [ctx.Process(target=_writer, args=(str(out), ident, 25)) for ident in range(4)]
    for w in writers:
        w.start()
    seen = []
    while any(w.is_alive() for w in writers):  # a reader of one directory never sees a mix
        with contextlib.suppress(FileNotFoundError):  # no set yet
            seen.append(_read_set(out))
    for w in writers:
        w.join()
    assert [w.exitcode for w in writers] == [0, 0, 0, 0]
    tag = (out / "a.txt").read_text()
    assert contents(out) == {"a.txt": tag.encode(), "b.png": tag.encode(),
                             "c.txt": (tag * 50).encode()}  # fmt: skip
    assert tag.endswith("-24")  # the last round of one of the writers
    assert litter(tmp_path, {"o"}) == []
    assert seen and all(a == b for a, b in seen)


def test_another_designs_files_are_refused_as_such(tmp_path: Path) -> None:
    """darcgen wrote them, for another name: the refusal said 'files darcgen did not write'
    (README's CLI example, then its Python example, on one directory; the docs pass)."""
    output.write_tree({"vcm.py": "x = 1\n"}, tmp_path / "out")
    with pytest.raises(OutputError) as refused:
        output.write_tree({"vcm_k1.py": "x = 2\n"}, tmp_path / "out")
    assert "darcgen did not write" not in str(refused.value)
    assert "holds files this write does not replace (vcm.py;" in str(refused.value)


def test_check_writable_refuses_before_any_work(tmp_path: Path) -> None:
    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "notes.txt").write_text("mine")
    with pytest.raises(OutputError, match=r"holds files this write does not replace \(notes.txt;"):
        output.check_writable(busy, OWNED)
    (tmp_path / "file").write_text("x")
    with pytest.raises(OutputError, match="is not a directory"):
        output.check_writable(tmp_path / "file", OWNED)
    output.check_writable(tmp_path / "new" / "deeper", OWNED)  # creates nothing
    assert not (tmp_path / "new").exists()


def test_vcm_refuses_a_foreign_out_before_the_study(tmp_path: Path, monkeypatch,
                                                   capsys) -> None:  # fmt: skip
    from darcgen.study import vcm

    def study_ran() -> None:
        raise AssertionError("the study ran before its output was checked")

    monkeypatch.setattr(vcm.Study, "default", study_ran)
    (tmp_path / "notes.txt").write_text("mine")
    assert main(["vcm", "--out", str(tmp_path), "--samples", "1", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1 and "notes.txt" in err
    assert os.listdir(tmp_path) == ["notes.txt"]


def test_simulate_writes_json_and_png_together_or_neither(tmp_path: Path, monkeypatch,
                                                          capsys) -> None:  # fmt: skip
    """A PNG that cannot be written (a file size limit) leaves no JSON and no temporary
    behind, and a rerun succeeds."""
    case = Path(__file__).resolve().parents[1] / "examples" / "cases" / "stage.toml"
    out = tmp_path / "sim"
    real_put = output._put

    def too_big(path: Path, data: str | bytes) -> None:
        if path.suffix == ".png":
            raise OSError(27, "File too large")
        real_put(path, data)

    monkeypatch.setattr(output, "_put", too_big)
    assert main(["simulate", str(case), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: cannot write to") and err.count("\n") == 1
    assert os.listdir(tmp_path) == []
    monkeypatch.setattr(output, "_put", real_put)
    assert main(["simulate", str(case), "--out", str(out)]) == 0
    assert sorted(os.listdir(out)) == ["stage_simulation.json", "stage_simulation.npz",
                                     "stage_simulation.png"]
    assert os.listdir(tmp_path) == ["sim"]


def test_the_vcm_figures_are_rendered_in_memory() -> None:
    """report.figures draws every figure to bytes, so the study can write them with
    results.json and report.md in one transaction."""
    import control
    import numpy as np

    from darcgen.study.report import Trace

    t = np.linspace(0.0, 1e-2, 50)
    trace = Trace(t, np.sin(t), np.cos(t), t, t, t, np.ones((2, t.size)), 5e-3)
    sys = control.ss([[-1.0]], [[1.0]], [[1.0]], [[0.0]])
    names, files = report.figures(sys, sys, {"D-ARC k=1": trace}, ["a", "b"])
    assert list(names) == list(report.FIGURES)
    assert sorted(files) == sorted(map(report.figure_file, report.FIGURES)) == sorted(
        names.values())
    assert all(png.startswith(b"\x89PNG") for png in files.values())

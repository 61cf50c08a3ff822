"""SIGINT and SIGTERM during a command: workers and compilers stopped, no temporaries, the old
output set kept, one ``error:`` line and exit 130 / 143 (darcgen.cli.main,
darcgen.analysis.montecarlo); and Monte Carlo workers run the model the parent parsed.

Each command runs as a real process (``python -m darcgen``); its descendants are found by
scanning /proc, recorded while it runs, and must all be gone once it has exited.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from test_case import BASE, case_text

from darcgen.cases import load, runs
from darcgen.cli import main
from darcgen.study import report

pytestmark = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc")

COMPILERS = {"gcc", "cc", "clang", "cc1", "as", "ld", "collect2"}
VCM_OWNED = ["results.json", "report.md", *map(report.figure_file, report.FIGURES)]


def _stat(pid: int) -> tuple[str, str, int] | None:
    """(comm, state, ppid) of a process, None when there is none."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    comm = text[text.index("(") + 1 : text.rindex(")")]
    state, ppid = text[text.rindex(")") + 2 :].split()[:2]
    return comm, state, int(ppid)


def descendants(pid: int) -> dict[int, str]:
    """Every live descendant of ``pid``: pid -> command name."""
    table = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit() and (info := _stat(int(entry))) is not None:
            table[int(entry)] = info
    found, frontier = {}, [pid]
    while frontier:
        parent = frontier.pop()
        for child, (comm, _, ppid) in table.items():
            if ppid == parent and child not in found:
                found[child] = comm
                frontier.append(child)
    return found


def alive(pid: int) -> bool:
    info = _stat(pid)
    return info is not None and info[1] not in ("Z", "X")


def interrupt(args: list[str], ready: Callable[[dict[int, str], float], bool], signum: int,
              group: bool = False, env: dict[str, str] | None = None,
              ) -> tuple[int, str, dict[int, str]]:  # fmt: skip
    """Run ``darcgen args``; send ``signum`` (to its process group with ``group``, as a
    terminal's Ctrl-C does) once ``ready(descendants, seconds since start)``.

    Returns the exit status, stderr and every descendant seen while it ran.
    """
    proc = subprocess.Popen([sys.executable, "-m", "darcgen", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True,
                            env={**os.environ, **(env or {})})  # fmt: skip
    start, seen, sent = time.monotonic(), {}, False
    try:
        while proc.poll() is None and time.monotonic() - start < 400:
            kids = descendants(proc.pid)
            seen.update(kids)
            if ready(kids, time.monotonic() - start):
                (os.killpg if group else os.kill)(proc.pid, signum)
                sent = True
                break
            time.sleep(0.01)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert sent, f"the command ended before it was ready to be interrupted:\n{err}"
    return proc.returncode, err, seen


def assert_stopped(status: int, err: str, seen: dict[int, str], signum: int) -> None:
    """Exit 128 + signum, one ``error:`` line, and no descendant left running."""
    assert status == 128 + signum, err
    lines = [line for line in err.replace("\r", "\n").splitlines() if line.startswith("error")]
    assert lines == [f"error: interrupted by {signal.Signals(signum).name}; workers stopped, "
                     "temporaries removed, outputs as they were or complete"], err  # fmt: skip
    assert "Traceback" not in err
    deadline = time.monotonic() + 10
    while any(alive(pid) for pid in seen) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert [(pid, comm) for pid, comm in seen.items() if alive(pid)] == []


def workers_up(kids: dict[int, str], elapsed: float) -> bool:
    """Two pool workers (Python processes forked by the command) are running."""
    return sum(1 for comm in kids.values() if comm.startswith("python")) >= 2


def snapshot(out: Path) -> dict[str, bytes]:
    return {name: (out / name).read_bytes() for name in sorted(os.listdir(out))}


# -- montecarlo ---------------------------------------------------------------------------------


def _old_montecarlo_set(tmp_path: Path) -> tuple[str, Path, dict[str, bytes]]:
    case = tmp_path / "t.toml"
    case.write_text(BASE)
    out = tmp_path / "mc"
    assert main(["montecarlo", str(case), "--samples", "2", "--jobs", "1", "--out", str(out)]) == 0
    return str(case), out, snapshot(out)


@pytest.mark.parametrize(("signum", "group"), [(signal.SIGTERM, False), (signal.SIGINT, True)])
def test_montecarlo_interrupted_stops_its_workers_and_keeps_the_old_set(
        tmp_path: Path, signum: int, group: bool) -> None:  # fmt: skip
    case, out, before = _old_montecarlo_set(tmp_path)
    status, err, seen = interrupt(["montecarlo", case, "--samples", "100000", "--jobs", "2",
                                   "--out", str(out)], workers_up, signum, group)  # fmt: skip
    assert_stopped(status, err, seen, signum)
    assert sum(1 for comm in seen.values() if comm.startswith("python")) >= 2
    assert snapshot(out) == before
    assert sorted(os.listdir(tmp_path)) == ["mc", "t.toml"]  # no staging, lock or old set


def _fork_server_starting(kids: dict[int, str], elapsed: float) -> bool:
    """The pool's fork server has been started (its interpreter is still starting up)."""
    for pid in kids:
        try:
            if b"multiprocessing.forkserver" in Path(f"/proc/{pid}/cmdline").read_bytes():
                return True
        except OSError:
            continue
    return False


@pytest.mark.parametrize("trial", range(3))
def test_ctrl_c_while_the_fork_server_starts_is_one_error_line(tmp_path: Path, trial: int) -> None:
    """Python 3.14's default start method on Linux, forkserver (set here by a sitecustomize on
    PYTHONPATH, which also slows every new interpreter's start-up): a Ctrl-C sent to the group
    as the fork server starts met that new interpreter without the parent's handlers, and it
    printed a KeyboardInterrupt traceback (in 2 of these 3 trials before the pool started its
    processes with the signals blocked). Now: one error line, no process left."""
    site = tmp_path / "site"
    site.mkdir()
    (site / "sitecustomize.py").write_text(
        "import multiprocessing\nmultiprocessing.set_start_method('forkserver', force=True)\n")
    path = os.pathsep.join([str(site), *filter(None, [os.environ.get("PYTHONPATH")])])
    case, out, before = _old_montecarlo_set(tmp_path)
    status, err, seen = interrupt(["montecarlo", case, "--samples", "100000", "--jobs", "2",
                                   "--out", str(out)], _fork_server_starting, signal.SIGINT,
                                  group=True, env={"PYTHONPATH": path})  # fmt: skip
    assert_stopped(status, err, seen, signal.SIGINT)
    assert snapshot(out) == before


def test_an_edit_of_the_case_file_during_a_run_does_not_reach_the_workers(tmp_path: Path) -> None:
    """The workers build the model the parent parsed, not whatever the file says later."""
    path = tmp_path / "t.toml"
    path.write_text(BASE)
    model = load(path).build()
    serial, _, _ = runs.montecarlo(model, 4, 1)
    path.write_text(case_text({"gain = 5.0": "gain = 9.0"}))  # edited while the run starts
    pooled, _, _ = runs.montecarlo(model, 4, 2)
    assert pooled == serial
    edited, _, _ = runs.montecarlo(load(path).build(), 4, 1)
    assert edited != serial  # the edit would have changed the results


# -- tune ---------------------------------------------------------------------------------------


THIRD = Path(__file__).resolve().parent.parent / "examples" / "cases" / "tune_third_order.toml"


def test_tune_interrupted_stops_its_workers_and_leaves_a_state_that_resumes(
        tmp_path: Path) -> None:  # fmt: skip
    """Ctrl-C during a tune of two workers: no worker left, no temporary, and the state of the
    last whole generation, which --resume continues (the search's promise)."""
    out = tmp_path / "t3"
    state = out / "third_order_tune_state.pkl"

    def searching(kids: dict[int, str], elapsed: float) -> bool:
        return workers_up(kids, elapsed) and state.is_file()

    status, err, seen = interrupt(["tune", str(THIRD), "--out", str(out), "--jobs", "2",
                                   "--budget", "100000"], searching, signal.SIGINT, group=True)
    assert_stopped(status, err, seen, signal.SIGINT)
    assert sorted(os.listdir(out)) == [state.name]  # the state alone: no report, no .tmp
    assert main(["tune", str(THIRD), "--out", str(out), "--jobs", "1", "--budget", "1",
                 "--resume"]) in (0, 1)  # fmt: skip
    assert (out / "third_order_tuned.toml").is_file()


# -- vcm ----------------------------------------------------------------------------------------


@pytest.fixture
def old_vcm_set(tmp_path: Path) -> tuple[Path, dict[str, bytes]]:
    """A previous study's files (every name darcgen vcm writes) in ``tmp_path/study``."""
    out = tmp_path / "study"
    out.mkdir()
    for name in VCM_OWNED:
        (out / name).write_text(f"previous {name}\n")
    return out, snapshot(out)


def _vcm(out: Path) -> list[str]:
    return ["vcm", "--out", str(out), "--samples", "1", "--workers", "2", "--quiet"]


def test_vcm_sigterm_at_start_keeps_the_old_set(old_vcm_set, tmp_path: Path) -> None:
    out, before = old_vcm_set
    status, err, seen = interrupt(_vcm(out), lambda kids, t: t > 2.0, signal.SIGTERM)
    assert_stopped(status, err, seen, signal.SIGTERM)
    assert snapshot(out) == before and os.listdir(tmp_path) == ["study"]


def test_vcm_sigterm_during_a_compile_kills_the_compiler_and_its_temporaries(
        requires_cc: str, old_vcm_set, tmp_path: Path) -> None:  # fmt: skip
    out, before = old_vcm_set
    cache = tmp_path / "cache"  # empty: the study compiles its controllers

    def compiling(kids: dict[int, str], elapsed: float) -> bool:
        """A build's temporary directory exists and a compiler runs (not a version query)."""
        return bool(set(kids.values()) & COMPILERS) and any(cache.rglob(".build-*"))

    tmp = tmp_path / "tmp"  # the system temporary directory of the command
    tmp.mkdir()
    env = {"DARCGEN_CACHE": str(cache), "TMPDIR": str(tmp)}
    status, err, seen = interrupt(_vcm(out), compiling, signal.SIGTERM, env=env)
    assert_stopped(status, err, seen, signal.SIGTERM)
    assert set(seen.values()) & COMPILERS
    assert snapshot(out) == before
    assert [p.name for p in cache.rglob(".build-*")] == []
    # the killed compiler's own temporaries (gcc's cc*.s) were in the build directory
    assert [p.name for p in tmp.iterdir() if p.name.startswith("cc")] == []


@pytest.mark.slow
def test_vcm_sigterm_during_the_monte_carlo_stops_the_pool(old_vcm_set, tmp_path: Path) -> None:
    out, before = old_vcm_set
    status, err, seen = interrupt(_vcm(out), workers_up, signal.SIGTERM)
    assert_stopped(status, err, seen, signal.SIGTERM)
    assert snapshot(out) == before and os.listdir(tmp_path) == ["study"]


@pytest.mark.slow
def test_vcm_completed_replaces_the_old_set_whole(old_vcm_set, tmp_path: Path) -> None:
    """Uninterrupted, the study's files replace the previous ones in one step: every name is
    new, figures and report included, at the umask's modes."""
    out, before = old_vcm_set
    assert main(["vcm", "--out", str(out), "--samples", "1", "--workers", "1", "--quiet"]) == 0
    after = snapshot(out)
    assert sorted(after) == sorted(before)
    assert all(after[name] != before[name] for name in after)
    json.loads(after["results.json"])
    mask = os.umask(0)
    os.umask(mask)
    assert {oct((out / n).stat().st_mode & 0o777) for n in after} == {oct(0o666 & ~mask)}
    assert os.listdir(tmp_path) == ["study"]

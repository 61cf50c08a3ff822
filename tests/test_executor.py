"""The one executor (darcgen.analysis.executor): a Dask cluster gives the local pool's numbers."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
from test_case import case_text
from test_montecarlo import _init, _task

from darcgen.analysis.executor import run_jobs
from darcgen.cli import main
from darcgen.exceptions import ParameterError


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """A local Dask cluster of two single-threaded worker processes (skip without Dask), its
    scratch space in pytest's temporary directory (by default /tmp/dask-scratch-space stays)."""
    distributed = pytest.importorskip("distributed")
    import dask  # installed with distributed

    scratch = str(tmp_path_factory.mktemp("dask"))
    with dask.config.set({"temporary-directory": scratch}), distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True,
            dashboard_address=None) as local:  # fmt: skip
        yield local.scheduler_address


def test_jobs_on_a_cluster_come_back_in_order_with_the_serial_numbers(cluster: str) -> None:
    serial = run_jobs(_task, range(17), workers=1, initializer=_init, initargs=(10.0,))
    remote = run_jobs(_task, range(17), initializer=_init, initargs=(10.0,), scheduler=cluster)
    assert [r["index"] for r in remote] == list(range(17))
    assert [r["x"] for r in remote] == [r["x"] for r in serial]
    again = run_jobs(_task, range(3), initializer=_init, initargs=(-10.0,), scheduler=cluster)
    assert all(r["x"] < -5.0 for r in again)  # a new initializer argument re-initializes


def test_montecarlo_on_a_cluster_equals_the_local_pool(cluster: str, tmp_path: Path) -> None:
    case = tmp_path / "t.toml"
    case.write_text(case_text(append=""))
    runs = []
    for flags in (["--jobs", "2"], ["--scheduler", cluster]):
        out = tmp_path / flags[0].strip("-")
        assert main(["montecarlo", str(case), "--samples", "4", *flags, "--out", str(out)]) == 0
        runs.append(json.loads((out / "t_montecarlo.json").read_text()))
    assert runs[0]["runs"] == runs[1]["runs"] and len(runs[0]["runs"]) == 4
    assert runs[0]["summary"] == runs[1]["summary"]


def test_a_scheduler_without_dask_is_one_error_line(monkeypatch, tmp_path: Path, capsys) -> None:
    monkeypatch.setitem(sys.modules, "distributed", None)  # import fails as if not installed
    with pytest.raises(ParameterError, match=r"darcgen\[cluster\]"):
        run_jobs(len, [[1]], scheduler="tcp://127.0.0.1:1")
    case = tmp_path / "t.toml"
    case.write_text(case_text(append=""))
    out = tmp_path / "out"
    assert main(["montecarlo", str(case), "--samples", "2", "--scheduler", "tcp://127.0.0.1:1",
                 "--out", str(out)]) == 2  # fmt: skip
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("error: --scheduler needs dask.distributed")
    assert not out.exists()


def test_tune_on_a_cluster_equals_the_local_search(cluster: str, tmp_path: Path) -> None:
    case = Path(__file__).resolve().parent.parent / "examples" / "cases" / "tune_third_order.toml"
    records = []
    for flags in (["--jobs", "1"], ["--scheduler", cluster]):
        out = tmp_path / flags[0].strip("-")
        assert main(["tune", str(case), "--budget", "9", *flags, "--out", str(out)]) == 0
        records.append(json.loads((out / "third_order_tune.json").read_text()))
    assert records[0]["search"] == records[1]["search"]
    assert records[0]["validation"] == records[1]["validation"]


def _blas_threads(_: int) -> int:
    from threadpoolctl import threadpool_info

    return max((pool["num_threads"] for pool in threadpool_info()), default=1)


@pytest.mark.parametrize("workers", [1, 2])
def test_every_job_runs_with_one_blas_thread_here_or_in_a_worker(workers: int) -> None:
    # small matrices: BLAS threads only cost, and on a loaded machine they cost a lot
    assert run_jobs(_blas_threads, [0, 1, 2], workers=workers) == [1, 1, 1]


@pytest.mark.parametrize("method", ["fork", "forkserver", "spawn"])
def test_the_local_pool_gives_the_serial_numbers_under_every_start_method(
        method: str, tmp_path: Path) -> None:  # fmt: skip
    """The pool takes the interpreter's default start method: fork up to Python 3.13 on Linux,
    forkserver from 3.14, spawn on macOS. Under each (set before darcgen runs, in a process of
    its own), a Monte Carlo on two workers gives the serial run's records."""
    import subprocess

    case = tmp_path / "t.toml"
    case.write_text(case_text(append=""))
    runs = []
    for jobs, start in (("1", None), ("2", method)):
        out = tmp_path / f"{jobs}{start}"
        argv = ["montecarlo", str(case), "--samples", "3", "--jobs", jobs, "--out", str(out)]
        code = ("import multiprocessing, sys\n"
                f"if {start!r}: multiprocessing.set_start_method({start!r}, force=True)\n"
                "from darcgen.cli import main\n"
                f"sys.exit(main({argv!r}))\n")  # fmt: skip
        proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                              timeout=300)  # fmt: skip
        assert proc.returncode == 0, proc.stderr
        runs.append(json.loads((out / "t_montecarlo.json").read_text())["runs"])
    assert runs[0] == runs[1] and len(runs[0]) == 3

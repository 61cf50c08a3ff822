"""The one Monte Carlo engine (darcgen.analysis.montecarlo): order, worker count, summaries."""

from __future__ import annotations

import os

import numpy as np
import pytest

from darcgen.analysis.montecarlo import Progress, run_jobs, summarize
from darcgen.exceptions import ParameterError

_STATE: dict[str, float] = {}


def _init(offset: float) -> None:
    _STATE["offset"] = offset


def _task(index: int) -> dict[str, object]:
    """A seeded 'run': its numbers depend on the index (and the initializer) alone."""
    value = float(np.random.default_rng([7, index]).normal()) + _STATE["offset"]
    return {"index": index, "stable": index % 5 != 3, "x": value, "pid": os.getpid()}


def test_results_are_in_job_order_and_independent_of_the_worker_count(capsys):
    serial = run_jobs(_task, range(23), workers=1, initializer=_init, initargs=(10.0,))
    pooled = run_jobs(_task, range(23), workers=2, initializer=_init, initargs=(10.0,),
                      progress=Progress(23, "test", enabled=True))  # fmt: skip
    assert [r["index"] for r in pooled] == list(range(23))
    assert [r["x"] for r in pooled] == [r["x"] for r in serial]
    assert all(r["x"] > 5.0 for r in pooled)  # every worker ran the initializer
    assert {r["pid"] for r in serial} == {os.getpid()}
    assert os.getpid() not in {r["pid"] for r in pooled}
    assert capsys.readouterr().err.endswith("test [" + "#" * 30 + "] 23/23\n")


def test_progress_advances_by_the_weight_of_each_job(capsys):
    run_jobs(len, [[1, 2], [3], [4, 5, 6]], progress=Progress(6, "w", enabled=True), weight=len)
    frames = capsys.readouterr().err.split("\r")[1:]
    assert [f.split("] ")[1].strip() for f in frames] == ["0/6", "2/6", "3/6", "6/6"]


def test_workers_must_be_positive():
    with pytest.raises(ParameterError, match="workers must be >= 1"):
        run_jobs(len, [[1]], workers=0)


def test_summary_over_stable_rows_with_values():
    rows = [{"index": 0, "stable": True, "e": 1.0, "u": None},
            {"index": 1, "stable": True, "e": 4.0, "u": 2.0},
            {"index": 2, "stable": False, "e": 100.0, "u": 100.0},
            {"index": 3, "stable": True, "e": 4.0, "u": 3.0},
            {"index": 4, "stable": True, "e": 2.0, "u": 1.0}]  # fmt: skip
    s = summarize(rows, ("e", "u"))
    assert (s.samples, s.stable) == (5, 4)
    assert s.median == {"e": 3.0, "u": 2.0} and s.mean == {"e": 2.75, "u": 2.0}
    assert s.worst == {"e": 4.0, "u": 3.0}
    # numpy's linear interpolation: e sorted 1, 2, 4, 4 -> 4; u sorted 1, 2, 3 -> 2.8
    assert s.p90 == {"e": 4.0, "u": pytest.approx(2.8, rel=1e-12)}
    assert s.worst_row["e"]["index"] == 1  # the first of a tie
    assert s.worst_row["u"]["index"] == 3


def test_summary_without_stable_runs_has_no_statistics():
    s = summarize([{"stable": False, "e": 1.0}], ("e",))
    assert (s.stable, s.median["e"], s.mean["e"], s.p90["e"], s.worst["e"], s.worst_row["e"]) == (
        0, None, None, None, None, None)  # fmt: skip


def test_progress_is_silent_when_stderr_is_not_a_terminal(capsys):
    """A log or a pipe gets no carriage-return bar, only what the command reports."""
    run_jobs(len, [[1, 2], [3]], progress=Progress(3, "w"), weight=len)
    assert capsys.readouterr().err == ""

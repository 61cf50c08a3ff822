"""The one Monte Carlo engine: jobs over a local process pool, a progress bar, one summary.

Callers seed every plant by its index (``default_rng([seed, ..., index])``), so a result does
not depend on the worker count; :func:`run_jobs` runs the jobs serially in this process or in a
pool whose workers each use one BLAS thread (two workers on two cores would otherwise fight
over four), and returns the results in the order of the jobs. Workers never outlive the call:
any exception in this process (SIGINT or SIGTERM turned into one by the command line included)
terminates and joins them, and they ignore SIGINT themselves, so a Ctrl-C reaches the parent
alone, which stops them. :func:`summarize` reduces the
rows of the runs to the statistics the reports print.
"""

from __future__ import annotations

import functools
import multiprocessing
import signal
import sys
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np

from ..emit.output import held_signals
from ..exceptions import ParameterError

__all__ = ["Progress", "Summary", "run_jobs", "summarize"]

J = TypeVar("J")
R = TypeVar("R")

_LIMITS: list[Any] = []  # the worker's BLAS thread limit, kept alive for its lifetime
_FAILED: list[Exception] = []  # the worker's initializer error, raised by each of its jobs


class Progress:
    """A one-line progress bar on stderr (``label [#####.....] 12/64``); silent when disabled."""

    def __init__(self, total: int, label: str, enabled: bool = True, width: int = 30) -> None:
        self.total, self.label, self.enabled, self.width = max(total, 1), label, enabled, width
        self.done = 0
        self._draw()

    def advance(self, n: int = 1) -> None:
        self.done += n
        self._draw()
        if self.done >= self.total and self.enabled:
            sys.stderr.write("\n")
            sys.stderr.flush()

    def cut(self) -> None:
        """End a bar cut short (by an error), so that the next message starts a line."""
        if self.enabled and self.done < self.total:
            sys.stderr.write("\n")
            sys.stderr.flush()

    def _draw(self) -> None:
        if not self.enabled:
            return
        filled = self.width * self.done // self.total
        bar = "#" * filled + "." * (self.width - filled)
        sys.stderr.write(f"\r{self.label} [{bar}] {self.done}/{self.total}")
        sys.stderr.flush()


def _start_worker(initializer: Callable[..., None] | None, initargs: tuple[Any, ...]) -> None:
    """Set up a worker: the parent alone handles Ctrl-C, and the parent's SIGTERM handler (it
    may have one) is not inherited, so ``terminate`` stops the worker at once.

    An error is kept for the worker's jobs to raise: a pool whose initializer fails would start
    replacement workers for ever.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    try:
        from threadpoolctl import threadpool_limits

        _LIMITS.append(threadpool_limits(limits=1))
        if initializer is not None:
            initializer(*initargs)
    except Exception as exc:
        _FAILED.append(exc)


def _in_worker(task: Callable[[J], R], job: J) -> R:
    if _FAILED:
        raise _FAILED[0]
    return task(job)


def run_jobs(
    task: Callable[[J], R],
    jobs: Sequence[J],
    *,
    workers: int = 1,
    initializer: Callable[..., None] | None = None,
    initargs: tuple[Any, ...] = (),
    progress: Progress | None = None,
    weight: Callable[[J], int] = lambda job: 1,
) -> list[R]:
    """``[task(job) for job in jobs]``, in a pool of ``workers`` processes when > 1.

    Parameters
    ----------
    task
        A top-level function (it is pickled to the workers), fed plain data.
    jobs
        Its arguments, one per call.
    workers
        Processes; 1 runs every job here, after ``initializer(*initargs)``, as each worker
        runs it once, so both paths see the same state.
    initializer, initargs
        Run once per process before its first job (e.g. to build a model from a parsed case;
        ``initargs`` are pickled to the workers, so they get this process's data, not a path
        to read again).
    progress
        Advanced by ``weight(job)`` as each job finishes.

    Raises
    ------
    ParameterError
        ``workers < 1``.

    Notes
    -----
    Any exception while the pool runs (a job's, or SIGINT/SIGTERM raised as one) terminates
    and joins the workers before it propagates; the workers ignore SIGINT, so a terminal's
    Ctrl-C, sent to the whole process group, is handled by this process alone.
    """
    if workers < 1:
        raise ParameterError(f"workers must be >= 1, got {workers}")
    try:
        if workers == 1:
            if initializer is not None:
                initializer(*initargs)
            return _collect(map(task, jobs), jobs, progress, weight)
        return _pooled(task, jobs, workers, initializer, initargs, progress, weight)
    except BaseException:
        if progress is not None:
            progress.cut()
        raise


def _pooled(task: Callable[[J], R], jobs: Sequence[J], workers: int,
            initializer: Callable[..., None] | None, initargs: tuple[Any, ...],
            progress: Progress | None, weight: Callable[[J], int]) -> list[R]:  # fmt: skip
    """run_jobs in a pool that is terminated and joined on any exception here; started with
    SIGINT and SIGTERM held, so an interrupt cannot leave workers no one will stop."""
    chunk = max(1, len(jobs) // (8 * workers))
    with held_signals():
        pool = multiprocessing.get_context().Pool(workers, initializer=_start_worker,
                                                  initargs=(initializer, initargs))  # fmt: skip
    try:
        results = _collect(pool.imap(functools.partial(_in_worker, task), jobs, chunksize=chunk),
                           jobs, progress, weight)  # fmt: skip
    except BaseException:
        pool.terminate()
        raise
    else:
        pool.close()
    finally:
        pool.join()
    return results


def _collect(outcomes: Iterable[R], jobs: Sequence[J], progress: Progress | None,
             weight: Callable[[J], int]) -> list[R]:  # fmt: skip
    results = []
    for job, result in zip(jobs, outcomes, strict=True):
        results.append(result)
        if progress is not None:
            progress.advance(weight(job))
    return results


@dataclass(frozen=True)
class Summary:
    """Statistics of each metric over the stable runs that have a value for it.

    Attributes
    ----------
    samples, stable : int
        Runs, and how many of them stayed stable.
    median, mean, worst : dict
        Metric -> median, mean and maximum (None when no stable run has the metric).
    worst_row : dict
        Metric -> the row where the maximum occurs (the first one on a tie), or None.
    """

    samples: int
    stable: int
    median: dict[str, float | None]
    mean: dict[str, float | None]
    worst: dict[str, float | None]
    worst_row: dict[str, Mapping[str, Any] | None]


def summarize(rows: Sequence[Mapping[str, Any]], keys: Iterable[str]) -> Summary:
    """Median, mean and worst of ``keys`` over the rows whose ``"stable"`` is true.

    Unstable runs are counted, never averaged: their metrics do not exist.
    """
    stable = [r for r in rows if r["stable"]]
    median: dict[str, float | None] = {}
    mean: dict[str, float | None] = {}
    worst: dict[str, float | None] = {}
    worst_row: dict[str, Mapping[str, Any] | None] = {}
    for key in keys:
        have = [r for r in stable if r.get(key) is not None]
        values = [float(r[key]) for r in have]
        median[key] = float(np.median(values)) if values else None
        mean[key] = float(np.mean(values)) if values else None
        row = max(have, key=lambda r: float(r[key])) if have else None  # noqa: B023 - used now
        worst_row[key] = row
        worst[key] = float(row[key]) if row is not None else None
    return Summary(len(rows), len(stable), median, mean, worst, worst_row)

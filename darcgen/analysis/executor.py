"""The one executor of independent jobs (Monte Carlo runs, tune evaluations): here, a local
process pool, or a Dask distributed cluster.

Every job is a call of a top-level function on plain data, preceded once per process by an
initializer (e.g. loading a case file: python-control models do not pickle), so the same jobs run
unchanged in this process, in local workers or on a cluster's workers, and the results come back
in the order of the jobs. Workers use one BLAS thread each: two workers on two cores would
otherwise fight over four. Dask is imported only when a scheduler address is given.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import Any, TypeVar

from ..exceptions import ParameterError

__all__ = ["Progress", "require_cluster", "run_jobs"]

J = TypeVar("J")
R = TypeVar("R")

_LIMITS: list[Any] = []  # the worker's BLAS thread limit, kept alive for its lifetime
_READY: list[tuple[Any, ...]] = []  # on a Dask worker: the initializer already run there


class Progress:
    """A one-line progress bar on stderr (``label [#####.....] 12/64``); silent when disabled."""

    def __init__(self, total: int, label: str, enabled: bool = True, width: int = 30) -> None:
        self.total, self.label, self.enabled, self.width = max(total, 1), label, enabled, width
        self.done = 0
        self.note = ""
        self._draw()

    def advance(self, n: int = 1, note: str | None = None) -> None:
        """Count ``n`` more done; ``note`` (e.g. the best value so far) follows the counter."""
        self.done += n
        if note is not None:
            self.note = note
        self._draw()
        if self.done >= self.total and self.enabled:
            sys.stderr.write("\n")
            sys.stderr.flush()

    def _draw(self) -> None:
        if not self.enabled:
            return
        filled = self.width * min(self.done, self.total) // self.total
        bar = "#" * filled + "." * (self.width - filled)
        note = f"  {self.note}" if self.note else ""
        sys.stderr.write(f"\r{self.label} [{bar}] {self.done}/{self.total}{note}")
        sys.stderr.flush()


def _one_blas_thread() -> None:
    if not _LIMITS:
        from threadpoolctl import threadpool_limits

        _LIMITS.append(threadpool_limits(limits=1))


def _start_worker(initializer: Callable[..., None] | None, initargs: tuple[Any, ...]) -> None:
    _one_blas_thread()
    if initializer is not None:
        initializer(*initargs)


def _dask_call(task: Callable[[J], R], job: J, initializer: Callable[..., None] | None,
               initargs: tuple[Any, ...]) -> R:  # fmt: skip
    """One job on a Dask worker, running the initializer first when this worker has not run it
    with these arguments last (a worker serves many jobs, and many runs over its lifetime)."""
    key = (initializer, initargs)
    if _READY[-1:] != [key]:
        _start_worker(initializer, initargs)
        _READY[:] = [key]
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
    scheduler: str | None = None,
) -> list[R]:
    """``[task(job) for job in jobs]``, in a pool of ``workers`` processes when > 1, or on the
    Dask cluster at ``scheduler``.

    Parameters
    ----------
    task
        A top-level function (it is pickled to the workers), fed plain data.
    jobs
        Its arguments, one per call.
    workers
        Local processes; 1 runs every job here, after ``initializer(*initargs)``, as each worker
        runs it once, so both paths see the same state. Ignored with ``scheduler``.
    initializer, initargs
        Run once per process before its first job (e.g. to load a case file).
    progress
        Advanced by ``weight(job)`` as each job finishes.
    scheduler
        Address of a Dask distributed scheduler (``tcp://host:port``); its workers need darcgen
        installed and must be able to read the files the initializer reads.

    Raises
    ------
    ParameterError
        ``workers < 1``, or a scheduler without dask.distributed installed or out of reach.
    """
    if workers < 1:
        raise ParameterError(f"workers must be >= 1, got {workers}")
    if scheduler is not None:
        return _collect(_on_cluster(task, jobs, scheduler, initializer, initargs), jobs,
                        progress, weight)  # fmt: skip
    if workers == 1:
        if initializer is not None:
            initializer(*initargs)
        return _collect(map(task, jobs), jobs, progress, weight)
    chunk = max(1, len(jobs) // (8 * workers))
    with ProcessPoolExecutor(workers, initializer=_start_worker,
                             initargs=(initializer, initargs)) as pool:  # fmt: skip
        return _collect(pool.map(task, jobs, chunksize=chunk), jobs, progress, weight)


def require_cluster() -> Any:
    """dask.distributed's ``Client`` (checked before any work starts, so a missing optional
    dependency is one error, not a failure after the first runs).

    Raises
    ------
    ParameterError
        dask.distributed is not installed.
    """
    try:
        from distributed import Client
    except ImportError:
        raise ParameterError("--scheduler needs dask.distributed; install it with "
                             "pip install 'darcgen[cluster]'") from None  # fmt: skip
    return Client


def _on_cluster(task: Callable[[J], R], jobs: Sequence[J], scheduler: str,
                initializer: Callable[..., None] | None,
                initargs: tuple[Any, ...]) -> Iterator[R]:  # fmt: skip
    Client = require_cluster()  # noqa: N806 - the class
    try:
        client = Client(scheduler, set_as_default=False, timeout=10)
    except (OSError, TimeoutError, ValueError) as exc:
        raise ParameterError(f"cannot reach the Dask scheduler {scheduler}: {exc}") from None
    with client:
        futures = client.map(_dask_call, [task] * len(jobs), list(jobs),
                             initializer=initializer, initargs=initargs, pure=False)  # fmt: skip
        for future in futures:
            yield future.result()


def _collect(outcomes: Iterable[R], jobs: Sequence[J], progress: Progress | None,
             weight: Callable[[J], int]) -> list[R]:  # fmt: skip
    results = []
    for job, result in zip(jobs, outcomes, strict=True):
        results.append(result)
        if progress is not None:
            progress.advance(weight(job))
    return results

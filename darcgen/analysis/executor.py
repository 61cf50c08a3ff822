"""The one executor of independent jobs (Monte Carlo runs, tune evaluations): here, a local
process pool, or a Dask distributed cluster.

Every job is a call of a top-level function on plain data, preceded once per process by an
initializer (e.g. loading a case file: python-control models do not pickle), so the same jobs run
unchanged in this process, in local workers or on a cluster's workers, and the results come back
in the order of the jobs. Every job runs with one BLAS thread, in a worker or (one worker) here:
the matrices are small, so threads only cost, and two workers on two cores would otherwise
fight over four. Local workers never outlive their executor: any exception in this
process (SIGINT or SIGTERM turned into one by the command line included) terminates and joins
them, and they ignore SIGINT themselves, so a Ctrl-C reaches the parent alone, which stops them.
Dask is imported only when a scheduler address is given.
"""

from __future__ import annotations

import contextlib
import functools
import multiprocessing
import signal
import sys
from collections.abc import Callable, Iterable, Iterator, Sequence
from typing import Any, TypeVar

from ..emit.output import STOP_SIGNALS, held_signals
from ..exceptions import ParameterError

__all__ = ["Executor", "Progress", "require_cluster", "run_jobs"]

J = TypeVar("J")
R = TypeVar("R")

_LIMITS: list[Any] = []  # the worker's BLAS thread limit, kept alive for its lifetime
_READY: list[tuple[Any, ...]] = []  # on a Dask worker: the initializer already run there
_FAILED: list[Exception] = []  # the worker's initializer error, raised by each of its jobs


class Progress:
    """A one-line progress bar on stderr (``label [#####.....] 12/64``); silent when disabled.

    ``enabled`` defaults to whether stderr is a terminal: a bar redrawn with carriage returns
    is for a person watching, and in a log or a pipe it would only bury the one ``error:``
    line a failed run ends with.
    """

    def __init__(self, total: int, label: str, enabled: bool | None = None,
                 width: int = 30) -> None:  # fmt: skip
        if enabled is None:
            enabled = sys.stderr.isatty()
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

    def cut(self) -> None:
        """End a bar cut short (by an error), so that the next message starts a line."""
        if self.enabled and self.done < self.total:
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


@contextlib.contextmanager
def _blocked_in_children(method: str) -> Iterator[None]:
    """SIGINT and SIGTERM blocked while the pool starts, for the processes it starts.

    A signal mask survives fork and exec, Python handlers do not: under forkserver (Python
    3.14's default on Linux) and spawn the pool starts new interpreters (the fork server, the
    resource tracker, spawn's workers), which a Ctrl-C sent to the terminal's process group
    during their start-up met with a KeyboardInterrupt traceback on stderr. Started blocked, they
    leave stopping to the parent; a worker unblocks SIGTERM in :func:`_start_worker`. Here a
    signal stays pending until the mask is restored, then reaches the handler ``held_signals``
    set. The resource tracker is started first: its start unblocks both signals when done
    (CPython 3.11 to 3.13), so they are blocked again for the fork server and the workers.
    """
    if not hasattr(signal, "pthread_sigmask"):
        yield
        return
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
    try:
        if method != "fork":
            from multiprocessing import resource_tracker

            resource_tracker.ensure_running()
            signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


def _start_worker(initializer: Callable[..., None] | None, initargs: tuple[Any, ...]) -> None:
    """Set up a local worker: the parent alone handles Ctrl-C, and the parent's SIGTERM handler
    (it may have one) is not inherited, nor is the mask the pool started with, so ``terminate``
    stops the worker at once.

    An error is kept for the worker's jobs to raise: a pool whose initializer fails would start
    replacement workers for ever.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_UNBLOCK, STOP_SIGNALS)
    try:
        _one_blas_thread()
        if initializer is not None:
            initializer(*initargs)
    except Exception as exc:
        _FAILED.append(exc)


def _in_worker(task: Callable[[J], R], job: J) -> R:
    if _FAILED:
        raise _FAILED[0]
    return task(job)


def _dask_call(task: Callable[[J], R], job: J, initializer: Callable[..., None] | None,
               initargs: tuple[Any, ...]) -> R:  # fmt: skip
    """One job on a Dask worker, running the initializer first when this worker has not run it
    with these arguments last (a worker serves many jobs, and many runs over its lifetime)."""
    key = (initializer, initargs)
    if _READY[-1:] != [key]:
        _one_blas_thread()
        if initializer is not None:
            initializer(*initargs)
        _READY[:] = [key]
    return task(job)


class Executor:
    """Where jobs run, kept open across batches (a tune sends one batch per generation, and
    starting workers and loading a case in each costs more than a generation's runs).

    Parameters
    ----------
    workers
        Local processes; 1 runs every job here, after ``initializer(*initargs)``, as each worker
        runs it once, so both paths see the same state. Ignored with ``scheduler``.
    initializer, initargs
        Run once per process before its first job (e.g. to build a model from a parsed case;
        ``initargs`` are pickled to the workers, so they get this process's data, not a path
        to read again).
    scheduler
        Address of a Dask distributed scheduler (``tcp://host:port``); its workers need darcgen
        installed.

    Raises
    ------
    ParameterError
        ``workers < 1``, or a scheduler without dask.distributed installed or out of reach.
    """

    def __init__(self, workers: int = 1, initializer: Callable[..., None] | None = None,
                 initargs: tuple[Any, ...] = (), scheduler: str | None = None) -> None:  # fmt: skip
        if workers < 1:
            raise ParameterError(f"workers must be >= 1, got {workers}")
        self.workers, self.initializer, self.initargs = workers, initializer, initargs
        self._pool: Any = None
        self._client: Any = None
        if scheduler is not None:
            Client = require_cluster()  # noqa: N806 - the class
            try:
                self._client = Client(scheduler, set_as_default=False, timeout=10)
            except (OSError, TimeoutError, ValueError) as exc:
                raise ParameterError(f"cannot reach the Dask scheduler {scheduler}: "
                                     f"{exc}") from None  # fmt: skip
        elif workers > 1:  # started with SIGINT and SIGTERM held: no worker left unstopped
            context = multiprocessing.get_context()
            with held_signals(), _blocked_in_children(context.get_start_method()):
                self._pool = context.Pool(workers, initializer=_start_worker,
                                          initargs=(initializer, initargs))  # fmt: skip
        elif initializer is not None:
            initializer(*initargs)

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, kind: object, *exc: object) -> None:
        self.close(failed=kind is not None)

    def close(self, failed: bool = False) -> None:
        """Stop the workers (terminated at once after a failure) or leave the cluster."""
        if self._pool is not None:
            if failed:
                self._pool.terminate()
            else:
                self._pool.close()
            self._pool.join()
        if self._client is not None:
            self._client.close()

    def map(self, task: Callable[[J], R], jobs: Sequence[J], progress: Progress | None = None,
            weight: Callable[[J], int] = lambda job: 1) -> list[R]:  # fmt: skip
        """``[task(job) for job in jobs]`` (``task`` top-level: it is pickled to the workers),
        in order; ``progress`` advanced by ``weight(job)`` as each job finishes."""
        outcomes: Iterable[R]
        if self._client is not None:
            futures = self._client.map(_dask_call, [task] * len(jobs), list(jobs),
                                       initializer=self.initializer, initargs=self.initargs,
                                       pure=False)  # fmt: skip
            outcomes = (future.result() for future in futures)
        elif self._pool is not None:
            chunk = max(1, len(jobs) // (8 * self.workers))
            outcomes = self._pool.imap(functools.partial(_in_worker, task), jobs, chunksize=chunk)
        else:  # here, with one BLAS thread as each worker has
            from threadpoolctl import threadpool_limits

            with threadpool_limits(limits=1):
                return _collect(map(task, jobs), jobs, progress, weight)
        return _collect(outcomes, jobs, progress, weight)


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
    """``[task(job) for job in jobs]`` in one :class:`Executor` (same parameters), closed after.

    Raises
    ------
    ParameterError
        As :class:`Executor`.
    """
    try:
        with Executor(workers, initializer, initargs, scheduler) as executor:
            return executor.map(task, jobs, progress, weight)
    except BaseException:
        if progress is not None:
            progress.cut()
        raise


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


def _collect(outcomes: Iterable[R], jobs: Sequence[J], progress: Progress | None,
             weight: Callable[[J], int]) -> list[R]:  # fmt: skip
    results = []
    for job, result in zip(jobs, outcomes, strict=True):
        results.append(result)
        if progress is not None:
            progress.advance(weight(job))
    return results

"""The one Monte Carlo engine: jobs through the executor, a progress bar, one summary.

Callers seed every plant by its index (``default_rng([seed, ..., index])``), so a result does
not depend on the worker count; :func:`~darcgen.analysis.executor.run_jobs` runs the jobs
serially in this process, in a local pool or on a Dask cluster, and returns the results in the
order of the jobs. :func:`summarize` reduces the rows of the runs to the statistics the reports
print.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .executor import Progress, run_jobs

__all__ = ["Progress", "Summary", "run_jobs", "summarize"]


@dataclass(frozen=True)
class Summary:
    """Statistics of each metric over the stable runs that have a value for it.

    Attributes
    ----------
    samples, stable : int
        Runs, and how many of them stayed stable.
    median, mean, p90, worst : dict
        Metric -> median, mean, 90th percentile (numpy's linear interpolation) and maximum
        (None when no stable run has the metric): the percentile says whether a worst case is
        a few plants or the whole family.
    worst_row : dict
        Metric -> the row where the maximum occurs (the first one on a tie), or None.
    """

    samples: int
    stable: int
    median: dict[str, float | None]
    mean: dict[str, float | None]
    p90: dict[str, float | None]
    worst: dict[str, float | None]
    worst_row: dict[str, Mapping[str, Any] | None]


def summarize(rows: Sequence[Mapping[str, Any]], keys: Iterable[str]) -> Summary:
    """Median, mean, 90th percentile and worst of ``keys`` over the rows whose ``"stable"``
    is true.

    Unstable runs are counted, never averaged: their metrics do not exist.
    """
    stable = [r for r in rows if r["stable"]]
    median: dict[str, float | None] = {}
    mean: dict[str, float | None] = {}
    p90: dict[str, float | None] = {}
    worst: dict[str, float | None] = {}
    worst_row: dict[str, Mapping[str, Any] | None] = {}
    for key in keys:
        have = [r for r in stable if r.get(key) is not None]
        values = [float(r[key]) for r in have]
        median[key] = float(np.median(values)) if values else None
        mean[key] = float(np.mean(values)) if values else None
        p90[key] = float(np.percentile(values, 90)) if values else None
        row = max(have, key=lambda r: float(r[key])) if have else None  # noqa: B023 - used now
        worst_row[key] = row
        worst[key] = float(row[key]) if row is not None else None
    return Summary(len(rows), len(stable), median, mean, p90, worst, worst_row)

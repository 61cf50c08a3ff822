"""Searching gains: the objective of a seek, a cheap stability screen and a resumable CMA-ES.

What is searched is decided by the caller (D-ARC gains of a case, a classical controller's
corners): here a candidate is a vector in a box, :func:`search` minimizes a batch function of
candidates over it, and the pieces every caller shares are the seek measures (settling time,
overshoot), the weighted objective, and the spectral radius of a linearized map.

Why CMA-ES (the ``cma`` package). The objective is a worst case over plants of simulated
metrics: not differentiable, noisy in its ranking near a stability edge and infinite beyond
it. CMA-ES needs no gradient, ranks candidates instead of using their values (a penalty is
just "worse"), adapts its step to the log-scaled gain box, is seeded and pickles its state, so a
run can be stopped and resumed to the same result.
"""

from __future__ import annotations

import math
import os
import pickle
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..exceptions import ParameterError
from .metrics import overshoot, settling_time

__all__ = ["REJECTED", "UNSTABLE", "WEIGHTS", "SearchResult", "jacobian", "search",
           "seek_measures", "weighted", "worst_case"]  # fmt: skip

Array = NDArray[np.float64]

#: The metrics an objective may weight (file units; settling in file time units, overshoot
#: as a fraction of the move).
WEIGHTS = ("settling", "overshoot", "e_M", "L2_e", "L2_u")

#: Scores of candidates that cannot be compared by their metrics: one that failed the screen
#: (plus its distance from stability) ranks below one that ran unstable on a tuning plant.
REJECTED = 2e12
UNSTABLE = 1e12

#: Largest optimizer seed: cma seeds NumPy's legacy generator with seed + 1, which takes
#: 1 .. 2**32 - 1 (0 is cma's 'time', a search no seed repeats).
MAX_SEED = 2**32 - 2
#: Most candidate evaluations of one search ([tune].budget, --budget): a million runs is
#: days of CPU for any case; a larger number is a typo.
MAX_BUDGET = 1_000_000


def seek_measures(time: ArrayLike, y: ArrayLike, height: float, start: float, window_end: float,
                  band: float) -> tuple[float, float]:  # fmt: skip
    """Settling time and overshoot of a seek of ``height`` (from 0) that starts at ``start``.

    Settling time: from ``start``, the time after which |y - height| stays within ``band``
    until ``window_end`` (a disturbance switched on after the seek is not the seek's); a run
    that is not settled by then scores the whole window, so "not settled" is never better than
    settled. Overshoot: the largest excursion of y past the target in the direction of the
    move before ``window_end``, as a fraction of |height| (0 without one).
    """
    t, y = np.asarray(time, dtype=float), np.asarray(y, dtype=float)
    settled = settling_time(t, y - height, band, start, window_end)
    inside = (t >= start) & (t < window_end)
    beyond = overshoot(y[inside], 0.0, height) if inside.any() else 0.0
    return (window_end - start if settled is None else settled), beyond


def weighted(values: Mapping[str, float | None], weights: Mapping[str, float]) -> float:
    """sum_k w_k m_k over the weighted metrics; inf when one of them is missing (not stable)."""
    total = 0.0
    for key, w in weights.items():
        if w:
            value = values.get(key)
            if value is None or not math.isfinite(value):
                return math.inf
            total += w * value
    return total


def worst_case(runs: Iterable[Mapping[str, float | None]], weights: Mapping[str, float],
               count: int) -> float:  # fmt: skip
    """The largest :func:`weighted` objective over ``count`` runs' measures, consumed lazily:
    the first unstable run stops it, scored :data:`UNSTABLE` plus the runs it did not reach
    (so getting further through the family ranks better)."""
    worst = 0.0
    for i, values in enumerate(runs):
        value = weighted(values, weights)
        if not math.isfinite(value):
            return UNSTABLE + count - i
        worst = max(worst, value)
    return worst


def jacobian(f: Callable[[Array], Array], w0: ArrayLike, rel: float = 1e-6) -> Array:
    """Central-difference Jacobian of ``f`` at ``w0`` (steps ``rel max(1, |w0_i|)``)."""
    w0 = np.asarray(w0, dtype=float)
    cols = []
    for i in range(w0.size):
        h = rel * max(1.0, abs(w0[i]))
        step = np.zeros_like(w0)
        step[i] = h
        cols.append((np.asarray(f(w0 + step)) - np.asarray(f(w0 - step))) / (2.0 * h))
    return np.column_stack(cols)


@dataclass
class SearchResult:
    """Where a search stands (also its state on disk, with the optimizer's).

    Attributes
    ----------
    best_x, best_value : ndarray or None, float
        The best candidate evaluated so far and its score.
    trace : list of (evaluations, best score) pairs
        After each generation.
    evaluations, rejected : int
        Candidates scored so far, and how many of them the screen rejected (score >=
        :data:`REJECTED`: not simulated).
    """

    best_x: Array | None = None
    best_value: float = math.inf
    trace: list[tuple[int, float]] = field(default_factory=list)
    evaluations: int = 0
    rejected: int = 0


def search(evaluate: Callable[[list[Array]], Sequence[float]], lower: ArrayLike,
           upper: ArrayLike, budget: int, seed: int, state: Path, resume: bool = False,
           start: ArrayLike | None = None, progress: bool = True,
           key: str = "") -> SearchResult:  # fmt: skip
    """Minimize ``evaluate`` (a batch: candidates -> scores) over the box [lower, upper] by
    CMA-ES, for ``budget`` candidate evaluations.

    The search runs in the unit cube (the box rescaled), so one step size fits every
    coordinate; ``start`` (default the box's centre) is its mean. After every generation the
    optimizer, NumPy's global generator (which cma draws from) and the result are written to
    ``state`` (replaced atomically), so ``resume=True`` continues a stopped run to the result an
    uninterrupted one with the same seed reaches. The state carries ``key`` (what defines the
    objective, e.g. the case's digest), the box and the seed: a resume is refused unless all
    match, so a search is never continued on an objective it did not start on, nor reported
    under a seed it did not run with.

    Raises
    ------
    ParameterError
        An empty box, a budget < 1, a seed outside 0..MAX_SEED, or ``resume`` without a
        readable state file of this ``key`` and box.
    """
    import cma

    from .executor import Progress  # here: the case loader reads WEIGHTS, not the pool

    lo, hi = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
    if lo.shape != hi.shape or lo.ndim != 1 or not np.all(lo < hi):
        raise ParameterError(f"search box needs lower < upper entry by entry, got {lo}, {hi}")
    if not 1 <= budget <= MAX_BUDGET:
        raise ParameterError(f"budget must be in 1..{MAX_BUDGET}, got {budget}")
    if not 0 <= seed <= MAX_SEED:
        raise ParameterError(f"seed must be in 0..{MAX_SEED}, got {seed}")
    identity = (key, lo.tolist(), hi.tolist(), int(seed))
    if resume:
        try:
            stored = pickle.loads(state.read_bytes())
        except (OSError, pickle.UnpicklingError, ValueError, EOFError) as exc:
            raise ParameterError(f"cannot resume from {state}: {exc}") from None
        if not (isinstance(stored, tuple) and len(stored) == 4
                and isinstance(stored[3], SearchResult)):  # fmt: skip
            raise ParameterError(f"cannot resume from {state}: not a search state of this "
                                 "darcgen; run without --resume into an empty --out")
        written, es, rng_state, result = stored
        if written[:3] == identity[:3] and written[3:] != identity[3:]:  # the state is a seed's
            raise ParameterError(f"cannot resume from {state}: it holds the search of --seed "
                                 f"{written[3] if len(written) > 3 else '?'}, not of --seed "
                                 f"{seed}; resume with the seed it started with, or run "
                                 "without --resume into an empty --out")  # fmt: skip
        if written != identity:
            raise ParameterError(f"cannot resume from {state}: it holds a search of another "
                                 "objective (the case, its [simulation] flags or the gain "
                                 "bounds changed since it started); resume with the case and "
                                 "flags it started with, or run without --resume into an "
                                 "empty --out")  # fmt: skip
        np.random.set_state(rng_state)
    else:
        x0 = 0.5 * np.ones(lo.size) if start is None else (np.asarray(start) - lo) / (hi - lo)
        es = cma.CMAEvolutionStrategy(list(np.clip(x0, 0.0, 1.0)), 0.3,
                                      {"bounds": [0.0, 1.0], "seed": int(seed) + 1,
                                       "verbose": -9})  # fmt: skip
        result = SearchResult()
    bar = Progress(budget, "tune", None if progress else False)  # None: on a terminal
    try:
        bar.advance(min(result.evaluations, budget), _note(result))
        while result.evaluations < budget:
            unit = [np.asarray(x, dtype=float) for x in es.ask()]
            candidates = [lo + (hi - lo) * u for u in unit]
            scores = [float(v) for v in evaluate(candidates)]
            es.tell([list(u) for u in unit], [v if math.isfinite(v) else UNSTABLE for v in scores])
            for x, v in zip(candidates, scores, strict=True):
                if v < result.best_value:
                    result.best_x, result.best_value = x, v
            result.evaluations += len(candidates)
            result.rejected += sum(v >= REJECTED for v in scores)
            result.trace.append((result.evaluations, result.best_value))
            _replace(state, pickle.dumps((identity, es, np.random.get_state(), result)))
            bar.advance(min(len(candidates), budget - bar.done), _note(result))
    except BaseException:
        bar.cut()
        raise
    return result


def _note(result: SearchResult) -> str:
    return f"best {result.best_value:.4g}" if result.best_x is not None else ""


def _replace(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (a reader sees the old file or the new one), in a
    directory made if need be."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


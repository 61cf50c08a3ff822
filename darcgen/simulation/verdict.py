"""The stability verdict of a run, with the criterion it was reached by (method.md §19).

A loop can grow exponentially for the whole horizon and still end below the divergence
threshold ``max_abs``, so "it completed" says nothing about stability.  Every run is therefore
judged twice: the engine stops it when a signal leaves ``max_abs`` or turns non-finite
("diverged"), and a run that completed is then judged on the envelope of its recorded |e| and
|u| over the last half of the horizon ("growing" or "stable").
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

__all__ = ["CRITERION", "GROWTH", "RISE", "WINDOWS", "Verdict", "envelope_verdict",
           "stopped_verdict"]

#: The last half of the horizon is cut into this many windows of equal length.
WINDOWS = 8
#: An envelope grows when every window's maximum exceeds the previous one's by this factor...
RISE = 1.01
#: ...and the last window's maximum is more than this many times the first one's.
GROWTH = 2.0
#: Magnitudes below this fraction of the signal's peak over the run count as rounding noise.
FLOOR = 1e-9

CRITERION = (
    f"envelope growth: over the last half of the horizon in {WINDOWS} windows, the maximum of "
    f"|e| or |u| rises by more than {RISE - 1:.0%} from each window to the next and the last "
    f"window's is more than {GROWTH:g} times the first's"
)


@dataclass(frozen=True)
class Verdict:
    """What a run's traces say about stability.

    Attributes
    ----------
    verdict : str
        ``"stable"``, ``"growing"`` (completed, envelope growing), ``"diverged"`` (stopped
        beyond ``max_abs`` or non-finite) or ``"loop"`` (stopped: algebraic loop unresolved).
    criterion : str
        The rule the verdict was reached by, in words.
    growth_rate : float
        Least-squares slope of log(window maximum) against time over the last half, per time
        unit of the run, of the faster-growing of |e| and |u| (one identically zero is left
        out); NaN when not judged.
    detail : str
        What a growing run did (which envelope, by how much), for its message; else empty.
    """

    verdict: str
    criterion: str
    growth_rate: float
    detail: str = ""

    @property
    def stable(self) -> bool:
        """Only a run judged stable is: a growing one is not, though it completed."""
        return self.verdict == "stable"


def stopped_verdict(verdict: str, message: str) -> Verdict:
    """The verdict of a run the engine stopped (``"diverged"`` or ``"loop"``)."""
    criterion = {"diverged": "divergence: |y| or |u| beyond max_abs, or a non-finite state",
                 "loop": message}[verdict]  # fmt: skip
    return Verdict(verdict, criterion, math.nan)


def _envelope(t: np.ndarray, s: np.ndarray) -> tuple[float, float, bool]:
    """(growth rate, last-to-first window ratio, grows) of |s| over the last half of t."""
    edges = np.linspace(0.5 * (t[0] + t[-1]), t[-1], WINDOWS + 1)
    idx = np.searchsorted(t, edges)
    idx[-1] = t.size
    floor = FLOOR * float(np.max(np.abs(s))) + np.finfo(float).tiny
    peaks = np.array([max(float(np.max(np.abs(s[a:b]))), floor)
                      for a, b in zip(idx[:-1], idx[1:], strict=True)])  # fmt: skip
    rate = float(np.polyfit(0.5 * (edges[:-1] + edges[1:]), np.log(peaks), 1)[0])
    factor = float(peaks[-1] / peaks[0])
    return rate, factor, bool(np.all(peaks[1:] > RISE * peaks[:-1])) and factor > GROWTH


def envelope_verdict(time: np.ndarray, signals: Mapping[str, np.ndarray]) -> Verdict:
    """Judge a completed run by the envelope growth of its signals (:data:`CRITERION`).

    Parameters
    ----------
    time : (T,) array
        Increasing, uniformly recorded instants from the start to the end of the run.
    signals : mapping of name to (T,) array
        The traces judged (the engine passes ``e`` and ``u``).

    Returns
    -------
    Verdict
        ``"growing"`` when any signal's envelope grows, else ``"stable"``; a run too short to
        give every window two samples is ``"stable"`` with a criterion saying it was not judged.
    """
    t = np.asarray(time, dtype=float)
    if t.size < 4 * WINDOWS:
        return Verdict("stable", "not judged: too few samples for the envelope criterion", math.nan)
    traces = {name: np.asarray(s, dtype=float) for name, s in signals.items()}
    judged = [(name, *_envelope(t, s)) for name, s in traces.items() if np.any(s)]
    if not judged:  # identically zero: nothing to grow
        return Verdict("stable", CRITERION, math.nan)
    growing = [j for j in judged if j[3]]
    name, rate, factor, _ = max(growing or judged, key=lambda j: j[1])
    if growing:
        detail = f"|{name}| envelope grew {factor:.3g}x over the last half (rate {rate:.3g})"
        return Verdict("growing", CRITERION, rate, detail)
    return Verdict("stable", CRITERION, rate)

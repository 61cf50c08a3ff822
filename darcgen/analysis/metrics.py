"""Performance metrics of a closed-loop run against its scenario (seek, horizon, runout), and
the envelope of the error over a Monte Carlo family.

The settling time and the overshoot are functions of their own (:func:`settling_time`,
:func:`overshoot`), so case runs and the VCM study share one definition. Everything is in
internal units (for the VCM: time in ms, position in um, input in V; see
:data:`TIME_UNIT_S`), where every plant and controller coefficient is O(1)..O(1e2) (method.md
section 7). The settling time is reported in seconds.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..exceptions import ParameterError
from .disturbances import Runout
from .references import RestToRest

__all__ = ["TIME_UNIT_S", "Envelope", "Metrics", "Scenario", "binned", "envelope", "overshoot",
           "settling_time", "tracking_metrics"]  # fmt: skip

#: The internal time unit in seconds: milliseconds.
TIME_UNIT_S = 1e-3

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Scenario:
    """A rest-to-rest seek, the horizon and the runout the metrics are taken against
    (internal units; for the VCM: the 648-track seek in ms and um).

    Attributes
    ----------
    y_f, t_f, horizon : float
        Seek height (um), seek time and simulated horizon (ms).
    track_um : float
        Track pitch (um); the settling band is +-0.1 track.
    runout : Runout
        The output disturbance.
    profile_order : int
        q of :class:`RestToRest` (4: septic; 3: the paper's quintic).
    final_window : float
        Length of the window of e_F at the end of the horizon (ms).
    """

    y_f: float
    t_f: float
    horizon: float
    track_um: float
    runout: Runout
    profile_order: int = 4
    final_window: float = 5.0

    @property
    def profile(self) -> RestToRest:
        """The seek's reference profile."""
        return RestToRest(self.y_f, self.t_f, self.profile_order)

    def reference(self, nyr: int) -> Any:
        """``t -> (y_r, ..., y_r^(nyr - 1))``, the ``reference`` argument of ``simulate``.

        Raises
        ------
        ParameterError
            If ``nyr - 1`` exceeds the profile order q: y_r^(q+1) has impulses at the ends of
            the move, which no sampled signal represents, so a law that needs it cannot be run
            on this profile.
        """
        if nyr - 1 > self.profile_order:
            raise ParameterError(
                f"a law with N = {nyr - 1} steps needs y_r^({nyr - 1}), but the order-"
                f"{self.profile_order} profile's derivatives beyond order {self.profile_order} "
                f"are impulses; use profile_order >= {nyr - 1}"
            )
        profile = self.profile

        def yr(t: ArrayLike) -> Array:
            return profile.derivatives(t, nyr - 1)

        return yr

    def as_dict(self) -> dict[str, Any]:
        """Plain data (for results.json)."""
        out = asdict(self)
        out["runout"] = asdict(self.runout)
        return out


@dataclass(frozen=True)
class Metrics:
    """Performance indices of one run, in report units (um, V, s).

    Attributes
    ----------
    e_M_um, L2_e_um, L2_u_V, e_F_um : float
        max |e| and RMS of e over the horizon, RMS of u, max |e| over the final window.
    chattering : float
        ``c_u = L2[delta u] / L2[u]``, delta u the sample-to-sample increment of u on the
        simulation grid (so it depends on the step; the study uses one step throughout).
    settling_time_s : float or None
        Time after the end of the seek from which |e| stays within +-0.1 track until the
        runout is switched on; None when it never settles in that interval.
    runout_attenuation : float
        RMS of e after the runout is switched on, divided by the RMS of the runout there
        (1 = no rejection, 0 = perfect rejection).
    u_max_V : float
        Peak |u|.
    """

    e_M_um: float
    L2_e_um: float
    L2_u_V: float
    e_F_um: float
    chattering: float
    settling_time_s: float | None
    runout_attenuation: float
    u_max_V: float

    def as_dict(self) -> dict[str, float | None]:
        return asdict(self)


def _rms(x: Array) -> float:
    return float(np.sqrt(np.mean(np.square(x)))) if x.size else math.nan


def tracking_metrics(time: ArrayLike, e: ArrayLike, u: ArrayLike, scenario: Scenario) -> Metrics:
    """The study's metrics of one completed run.

    RMS values are means over the samples of a uniform grid (the simulator's), i.e. the
    continuous-time RMS to the accuracy of the rectangle rule.

    Parameters
    ----------
    time : array_like
        Uniform time grid (ms) from 0 to the horizon.
    e, u : array_like
        Tracking error y - y_r (um, measured output, so it includes the runout) and input (V).
    scenario : Scenario
        For the seek end, the settling band, the runout and the final window.

    Returns
    -------
    Metrics

    Raises
    ------
    ParameterError
        Arrays of different lengths or fewer than two samples.
    """
    t = np.asarray(time, dtype=float)
    e = np.asarray(e, dtype=float)
    u = np.asarray(u, dtype=float)
    if not (t.shape == e.shape == u.shape) or t.ndim != 1 or t.size < 2:
        raise ParameterError(
            f"metrics need equally long 1-D time, e and u with >= 2 samples, "
            f"got shapes {t.shape}, {e.shape}, {u.shape}"
        )
    l2u = _rms(u)
    du = np.diff(u)
    t_on = scenario.runout.t_on
    settling = settling_time(t, e, 0.1 * scenario.track_um, scenario.t_f, t_on)
    on = t >= t_on
    w_rms = _rms(scenario.runout(t[on]))
    return Metrics(
        e_M_um=float(np.max(np.abs(e))),
        L2_e_um=_rms(e),
        L2_u_V=l2u,
        e_F_um=float(np.max(np.abs(e[t >= t[-1] - scenario.final_window]))),
        chattering=float(np.sqrt(np.mean(du**2)) / l2u) if l2u > 0 else math.nan,
        settling_time_s=None if settling is None else settling * TIME_UNIT_S,
        runout_attenuation=_rms(e[on]) / w_rms if w_rms > 0 else math.nan,
        u_max_V=float(np.max(np.abs(u))),
    )


def settling_time(time: ArrayLike, e: ArrayLike, band: float, start: float,
                  stop: float = math.inf) -> float | None:  # fmt: skip
    """How long after ``start`` the error enters ``|e| <= band`` for good (until ``stop``).

    The time of the first sample from which every sample in ``[start, stop)`` is inside the
    band, minus ``start``: 0 when all are, None when the last one is not (it has not settled)
    or there is none. On a grid of step h the true settling time lies in ``(value - h, value]``.

    Parameters
    ----------
    time, e : array_like
        The time grid and the error, equally long.
    band : float
        Half-width of the band (> 0), in e's units.
    start, stop : float
        The window the error must settle in: from the end of the reference's move to the
        switch-on of a disturbance (or the end of the run).

    Returns
    -------
    float or None
        In ``time``'s units.

    Examples
    --------
    >>> settling_time([0.0, 1.0, 2.0, 3.0], [1.0, 0.5, 0.05, 0.01], 0.1, 0.0)
    2.0
    """
    t, err = np.asarray(time, dtype=float), np.asarray(e, dtype=float)
    window = (t >= start) & (t < stop)
    if not np.any(window):
        return None
    outside = np.flatnonzero(window & (np.abs(err) > band))
    if outside.size == 0:
        return 0.0
    last = outside[-1] + 1
    if last < t.size and window[last]:
        return float(t[last] - start)
    return None


def overshoot(y: ArrayLike, y_0: float, y_f: float) -> float:
    """Largest excursion of ``y`` beyond ``y_f`` (away from ``y_0``), relative to the move.

    ``max(0, max_t s (y(t) - y_f)) / |y_f - y_0|`` with ``s = sign(y_f - y_0)``: 0 for a
    response that never passes its target; ``exp(-pi zeta / sqrt(1 - zeta^2))`` for the step
    response of an underdamped second-order system.

    Raises
    ------
    ParameterError
        If ``y_f == y_0`` (no move to overshoot).

    Examples
    --------
    >>> overshoot([0.0, 0.8, 1.2, 1.0], 0.0, 1.0)  # doctest: +ELLIPSIS
    0.19999...
    """
    if y_f == y_0:
        raise ParameterError("overshoot needs a move: the target equals the start")
    beyond = np.sign(y_f - y_0) * (np.asarray(y, dtype=float) - y_f)
    return max(0.0, float(np.max(beyond, initial=0.0))) / abs(y_f - y_0)


def binned(time: ArrayLike, e: ArrayLike, bins: int) -> Array:
    """``(4, bins)``: the first instant, the minimum, maximum and first value of ``e`` over each
    of ``bins`` consecutive, nearly equal runs of samples, so that the envelope of many long
    runs keeps every extreme at a fraction of the memory. ``bins`` is capped at the sample
    count."""
    t, err = np.asarray(time, dtype=float), np.asarray(e, dtype=float)
    starts = np.linspace(0, err.size, min(bins, err.size) + 1).astype(int)[:-1]
    lo, hi = np.minimum.reduceat(err, starts), np.maximum.reduceat(err, starts)
    return np.stack([t[starts], lo, hi, err[starts]])


@dataclass(frozen=True)
class Envelope:
    """The error over a family, against time: its minimum and maximum over every run and
    sample of each bin, and the median over the runs of each bin's first value.

    Attributes
    ----------
    time, lower, upper, median : ndarray
        The bins' first instants and the three curves.
    runs : int
        How many runs it is made of.
    """

    time: Array
    lower: Array
    upper: Array
    median: Array
    runs: int


def envelope(traces: list[Array]) -> Envelope:
    """Combine the :func:`binned` traces of runs on one time grid.

    Raises
    ------
    ParameterError
        No trace, or traces binned on different grids.
    """
    if not traces:
        raise ParameterError("an envelope needs at least one run")
    if any(tr.shape != traces[0].shape or not np.array_equal(tr[0], traces[0][0])
           for tr in traces):  # fmt: skip
        raise ParameterError("the runs of an envelope must share one time grid")
    stack = np.stack(traces)
    return Envelope(stack[0, 0], stack[:, 1].min(axis=0), stack[:, 2].max(axis=0),
                    np.median(stack[:, 3], axis=0), len(traces))  # fmt: skip

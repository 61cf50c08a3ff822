"""The VCM seek-and-follow scenario: reference profile, runout, and the performance metrics.

Everything here is in the study's internal units (time in ms, position in um, input in V; see
:data:`TIME_UNIT_S`), where every plant and controller coefficient is O(1)..O(1e2) (method.md
section 7). The metrics convert time back to seconds for reporting.

Why the reference is not the paper's quintic. A law with N = rho + k backstepping steps reads
y_r, y_r', ..., y_r^(N) (contract.md), and its u-chain integrates y_r^(N). The SMART quintic
``10 s^3 - 15 s^4 + 6 s^5`` has a jerk that jumps from 0 to 60 y_f / t_f^3 at t = 0 and back at
t = t_f, so y_r^(4) contains Dirac impulses: the k = 3 law (N = 4) is not even defined on it, and
for k = 1, 2 the jerk steps kick the closed loop's lightly damped crossover region at both ends
of the seek. :class:`RestToRest` generalises SMART: the polynomial of degree 2q - 1 that
minimises the integral of (y_r^(q))^2 between rest and rest (q = 3 is exactly the quintic). The
study uses q = 4 (the septic "minimum-snap" profile ``35 s^4 - 84 s^5 + 70 s^6 - 20 s^7``): its
velocity, acceleration and jerk vanish at both ends, y_r^(4) is bounded (it jumps at the ends),
so every law up to N = 4 sees bounded, piecewise-continuous derivatives. Its price is a 30 %
higher peak acceleration for the same seek time; the input it needs rises by 0.04 V RMS (see
:func:`darcgen.study.plants.input_floor`), and the report lists the quintic's numbers beside it.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.polynomial import Polynomial
from numpy.typing import ArrayLike, NDArray

from ..exceptions import CaseError, ParameterError

__all__ = [
    "TIME_UNIT_S",
    "Metrics",
    "RestToRest",
    "Runout",
    "Scenario",
    "tracking_metrics",
]

#: The study's time unit in seconds: milliseconds.
TIME_UNIT_S = 1e-3

Array = NDArray[np.float64]


class RestToRest:
    r"""Rest-to-rest move of height ``y_f`` in time ``t_f``, minimising the q-th derivative.

    .. math::

        y_r(t) = y_f\,p_q(t / t_f),\qquad
        p_q(s) = s^q \sum_{j=0}^{q-1} \binom{q-1+j}{j} (1 - s)^j

    ``p_q`` is the polynomial of degree ``2q - 1`` with ``p(0) = 0``, ``p(1) = 1`` and its first
    ``q - 1`` derivatives zero at both ends; it minimises the integral of ``(y_r^(q))^2``
    (Euler-Lagrange: ``y_r^(2q) = 0``), so ``q = 3`` is SMART's minimum-jerk quintic. Before the
    move the output is at rest at 0, after it at rest at ``y_f``; derivatives below order ``q``
    are continuous, order ``q`` jumps at the ends, and higher ones are zero outside the move
    (and would be impulses at its ends).

    Parameters
    ----------
    y_f : float
        Height of the move (output units).
    t_f : float
        Duration (time units), > 0.
    q : int
        Order of the minimised derivative, >= 1.

    Examples
    --------
    >>> RestToRest(1.0, 1.0, 3).poly.coef.round(12).tolist()
    [0.0, 0.0, 0.0, 10.0, -15.0, 6.0]
    """

    def __init__(self, y_f: float, t_f: float, q: int) -> None:
        if not (math.isfinite(t_f) and t_f > 0):
            raise ParameterError(f"the move needs a duration t_f > 0, got {t_f}")
        if isinstance(q, bool) or not isinstance(q, int) or q < 1:
            raise ParameterError(f"profile order q must be an integer >= 1, got {q!r}")
        self.y_f, self.t_f, self.q = float(y_f), float(t_f), q
        one_minus_s = Polynomial([1.0, -1.0])
        poly = sum((math.comb(q - 1 + j, j) * one_minus_s**j for j in range(q)), Polynomial([0.0]))
        self.poly: Polynomial = Polynomial([0.0] * q + [1.0]) * poly

    def derivatives(self, t: ArrayLike, order: int) -> Array:
        """``y_r, y_r', ..., y_r^(order)`` at the times ``t``, shape ``(order + 1, len(t))``.

        The value at a jump of ``y_r^(q)`` (``t = 0`` and ``t = t_f``) is the limit from
        inside the move at ``t = 0`` and from after the move at ``t = t_f``.
        """
        t = np.atleast_1d(np.asarray(t, dtype=float))
        s = t / self.t_f
        inside = (s >= 0.0) & (s < 1.0)
        out = np.zeros((order + 1, t.size))
        poly = self.poly
        for j in range(order + 1):
            out[j] = np.where(inside, self.y_f * poly(np.clip(s, 0.0, 1.0)) / self.t_f**j, 0.0)
            poly = poly.deriv()
        out[0] = np.where(s >= 1.0, self.y_f, out[0])
        return out

    def peak(self, order: int) -> float:
        """Largest ``|y_r^(order)|`` over the move (on a fine grid; for reports)."""
        s = np.linspace(0.0, 1.0, 4001)
        return float(np.max(np.abs(self.poly.deriv(order)(s)))) * abs(self.y_f) / self.t_f**order


@dataclass(frozen=True)
class Runout:
    """Output (measurement) disturbance ``w(t)`` switched on at ``t_on``: a constant plus
    cosines and sines, ``w = c + sum a cos(omega t) + sum b sin(omega t)`` for ``t >= t_on``.

    Frequencies are in rad per time unit; :meth:`from_case` converts the case file's
    "rad/s divided by pi".
    """

    t_on: float
    constant: float
    cos_terms: tuple[tuple[float, float], ...]
    sin_terms: tuple[tuple[float, float], ...]

    @classmethod
    def from_case(cls, table: dict[str, Any], time_unit_s: float) -> Runout:
        """Build from the ``[runout]`` table of ``vcm.toml`` (times in s)."""

        def terms(key: str) -> tuple[tuple[float, float], ...]:
            return tuple((float(a), float(w) * math.pi * time_unit_s) for a, w in table[key])

        try:
            return cls(
                t_on=float(table["t_on"]) / time_unit_s,
                constant=float(table["constant"]),
                cos_terms=terms("cos_terms"),
                sin_terms=terms("sin_terms"),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise CaseError(f"[runout] is malformed: {exc!r}") from None

    def __call__(self, t: ArrayLike) -> Array:
        """``w(t)`` (zero before ``t_on``)."""
        t = np.asarray(t, dtype=float)
        w = np.full(t.shape, self.constant)
        for a, om in self.cos_terms:
            w = w + a * np.cos(om * t)
        for b, om in self.sin_terms:
            w = w + b * np.sin(om * t)
        return np.where(t >= self.t_on, w, 0.0)


@dataclass(frozen=True)
class Scenario:
    """The 648-track seek, the horizon and the runout, in internal units (ms, um).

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

    @classmethod
    def from_case(cls, case: dict[str, Any], profile_order: int = 4) -> Scenario:
        """The scenario of ``vcm.toml`` (``[seek]``, ``[runout]``), converted to ms and um."""
        try:
            seek = case["seek"]
            pitch = float(seek["track_pitch_um"])
            return cls(
                y_f=int(seek["tracks"]) * pitch,
                t_f=float(seek["t_f"]) / TIME_UNIT_S,
                horizon=float(seek["horizon"]) / TIME_UNIT_S,
                track_um=pitch,
                runout=Runout.from_case(case["runout"], TIME_UNIT_S),
                profile_order=profile_order,
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise CaseError(f"[seek] is malformed: {exc!r}") from None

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
    band = 0.1 * scenario.track_um
    t_on = scenario.runout.t_on
    after = (t >= scenario.t_f) & (t < t_on)
    settling: float | None = None
    if np.any(after):
        outside = np.flatnonzero(after & (np.abs(e) > band))
        if outside.size == 0:
            settling = 0.0
        elif outside[-1] + 1 < t.size and after[outside[-1] + 1]:
            settling = float(t[outside[-1] + 1] - scenario.t_f) * TIME_UNIT_S
    on = t >= t_on
    w_rms = _rms(scenario.runout(t[on]))
    return Metrics(
        e_M_um=float(np.max(np.abs(e))),
        L2_e_um=_rms(e),
        L2_u_V=l2u,
        e_F_um=float(np.max(np.abs(e[t >= t[-1] - scenario.final_window]))),
        chattering=float(np.sqrt(np.mean(du**2)) / l2u) if l2u > 0 else math.nan,
        settling_time_s=settling,
        runout_attenuation=_rms(e[on]) / w_rms if w_rms > 0 else math.nan,
        u_max_V=float(np.max(np.abs(u))),
    )

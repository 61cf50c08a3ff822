"""Performance metrics of a closed-loop run against its scenario (seek, horizon, runout).

Everything is in internal units (for the VCM: time in ms, position in um, input in V; see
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

__all__ = ["TIME_UNIT_S", "Metrics", "Scenario", "tracking_metrics"]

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

r"""References y_r with their derivatives: rest-to-rest moves and prefiltered steps.

A law with N = rho + k backstepping steps reads y_r, y_r', ..., y_r^(N) (contract.md), so every
reference here comes with as many bounded derivatives as it can promise.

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
from collections.abc import Callable
from numbers import Real

import numpy as np
from numpy.polynomial import Polynomial
from numpy.typing import ArrayLike, NDArray

from ..exceptions import ParameterError

__all__ = ["MAX_PREFILTER_ORDER", "RestToRest", "prefiltered_step"]

Array = NDArray[np.float64]

#: Order of a step's prefilter: it must be >= N <= shape.MAX_ORDER, and its coefficients
#: w^j / j! must stay in the double range.
MAX_PREFILTER_ORDER = 20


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
        _check_finite(y_f=y_f, t_f=t_f)
        if not t_f > 0:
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
            values = self.y_f * poly(np.clip(s, 0.0, 1.0)) / self._t_f_power(j)
            out[j] = np.where(inside, values, 0.0)
            poly = poly.deriv()
        out[0] = np.where(s >= 1.0, self.y_f, out[0])
        return out

    def _t_f_power(self, j: int) -> float:
        """``t_f^j``: infinite when past the double range (the derivative then underflows to 0),
        a ParameterError when so small that the derivative would overflow."""
        try:
            power = self.t_f**j
        except OverflowError:
            return math.inf
        if not math.isfinite(self.y_f / power if power else math.inf):
            raise ParameterError(f"y_r^({j}) = y_f / t_f^{j} = {self.y_f:g} / {self.t_f:g}^{j} "
                                 "overflows a double; lengthen the move (or change its units)")
        return power

    def peak(self, order: int) -> float:
        """Largest ``|y_r^(order)|`` over the move (on a fine grid; for reports)."""
        s = np.linspace(0.0, 1.0, 4001)
        return float(np.max(np.abs(self.poly.deriv(order)(s)))) * abs(self.y_f) / self.t_f**order


def prefiltered_step(height: float, at: float, order: int, bandwidth: float,
                     nyr: int) -> Callable[[ArrayLike], Array]:  # fmt: skip
    """``t -> (y_r, ..., y_r^(nyr - 1))`` of a step of ``height`` at ``at`` through the
    critically damped prefilter ``(bandwidth / (s + bandwidth))^order``, whose output has
    ``order`` bounded derivatives."""
    _check_finite(height=height, at=at, bandwidth=bandwidth)
    integer = isinstance(order, int) and not isinstance(order, bool)
    if not (integer and 1 <= order <= MAX_PREFILTER_ORDER):
        raise ParameterError(f"prefilter order must be an integer in 1..MAX_PREFILTER_ORDER = "
                             f"{MAX_PREFILTER_ORDER}, got {order!r}")  # fmt: skip
    if not bandwidth > 0:
        raise ParameterError(f"prefilter bandwidth must be > 0, got {bandwidth}")
    q, w = order, bandwidth
    _power(w, q, "bandwidth^order")
    # y_r = height (1 - e^{-w s} sum_{j<q} (w s)^j / j!), s = t - at; its derivative is
    # height times the prefilter's impulse response w^q s^{q-1} e^{-w s} / (q-1)!.
    rest = Polynomial([w**j / math.factorial(j) for j in range(q)])
    impulse = Polynomial([0.0] * (q - 1) + [w**q / math.factorial(q - 1)])

    def yr(t: ArrayLike) -> Array:
        s = np.asarray(t, dtype=float) - at
        after = s >= 0.0
        decay = np.exp(-w * np.where(after, s, 0.0))
        out = np.zeros((nyr, s.size))
        out[0] = np.where(after, height * (1.0 - decay * rest(s)), 0.0)
        poly = impulse
        for j in range(1, nyr):
            out[j] = np.where(after, height * decay * poly(s), 0.0)
            poly = poly.deriv() - w * poly  # d/ds (P e^{-ws}) = (P' - w P) e^{-ws}
        return out

    return yr


def _check_finite(**values: float) -> None:
    for name, value in values.items():
        if isinstance(value, bool) or not isinstance(value, Real) or not math.isfinite(value):
            raise ParameterError(f"{name} must be a finite number, got {value!r}")


def _power(base: float, exponent: int, what: str) -> float:
    """``base ** exponent``, or a ParameterError naming ``what`` if it leaves the double range."""
    try:
        value = base**exponent
    except OverflowError:
        value = math.inf
    if not math.isfinite(value):
        raise ParameterError(f"{what} = {base:g}^{exponent} overflows a double: the reference's "
                             "derivatives would be infinite; rescale the move (or its units)")
    return value

"""The classical design a servo engineer writes in an afternoon, as a searchable family.

PID-lead with notches and a low-pass, on the error e = y_r - y:

    C(s) = K (s + w_c/b)/s  (s + w_c/sqrt(a))/(s + w_c sqrt(a))  (c w_c)/(s + c w_c)  prod N_i(s)

with the crossover w_c, the lead ratio a (phase lead centred at w_c), the integral ratio b and
the low-pass ratio c searched in log10, and K set so that |G(j w_c) C(j w_c)| = 1 on the nominal
plant G (what loop shaping does by hand). N_i(s) = (s^2 + 2 zeta_i w_i s + w_i^2) /
(s^2 + 2 zeta_p w_i s + w_i^2) notches each lightly damped mode of the plant (zeta_i < 0.2)
above 2 w_c, down to the mode's own damping, with zeta_p = 0.5. The controller is discretized
by Tustin's method at Ts (:func:`discrete`), the firmware's form.

Beside it, the reference feedforward u_ff = A(s)/B(s) y_r of the design model B(s)/A(s)
(:class:`Feedforward`), so that u = C(z) e + u_ff: the inverse a servo engineer adds to the
feedback, leaving the loop only the model's error and the disturbance to correct.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..exceptions import ParameterError

__all__ = ["NOTCH_DAMPING", "Feedforward", "PidLead", "discrete", "lightly_damped_modes"]

Array = NDArray[np.float64]

#: Damping of a notch's poles, and the mode damping below which a mode is notched.
NOTCH_DAMPING = 0.5
LIGHT = 0.2


def lightly_damped_modes(sys: Any) -> list[tuple[float, float]]:
    """(w_i, zeta_i) of the plant's complex pole pairs with zeta_i < 0.2, by frequency."""
    poles = np.linalg.eigvals(np.asarray(sys.A, dtype=float))
    modes = {(round(abs(p), 9), round(-p.real / abs(p), 9)) for p in poles
             if p.imag > 0 and -p.real / abs(p) < LIGHT}  # fmt: skip
    return sorted(modes)


@dataclass(frozen=True)
class PidLead:
    """The searched family for one plant and sampling period.

    Attributes
    ----------
    names, lower, upper
        Coordinates (log10 of w_c, a, b, c) and their box: w_c in [0.002, 0.3] pi / Ts, a in
        [1, 100], b in [1.5, 100], c in [1.5, 50].
    modes : list of (w, zeta)
        The plant's lightly damped modes (notch candidates).
    """

    names: tuple[str, ...]
    lower: Array
    upper: Array
    modes: tuple[tuple[float, float], ...]

    @classmethod
    def of(cls, plant: Any, ts: float) -> PidLead:
        if not ts > 0:
            raise ParameterError(f"the classical baseline is sampled; needs Ts > 0, got {ts}")
        nyquist = math.pi / ts
        lo = [math.log10(0.002 * nyquist), 0.0, math.log10(1.5), math.log10(1.5)]
        hi = [math.log10(0.3 * nyquist), 2.0, 2.0, math.log10(50.0)]
        return cls(("w_c", "a", "b", "c"), np.array(lo), np.array(hi),
                   tuple(lightly_damped_modes(plant)))  # fmt: skip

    def transfer_function(self, v: Array, plant: Any) -> Any:
        """C(s) of coordinates ``v``, gain set for unit loop gain at w_c on ``plant``: a
        python-control StateSpace, the series connection of each factor's realization (the
        expanded polynomial of a high-order product would be ill-conditioned)."""
        import control

        wc, a, b, c = (10.0 ** float(x) for x in v)
        lead = ([1.0, wc / math.sqrt(a)], [1.0, wc * math.sqrt(a)])
        factors = [([1.0, wc / b], [1.0, 0.0]), lead, ([c * wc], [1.0, c * wc])]
        factors += [([1.0, 2 * zeta * w, w**2], [1.0, 2 * NOTCH_DAMPING * w, w**2])
                    for w, zeta in self.modes if w > 2.0 * wc]  # fmt: skip
        shape = control.ss(control.tf(*factors[0]))
        for num, den in factors[1:]:
            shape = control.ss(control.tf(num, den)) * shape
        loop = complex(np.squeeze(control.evalfr(control.ss(plant) * shape, 1j * wc)))
        return shape * (1.0 / abs(loop))

    def describe(self, v: Array, plant: Any) -> dict[str, Any]:
        """The design in words and numbers (for reports): corners, gain, notches."""
        wc, a, b, c = (10.0 ** float(x) for x in v)
        notched = [{"omega": w, "zeta": z} for w, z in self.modes if w > 2.0 * wc]
        return {"crossover": wc, "lead_zero": wc / math.sqrt(a), "lead_pole": wc * math.sqrt(a),
                "integral_zero": wc / b, "low_pass": c * wc, "notches": notched}


def discrete(sys: Any, ts: float) -> tuple[Array, Array, Array, Array]:
    """(A, B, C, D) of the controller ``sys`` discretized by Tustin's method at ``ts``."""
    import control

    d = control.sample_system(control.ss(sys), ts, method="tustin")
    return tuple(np.asarray(m, dtype=float) for m in (d.A, d.B, d.C, d.D))  # type: ignore[return-value]


@dataclass(frozen=True)
class Feedforward:
    """The design model's inverse u_ff = A(s)/B(s) y_r, split as Q(s) y_r + R(s)/B(s) y_r.

    A/B is improper by the relative degree rho, so it is divided: Q (degree rho) acts on the
    reference's derivatives y_r .. y_r^(rho), which the smooth seek references give exactly,
    and the remainder R/B (strictly proper) is the zero dynamics, a filter of y_r that is stable
    because the design model is minimum phase.

    Attributes
    ----------
    q : ndarray
        Q's coefficients, constant term first: u_ff = sum_k q[k] y_r^(k) + R/B y_r.
    zero_dynamics : tuple of ndarray
        (A_f, B_f, C_f, D_f) of R(s)/B(s), continuous time; no states when B is a constant.
    """

    q: Array
    zero_dynamics: tuple[Array, Array, Array, Array]

    @classmethod
    def of(cls, design: Any) -> Feedforward:
        """The inverse of the SISO design model ``design`` (a python-control system).

        Raises
        ------
        ParameterError
            The design model is not minimum phase (its inverse would be unstable).
        """
        import control

        # from poles, zeros and the first nonzero Markov parameter: a tf's numerator carries
        # round-off leading terms that would fake a lower relative degree
        sys = control.ss(design)
        a, b, c = (np.asarray(m, dtype=float) for m in (sys.A, sys.B, sys.C))
        zeros = np.asarray(control.zeros(sys), dtype=complex)
        rho = a.shape[0] - zeros.size
        gain = float((c @ np.linalg.matrix_power(a, rho - 1) @ b).reshape(()))
        num = gain * np.atleast_1d(np.real(np.poly(zeros)))
        den = np.real(np.poly(np.linalg.eigvals(a)))
        if zeros.size and not np.max(zeros.real) < 0.0:
            raise ParameterError(
                "the reference feedforward inverts the design model, whose zeros must be in the "
                f"open left half-plane; got a zero at {complex(zeros[np.argmax(zeros.real)]):.6g} "
                "(use a minimum-phase [design_model], or [baseline].feedforward = false)")
        quotient, remainder = np.polydiv(den, num)
        q = np.asarray(quotient[::-1], dtype=np.float64)
        if num.size == 1:
            empty = (np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.zeros((1, 1)))
            return cls(q, empty)
        filt = control.ss(control.tf(remainder, num))
        fa, fb, fc, fd = (np.atleast_2d(np.asarray(m, dtype=np.float64))
                          for m in (filt.A, filt.B, filt.C, filt.D))  # fmt: skip
        return cls(q, (fa, fb, fc, fd))

    @property
    def order(self) -> int:
        """The highest derivative of y_r it reads: the design model's relative degree."""
        return self.q.size - 1

    def sampled(self, yr: Array, ts: float) -> Array:
        """u_ff at the sample instants of ``yr`` (rows y_r .. y_r^(rho) at t_j = j ts), the zero
        dynamics discretized by Tustin's method at ``ts``, as the controller is."""
        yr = np.asarray(yr, dtype=float)
        out = self.q @ yr[: self.q.size]
        a, b, c, d = self.zero_dynamics
        if a.size == 0:
            return out
        import control

        ad, bd, cd, dd = discrete(control.ss(a, b, c, d), ts)
        x = np.zeros(a.shape[0])
        through = float(dd.reshape(()))
        for j, r in enumerate(yr[0]):
            out[j] += cd[0] @ x + through * r
            x = ad @ x + bd[:, 0] * r
        return out

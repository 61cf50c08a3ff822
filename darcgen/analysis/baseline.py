"""The classical design a servo engineer writes in an afternoon, as a searchable family.

PID-lead with notches and a low-pass, on the error e = y_r - y:

    C(s) = K (s + w_c/b)/s  (s + w_c/sqrt(a))/(s + w_c sqrt(a))  (c w_c)/(s + c w_c)  prod N_i(s)

with the crossover w_c, the lead ratio a (phase lead centred at w_c), the integral ratio b and
the low-pass ratio c searched in log10, and K set so that |G(j w_c) C(j w_c)| = 1 on the nominal
plant G (what loop shaping does by hand). N_i(s) = (s^2 + 2 zeta_i w_i s + w_i^2) /
(s^2 + 2 zeta_p w_i s + w_i^2) notches each lightly damped mode of the plant (zeta_i < 0.2)
above 2 w_c, down to the mode's own damping, with zeta_p = 0.5. The controller is discretized
by Tustin's method at Ts (:func:`discrete`), the firmware's form.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..exceptions import ParameterError

__all__ = ["NOTCH_DAMPING", "PidLead", "discrete", "lightly_damped_modes"]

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

"""Units: the ones a case file is written in, the internal ones the design runs in.

Internal units matter because the firmware runs with the controller's numbers: in well-chosen
units every plant and controller coefficient is O(1)..O(1e2) (method.md section 7).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import control

__all__ = ["AUTO", "UNITS", "Units", "family"]

#: unit name -> (quantity, size in the SI unit of that quantity). A linear plant's y and u are
#: deviations from an operating point, so degC is a temperature difference (the size of K) and
#: % a fraction of a range (a valve's opening, a heater's duty). A speed (a motor's speed loop,
#: a conveyor) is a quantity of its own: its unit does not follow the internal time unit, the
#: plant's coefficients do.
UNITS: dict[str, tuple[str, float]] = {
    "s": ("time", 1.0), "ms": ("time", 1e-3), "us": ("time", 1e-6), "ns": ("time", 1e-9),
    "m": ("length", 1.0), "mm": ("length", 1e-3), "um": ("length", 1e-6),
    "nm": ("length", 1e-9),
    "rad": ("angle", 1.0), "mrad": ("angle", 1e-3), "urad": ("angle", 1e-6),
    "deg": ("angle", math.pi / 180.0),
    "V": ("voltage", 1.0), "mV": ("voltage", 1e-3),
    "A": ("current", 1.0), "mA": ("current", 1e-3),
    "N": ("force", 1.0), "mN": ("force", 1e-3),
    "K": ("temperature", 1.0), "mK": ("temperature", 1e-3), "degC": ("temperature", 1.0),
    "%": ("ratio", 1e-2),
    "rad/s": ("angular velocity", 1.0), "deg/s": ("angular velocity", math.pi / 180.0),
    "rpm": ("angular velocity", math.pi / 30.0),
    "m/s": ("velocity", 1.0), "mm/s": ("velocity", 1e-3), "um/s": ("velocity", 1e-6),
}  # fmt: skip
#: An internal unit chosen by :meth:`Units.resolved`.
AUTO = "auto"


@dataclass(frozen=True)
class Units:
    """The units the file is written in and the internal units the design runs in.

    An internal unit of "auto" is resolved by :meth:`Case.build` (:meth:`resolved`).
    """

    time: str
    output: str
    input: str
    internal_time: str
    internal_output: str
    internal_input: str
    #: ``[units.define]``: name -> (quantity, size in the SI unit), e.g. track = 0.254 um.
    defined: tuple[tuple[str, tuple[str, float]], ...] = ()

    def quantity(self, unit: str) -> str:
        """What ``unit`` (known or defined) measures: "time", "length", ..."""
        return (dict(self.defined).get(unit) or UNITS[unit])[0]

    def size(self, unit: str) -> float:
        """The size of ``unit`` (known or defined) in the SI unit of its quantity."""
        return (dict(self.defined).get(unit) or UNITS[unit])[1]

    @property
    def time_factor(self) -> float:
        """Internal time units per file time unit (1000 for s -> ms)."""
        return self.size(self.time) / self.size(self.internal_time)

    @property
    def output_factor(self) -> float:
        """Internal output units per file output unit (1000 for um -> nm; 254 for track ->
        nm with track = 0.254 um)."""
        return self.size(self.output) / self.size(self.internal_output)

    @property
    def input_factor(self) -> float:
        """Internal input units per file input unit."""
        return self.size(self.input) / self.size(self.internal_input)

    def internal(self) -> dict[str, str]:
        return {"time": self.internal_time, "output": self.internal_output,
                "input": self.internal_input}  # fmt: skip

    def internal_text(self) -> str:
        """``time ms, output um, input V``, as the params header names them: a unit may hold a
        "/" itself (m/s, rpm's rad/s), so "s/m/s/%" would not say which is which."""
        return ", ".join(f"{k} {v}" for k, v in self.internal().items())

    def resolved(self, truth_file: control.StateSpace, height: float) -> Units:
        """"auto" internal units replaced by the SI-decade units that scale the case well: the
        time unit that puts the plant's poles near 1 rad/unit, the output unit that puts the
        reference ``height`` (file units) in [1, 1000)."""
        time, output = self.internal_time, self.internal_output
        if time == AUTO:
            poles = np.abs(np.linalg.eigvals(np.asarray(truth_file.A, float)))
            poles = poles[(poles > 0) & np.isfinite(poles)]
            rate = float(np.exp(np.mean(np.log(poles)))) if poles.size else 1.0
            rate /= self.size(self.time)  # rad/s
            time = min(family("time"), key=lambda t: abs(math.log10(rate * UNITS[t][1])))
        if output == AUTO:
            size = abs(height) * self.size(self.output)
            fam = family(self.quantity(self.output))
            output = min(fam, key=lambda t: abs(math.log10(size / UNITS[t][1]) - 1.5))
        return Units(self.time, self.output, self.input, time, output, self.internal_input,
                     self.defined)  # fmt: skip


def family(quantity: str) -> list[str]:
    """The unit names that measure ``quantity`` ("time", "length", ...)."""
    return [u for u, (q, _) in UNITS.items() if q == quantity]

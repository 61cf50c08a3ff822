"""Output (measurement) disturbances: the runout of a disk drive and its kin, and the sensor's
noise."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..exceptions import ParameterError

__all__ = ["MeasurementNoise", "Runout"]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Runout:
    """Output (measurement) disturbance ``w(t)`` switched on at ``t_on``: a constant plus
    cosines and sines, ``w = c + sum a cos(omega t) + sum b sin(omega t)`` for ``t >= t_on``.

    Frequencies are in rad per time unit.
    """

    t_on: float
    constant: float
    cos_terms: tuple[tuple[float, float], ...]
    sin_terms: tuple[tuple[float, float], ...]

    def __call__(self, t: ArrayLike) -> Array:
        """``w(t)`` (zero before ``t_on``)."""
        t = np.asarray(t, dtype=float)
        w = np.full(t.shape, self.constant)
        for a, om in self.cos_terms:
            w = w + a * np.cos(om * t)
        for b, om in self.sin_terms:
            w = w + b * np.sin(om * t)
        return np.where(t >= self.t_on, w, 0.0)


#: The noise stream's key beside the case's seed, so that it draws other numbers than the
#: Monte Carlo family of the same seed.
NOISE_STREAM = 0x6E6F6973


@dataclass(frozen=True)
class MeasurementNoise:
    """White noise on the measured output, one value per sample: ``w(t) = rms * n_k`` for
    ``t`` in ``[k ts, (k + 1) ts)``, n_k standard normal from ``seed``'s own stream (the same
    sequence for every run of a case, so runs stay reproducible and comparable). A sampled
    controller reads y once per sample, so this is the noise it sees; between the samples the
    value is held, as the sensor's reading is.
    """

    rms: float
    ts: float
    horizon: float
    seed: int
    values: Array = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rms) and self.rms >= 0.0):
            raise ParameterError(f"measurement noise: rms must be a finite number >= 0, got "
                                 f"{self.rms!r}")  # fmt: skip
        for name, value in (("ts", self.ts), ("horizon", self.horizon)):
            if not (math.isfinite(value) and value > 0.0):
                raise ParameterError(f"measurement noise: {name} must be a finite number > 0, "
                                     f"got {value!r}")  # fmt: skip
        count = int(np.ceil(self.horizon / self.ts)) + 2
        rng = np.random.default_rng([self.seed, NOISE_STREAM])
        object.__setattr__(self, "values", self.rms * rng.standard_normal(count))

    def __call__(self, t: ArrayLike) -> Array:
        """``w(t)``: the value of the sample ``t`` falls in (the last one past the horizon)."""
        t = np.asarray(t, dtype=float)
        k = np.floor(t / self.ts + 1e-9).astype(np.int64)
        return self.values[np.clip(k, 0, self.values.size - 1)]

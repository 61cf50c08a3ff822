"""Output (measurement) disturbances: the runout of a disk drive and its kin."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["Runout"]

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

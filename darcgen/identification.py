"""The output-error identifier's constants and the samples it fits at (method.md §23).

The gradient law moves theta_hat too slowly for a seek's parametric error, and the equation
error of the plant's ZOH model is biased by any measurement noise (its regressors hold y). The
identifier fits theta, and a factor (1 + w s) for each zero [reduction].fastest_zero removed,
to the samples so far by output error, the noise only in the residual, with the box as a
Gaussian prior; the emitted ``<name>_identify`` (C and NumPy) does the arithmetic, and this
module gives it its constants I and says when it runs.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from .exceptions import ParameterError
from .shape import Shape

__all__ = ["ARRAYS", "EINPUT", "ESTATE", "IDENTIFIER_DOCS", "REJECTED", "USED", "first_due",
           "identifier_slices", "identifier_vector", "is_due", "ni", "unknowns"]

#: Status codes of ``<name>_identify`` (C and NumPy; darcgen.emit.identify documents them).
USED, REJECTED, EINPUT, ESTATE = 0, 1, 2, 3

#: What each field of I holds, in order (``<name>_identifier``'s fields).
IDENTIFIER_DOCS = {
    "mean": "the prior's mean of phi = (-a, b, w): the box's centre, each removed zero's w",
    "sd": "the prior's standard deviation of phi: the box's half width, |w| for each w",
    "lo": "theta_min of theta's -a and b (a used fit is clipped into the box)",
    "hi": "theta_max of theta's -a and b",
    "sigma": "the RMS of the measurement noise (internal output units)",
    "accept": "a fit is used if its residual's RMS is at most accept * sigma",
    "margin": "and if every entry of phi is within (1 + 2 margin) sd of the mean",
    "h": "the input's hold: Ts / multirate (internal time units)",
}

#: The fields of I that are arrays (the others are one number each).
ARRAYS = ("mean", "sd", "lo", "hi")


def unknowns(shape: Shape, removed: int) -> tuple[int, int]:
    """(NAB, NPHI): theta's -a and b entries, and those plus one w per removed zero."""
    nab = shape.n + shape.m + 1
    return nab, nab + removed


def identifier_slices(shape: Shape, removed: int) -> dict[str, slice]:
    """Field -> slice of the flat I vector."""
    nab, nphi = unknowns(shape, removed)
    sizes = dict(zip(ARRAYS, (nphi, nphi, nab, nab), strict=True))
    out, start = {}, 0
    for key in IDENTIFIER_DOCS:
        size = sizes.get(key, 1)
        out[key] = slice(start, start + size)
        start += size
    return out


def ni(shape: Shape, removed: int) -> int:
    """Length of I (``NI``)."""
    return max(sl.stop for sl in identifier_slices(shape, removed).values())


def identifier_vector(shape: Shape, P: ArrayLike, zeros: ArrayLike, sigma: float,
                      accept: float, margin: float, h: float) -> np.ndarray:  # fmt: skip
    """I for a design's P and the real zeros its reduction removed (internal units).

    Raises
    ------
    ParameterError
        A removed zero that is not real and negative (its w = -1/z must be a lag's), the
        design model's numerator and those zeros above degree n - 1, or a setting that is not
        a finite positive number (margin: >= 0).
    """
    z = np.asarray(zeros, dtype=complex).reshape(-1)
    if np.any(z.imag != 0.0) or np.any(~(z.real < 0.0)):
        raise ParameterError(f"the identifier puts back real negative removed zeros only (each "
                             f"as a lag 1 - s/z), got {z.tolist()}: keep such zeros in the "
                             f"design model or go without the identifier")  # fmt: skip
    if shape.m + z.size > shape.n - 1:
        raise ParameterError(f"B(s) of degree {shape.m} with {z.size} zeros put back exceeds "
                             f"degree n - 1 = {shape.n - 1}: remove fewer zeros or go without "
                             f"the identifier")  # fmt: skip
    for what, value, least in (("sigma", sigma, 0.0), ("accept", accept, 0.0),
                               ("margin", margin, None), ("h", h, 0.0)):  # fmt: skip
        if not (np.isfinite(value) and (value >= 0.0 if least is None else value > least)):
            raise ParameterError(f"the identifier's {what} must be a finite number "
                                 f"{'>= 0' if least is None else '> 0'}, got {value!r}")
    p = np.asarray(P, dtype=float)
    if p.shape != (shape.np,):
        raise ParameterError(f"P has shape {p.shape}; shape {shape.tag} needs ({shape.np},)")
    nab, _ = unknowns(shape, z.size)
    sl = shape.param_slices
    lo, hi = p[sl["theta_min"]][:nab], p[sl["theta_max"]][:nab]
    w = -1.0 / z.real
    parts = {"mean": np.r_[0.5 * (lo + hi), w], "sd": np.r_[0.5 * (hi - lo), np.abs(w)],
             "lo": lo, "hi": hi, "sigma": [sigma], "accept": [accept], "margin": [margin],
             "h": [h]}  # fmt: skip
    return np.concatenate([np.asarray(parts[key], dtype=float) for key in IDENTIFIER_DOCS])


def is_due(sample: int, first: int, last: int, every: int, least: int) -> bool:
    """Whether the identifier fits at sample ``sample``: inside [first, last], on the grid of
    ``every`` samples from 0, and with at least ``least`` samples recorded."""
    return first <= sample <= last and sample % every == 0 and sample + 1 >= least


def first_due(first: int, last: int, every: int, least: int) -> int | None:
    """The first sample :func:`is_due` admits, or None when the window admits none."""
    start = max(first, least - 1)
    sample = -(-start // every) * every
    return sample if is_due(sample, first, last, every, least) else None

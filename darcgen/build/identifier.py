"""The emitted output-error identifier (``<name>_identify``, method.md §23) made callable:
its NumPy module, or its C compiled through the verified cache and called through ctypes.

Both give ``fit(I, y, u, rate, iterations, phi) -> (status, phi, theta, mean_square)``: the
simulator calls one of them at the samples the case says, as firmware calls the C."""

from __future__ import annotations

import ctypes
import types
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from ..identification import EINPUT, REJECTED, USED, ni, unknowns
from ..shape import Shape
from .compiler import compile_shared, load_shared
from .numpy_controller import module_from_text

__all__ = ["CIdentifier", "Fit", "IdentifierRun", "NumpyIdentifier"]

#: (status, phi after the fit, theta's -a and b or None, the residual's mean square or None).
Fit = tuple[int, np.ndarray, np.ndarray | None, float | None]

_P = ctypes.c_void_p


@dataclass(frozen=True)
class IdentifierRun:
    """The identifier in a sampled run: ``fit`` (a :meth:`NumpyIdentifier.fit` or
    :meth:`CIdentifier.fit`) is called at each sample that
    :func:`darcgen.identification.is_due` admits, with the samples and inputs so far and phi
    from the last fit (``start`` at first); a USED fit's theta replaces theta_hat's first
    entries, before that sample's step (method.md §23)."""

    fit: Callable[..., Fit]
    constants: np.ndarray
    start: np.ndarray
    first: int
    last: int
    every: int
    least: int
    iterations: int


class NumpyIdentifier:
    """``<name>_identify.py``'s ``identify``."""

    def __init__(self, module: types.ModuleType) -> None:
        self.module = module
        self.nab, self.nphi = int(module.NAB), int(module.NPHI)

    @classmethod
    def from_files(cls, files: Mapping[str, str], name: str) -> NumpyIdentifier:
        return cls(module_from_text(f"{name}_identify", files[f"{name}_identify.py"]))

    def fit(self, I: ArrayLike, y: ArrayLike, u: ArrayLike, rate: int,  # noqa: E741, N803
            iterations: int, phi: ArrayLike) -> Fit:  # fmt: skip
        status, phi_out, theta, mean_square = self.module.identify(I, y, u, rate, iterations,
                                                                   phi)  # fmt: skip
        return int(status), phi_out, theta, mean_square


class CIdentifier:
    """``<name>_identify.c``, compiled (double always) and bound."""

    def __init__(self, library: ctypes.CDLL, name: str, shape: Shape, removed: int) -> None:
        self.lib = library
        (self.nab, self.nphi), self.ni = unknowns(shape, removed), ni(shape, removed)
        self._fit = getattr(library, f"{name}_identify")
        self._fit.argtypes = [_P, _P, _P, ctypes.c_long, ctypes.c_int, ctypes.c_int, _P, _P, _P]
        self._fit.restype = ctypes.c_int

    @classmethod
    def from_files(cls, files: Mapping[str, str], name: str, shape: Shape,
                   removed: int) -> CIdentifier:  # fmt: skip
        """Compile the C pair of ``files`` (for ``shape`` and ``removed`` zeros; cached) and
        load it."""
        sources = {f: files[f] for f in (f"{name}_identify.h", f"{name}_identify.c")}
        return cls(load_shared(compile_shared(sources, f"{name}_identify")), name, shape, removed)

    def fit(self, I: ArrayLike, y: ArrayLike, u: ArrayLike, rate: int,  # noqa: E741, N803
            iterations: int, phi: ArrayLike) -> Fit:  # fmt: skip
        constants = np.ascontiguousarray(I, dtype=np.float64)
        ys = np.ascontiguousarray(y, dtype=np.float64).reshape(-1)
        us = np.ascontiguousarray(u, dtype=np.float64).reshape(-1)
        phi_out = np.array(phi, dtype=np.float64).reshape(-1)
        if constants.shape != (self.ni,) or phi_out.shape != (self.nphi,):
            raise ValueError(f"I has shape {constants.shape} and phi {phi_out.shape}; expected "
                             f"({self.ni},) and ({self.nphi},)")  # fmt: skip
        if ys.size and us.size < (ys.size - 1) * rate:  # the C would read past u: refused
            return EINPUT, phi_out, None, None  # as the NumPy module does
        theta, mean_square = np.zeros(self.nab), np.zeros(1)
        status = int(self._fit(constants.ctypes.data, ys.ctypes.data, us.ctypes.data, ys.size,
                               int(rate), int(iterations), phi_out.ctypes.data,
                               theta.ctypes.data, mean_square.ctypes.data))  # fmt: skip
        return (status, phi_out, theta if status == USED else None,
                float(mean_square[0]) if status in (USED, REJECTED) else None)  # fmt: skip

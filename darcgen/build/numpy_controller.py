"""A generated NumPy module (contract form (a)) as a runnable controller.

The module has rhs, law, init_chain and step (the discrete-time update the C code has as
``<name>_step``, emitted from the same template logic); :class:`NumpyController` checks its
sizes against its SHAPE, so the NumPy form runs wherever the compiled C does (and stands in for
it without a compiler).
"""

from __future__ import annotations

import importlib
import importlib.util
import os
import types
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ..discretization import DEFAULT_METHOD, check_method, step_discretization
from ..exceptions import ParameterError, ShapeError
from ..shape import Shape

__all__ = ["NumpyController", "load_module", "module_from_text"]

_MODULE_SIZES = ("NX", "NTHETA", "NYR", "NQ", "NSTEPS", "NP")
_MODULE_FUNCTIONS = ("rhs", "law", "init_chain", "step", "step_rk4")


class NumpyController:
    """A generated NumPy module (contract form (a)) as a :class:`Controller`.

    The module provides rhs, law, init_chain, step (the exact step of ``<name>_step``, given the
    discretization D) and step_rk4 (``<name>_step_rk4``), so both forms can be run in sampled
    mode; :meth:`step` fills D from P and dt.  All methods broadcast over a trailing batch axis like
    the module does.

    Parameters
    ----------
    module
        The module object (or anything with its attributes).

    Raises
    ------
    ShapeError
        The module's size constants or slices disagree with its SHAPE.
    """

    dtype = np.dtype(np.float64)

    def __init__(self, module: Any) -> None:
        try:
            shape = Shape(**dict(module.SHAPE))
        except AttributeError as exc:
            raise ShapeError(f"{module!r} is not a darcgen NumPy controller: {exc}") from exc
        expected = dict(zip(_MODULE_SIZES, (shape.nx, shape.ntheta, shape.nyr, shape.nq,
                                            shape.nsteps, shape.np), strict=True))  # fmt: skip
        for const, want in expected.items():
            got = getattr(module, const, None)
            if got != want:
                raise ShapeError(
                    f"module constant {const} = {got!r}; SHAPE {shape.tag} needs {want}"
                )
        for const, want_slices in (("STATE_SLICES", shape.state_slices),
                                   ("PARAM_SLICES", shape.param_slices)):  # fmt: skip
            got_slices = dict(getattr(module, const, {}))
            if got_slices != want_slices:
                raise ShapeError(f"module {const} = {got_slices!r}; SHAPE needs {want_slices!r}")
        missing = [fn for fn in _MODULE_FUNCTIONS if not callable(getattr(module, fn, None))]
        if missing:
            raise ShapeError(f"{module!r} lacks the contract's {', '.join(missing)}")
        self.module = module
        self._shape = shape
        self._q0 = np.zeros(0)

    @property
    def shape(self) -> Shape:
        return self._shape

    def _q(self, q: ArrayLike | None) -> ArrayLike:
        return self._q0 if q is None else q

    def rhs(
        self, x: ArrayLike, y: float, yr: ArrayLike, q: ArrayLike | None, P: ArrayLike
    ) -> tuple[np.ndarray, Any, np.ndarray]:
        """The module's ``rhs``."""
        xdot, u, z = self.module.rhs(x, y, yr, self._q(q), P)
        return np.asarray(xdot), u, np.asarray(z)

    def law(self, x: ArrayLike, y: float, yr: ArrayLike, q: ArrayLike | None, P: ArrayLike) -> Any:
        """The module's ``law``."""
        return self.module.law(x, y, yr, self._q(q), P)

    def init_chain(
        self, x: ArrayLike, y: float, yr: ArrayLike, q: ArrayLike | None, P: ArrayLike
    ) -> np.ndarray:
        """The module's ``init_chain``."""
        return np.asarray(self.module.init_chain(x, y, yr, self._q(q), P))

    def step(
        self,
        x: ArrayLike,
        y: float,
        yr: ArrayLike,
        q: ArrayLike | None,
        P: ArrayLike,
        dt: float,
        *,
        method: str = DEFAULT_METHOD,
    ) -> tuple[np.ndarray, Any]:
        """One sample as ``<name>_step`` (method ``"exact"``, D = the discretization of P at
        dt, per batch column) or ``<name>_step_rk4`` does it (x is not modified). A dt the
        step refuses, or a P whose K-filters have no discretization, gives a NaN D, so the
        module's guard refuses the sample as the C step does."""
        if check_method(method) == "rk4":
            x_next, u = self.module.step_rk4(x, y, yr, self._q(q), P, dt)
        else:
            D = step_discretization(self._shape, P, dt)
            x_next, u = self.module.step(x, y, yr, self._q(q), P, D)
        return np.asarray(x_next), u


def load_module(spec: Any) -> Any:
    """A generated NumPy module from a module object, an importable name or a ``.py`` path."""
    if isinstance(spec, str | os.PathLike) and (
        str(spec).endswith(".py") or os.sep in str(spec) or Path(spec).exists()
    ):
        path = Path(spec)
        mspec = importlib.util.spec_from_file_location(path.stem, path)
        if mspec is None or mspec.loader is None:
            raise ParameterError(f"cannot load a NumPy controller from {path}")
        module = importlib.util.module_from_spec(mspec)
        mspec.loader.exec_module(module)
        return module
    if isinstance(spec, str):
        try:
            if not spec or spec.startswith("."):
                raise ModuleNotFoundError(name=spec)  # import_module's ValueError, as the rest
            return importlib.import_module(spec)
        except ModuleNotFoundError as exc:
            if exc.name != spec:  # the module exists but needs another that does not: a bug
                raise
            raise ParameterError(f"no NumPy controller module named {spec!r} can be imported; "
                                 "give a file path or a module on sys.path") from None
    return spec


def module_from_text(name: str, text: str) -> types.ModuleType:
    """Execute rendered module text ``<name>.py`` as a fresh module (nothing on disk)."""
    module = types.ModuleType(name)
    exec(compile(text, f"{name}.py", "exec"), module.__dict__)  # noqa: S102
    return module

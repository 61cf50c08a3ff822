"""What the simulator needs from a controller: the :class:`Controller` protocol.

The compiled C (:class:`~darcgen.build.ctypes_controller.CController`) and the generated NumPy
module (:class:`~darcgen.build.numpy_controller.NumpyController`) both satisfy it, so one
simulator runs either.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike

from ..discretization import DEFAULT_METHOD
from ..shape import Shape

__all__ = ["Controller"]


@runtime_checkable
class Controller(Protocol):
    """What the simulator needs from a controller (contract.md, one plant at a time).

    ``rhs(x, y, yr, q, P) -> (xdot, u, z)``, ``law(...) -> u^(k)``,
    ``init_chain(...) -> x`` as in the contract, and ``step(x, y, yr, q, P, dt) -> (x_next, u)``
    with the semantics of ``<name>_step``: u is the plant input for the coming interval at the
    current (x, y); x_next is x after one RK4 step of rhs at held y, yr, q, with theta_hat
    clamped into its box.  ``step`` must not modify x.  ``q`` is ignored when NQ = 0.
    An optional ``dtype`` attribute (default float64) names the controller's real type; it sets
    the tolerance of the algebraic-loop solver.
    """

    @property
    def shape(self) -> Shape: ...

    def rhs(
        self, x: ArrayLike, y: float, yr: ArrayLike, q: ArrayLike | None, P: ArrayLike
    ) -> tuple[np.ndarray, float, np.ndarray]: ...

    def law(
        self, x: ArrayLike, y: float, yr: ArrayLike, q: ArrayLike | None, P: ArrayLike
    ) -> float: ...

    def init_chain(
        self, x: ArrayLike, y: float, yr: ArrayLike, q: ArrayLike | None, P: ArrayLike
    ) -> np.ndarray: ...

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
    ) -> tuple[np.ndarray, float]: ...

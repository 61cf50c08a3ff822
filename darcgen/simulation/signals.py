r"""The signals a simulation samples: the basis q(t), its response, and the sampling itself.

:func:`sample` evaluates reference, basis and disturbance signals on the simulator's grid. The
disturbance basis of method.md section 1 is known signals q_j(t) and what they do to y.

The plant is ``y = B/A u + D/A Lambda`` with ``Lambda = sum_j sigma_j q_j(t)``: the controller is
told the q_j (its ``q`` input) and D(s), and estimates the sigma_j. A simulation also needs the
truth side, the output ``D(s)/A(s) Lambda`` that the plant adds to y. Because the plant is linear
that output can be computed apart from the loop and added to the measured output, exactly: the
q_j are constants, cosines and sines, so ``(x, q)`` is an autonomous linear system and its output
at any time is one matrix exponential (no step size, no interpolation).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import expm

from ..exceptions import ParameterError
from ..plant import observer_form

__all__ = ["KINDS", "Basis", "LambdaResponse", "Signal", "sample"]

Array = NDArray[np.float64]
#: A signal of time: ``t -> values`` (whole arrays of t, or one instant at a time).
Signal = Callable[[Any], ArrayLike]

#: The signal kinds a basis function can be: 1, cos(omega t), sin(omega t).
KINDS = ("constant", "cos", "sin")


@dataclass(frozen=True)
class Basis:
    """``q_j(t)`` for ``t >= t_on`` (zero before): ``(kind, omega)`` pairs, omega in rad per
    time unit (ignored for "constant")."""

    terms: tuple[tuple[str, float], ...]
    t_on: float = 0.0

    def __post_init__(self) -> None:
        for kind, _ in self.terms:
            if kind not in KINDS:
                raise ParameterError(f"basis kind must be one of {', '.join(KINDS)}, got {kind!r}")

    @property
    def p(self) -> int:
        return len(self.terms)

    def __call__(self, t: ArrayLike) -> Array:
        """``q(t)``, shape ``(p,) + t.shape``."""
        t = np.asarray(t, dtype=float)
        rows = []
        for kind, omega in self.terms:
            if kind == "constant":
                value = np.ones_like(t)
            else:
                value = (np.cos if kind == "cos" else np.sin)(omega * t)
            rows.append(np.where(t >= self.t_on, value, 0.0))
        return np.array(rows).reshape((self.p,) + t.shape)

    def generator(self) -> tuple[Array, Array, Array]:
        """``(S, H, e0)``: ``e' = S e``, ``q(t) = H e(t)`` for ``t >= t_on``, ``e(t_on) = e0``.

        Each constant adds one state (``e' = 0``); each cosine or sine adds the pair
        ``(cos omega t, sin omega t)``, a rotation.
        """
        blocks: list[Array] = []
        rows: list[tuple[int, int]] = []  # (state index, which of the block) per q_j
        e0: list[float] = []
        for kind, omega in self.terms:
            start = len(e0)
            if kind == "constant":
                blocks.append(np.zeros((1, 1)))
                e0.append(1.0)
                rows.append((start, 0))
            else:
                blocks.append(np.array([[0.0, -omega], [omega, 0.0]]))
                e0 += [np.cos(omega * self.t_on), np.sin(omega * self.t_on)]
                rows.append((start, 0 if kind == "cos" else 1))
        size = len(e0)
        S = np.zeros((size, size))
        at = 0
        for block in blocks:
            k = block.shape[0]
            S[at : at + k, at : at + k] = block
            at += k
        H = np.zeros((self.p, size))
        for j, (start, offset) in enumerate(rows):
            H[j, start + offset] = 1.0
        return S, H, np.array(e0)


@dataclass(frozen=True)
class LambdaResponse:
    """``t -> [D(s)/A(s)] Lambda(t)`` with ``Lambda = sum_j sigma_j q_j`` and the filter at rest
    at ``t_on``: the plant's response to the disturbance, added to its measured output.

    ``a = [a_{n-1}, ..., a_0]`` and ``d = [d_l, ..., d_0]`` are the coefficients of A(s) and D(s)
    (method.md section 1; the realization is the observer form, F in row n - l).
    """

    a: tuple[float, ...]
    d: tuple[float, ...]
    sigma: tuple[float, ...]
    basis: Basis

    def __call__(self, t: ArrayLike) -> Array:
        t = np.asarray(t, dtype=float)
        A, F, C = observer_form(self.a, self.d)
        S, H, e0 = self.basis.generator()
        n, ne = A.shape[0], S.shape[0]
        M = np.zeros((n + ne, n + ne))
        M[:n, :n] = A
        M[:n, n:] = F @ (np.asarray(self.sigma, dtype=float)[None, :] @ H)
        M[n:, n:] = S
        start = np.concatenate([np.zeros(n), e0])
        flat = t.reshape(-1)
        tau = np.maximum(flat - self.basis.t_on, 0.0)
        unique, index = np.unique(tau, return_inverse=True)
        states = expm(unique[:, None, None] * M[None, :, :]) @ start
        y = (states[:, :n] @ C.reshape(-1))[index]
        return np.where(flat >= self.basis.t_on, y, 0.0).reshape(t.shape)


def sample(fn: Signal | None, t: np.ndarray, size: int | None, what: str) -> np.ndarray:
    """Evaluate a signal on a time grid: (size, len(t)), or (len(t),) for a scalar signal.

    The function is first called once with the whole array (fast for NumPy expressions); when
    that fails or gives the wrong shape, it is called per time point.
    """
    want = (len(t),) if size is None else (size, len(t))
    if fn is None or size == 0:
        return np.zeros(want)
    try:
        v = np.asarray(fn(t), dtype=float)
        if v.shape == want:
            return v
        if size is None and v.ndim == 0:  # a constant
            return np.full(want, float(v))
    except (TypeError, ValueError):
        pass
    one = () if size is None else (size,)
    vals = []
    for ti in t:
        v = np.asarray(fn(float(ti)), dtype=float)
        if v.shape != one and not (size is None and v.size == 1):
            raise ParameterError(f"{what}(t) has shape {v.shape}; expected {one}")
        vals.append(v.reshape(one))
    return np.stack(vals, axis=-1) if vals else np.zeros(want)

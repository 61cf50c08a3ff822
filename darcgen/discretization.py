"""The sample-exact matrices of the linear controller states (method.md §11).

eta, Psi_j and the block [lambda; u-chain] are linear filters driven by y, q_j and u (k = 0)
or u^(k) (k >= 1). With those inputs held over a sample, each advances exactly by one matrix:
for w' = M w + b v and v constant on [0, T],

    w(T) - w(0) = (expm(M T) - I) w(0) + (int_0^T expm(M s) ds b) v,

read off one exponential of the augmented matrix [[M, b], [0, 0]] T. The step stores
expm(M T) - I rather than expm(M T), so that the update is computed as a small increment (no
cancellation in x + dx, and the compensated float step of §12 still applies). The matrices
depend on k_obs, d_lambda and T only, so Python computes them once per (P, T) and the emitted
step reads them from a flat vector D (contract.md, "The discretization D").
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike

from .exceptions import ParameterError
from .shape import Shape

__all__ = ["DEFAULT_METHOD", "METHODS", "check_method", "discrete_slices", "discretization", "nd",
           "step_discretization"]

#: Sampled-step methods: the exact update of the linear parts (the C ``_step``) or classical
#: RK4 of the whole controller with y, yr, q held (``_step_rk4``, the former step).
METHODS = ("exact", "rk4")

#: The method Python's simulations use unless told otherwise. "rk4": the gains of the shipped
#: cases and of the VCM study were tuned for it, and with the exact step they lose the
#: sampled loop's accuracy (method.md §11 gives the numbers); "exact" waits for gains tuned
#: for it.
DEFAULT_METHOD = "rk4"

#: What each field of D holds (contract.md), in order.
DISCRETE_DOCS = {
    "ts": "the sample period T the matrices are for (internal time units)",
    "a_eta": "expm(A0 T) - I, row-major (eta and every Psi_j)",
    "g_eta": "int_0^T expm(A0 s) ds e_n (eta's input y)",
    "g_psi": "int_0^T expm(A0 s) ds F (Psi_j's input q_j)",
    "a_lam": "expm(M T) - I of [lambda; u-chain], row-major",
    "g_lam": "int_0^T expm(M s) ds b of [lambda; u-chain] (input u for k = 0, u^(k) else)",
}


def check_method(method: str) -> str:
    """``method`` if it is one of :data:`METHODS`.

    Raises
    ------
    ParameterError
        Any other value.
    """
    if method not in METHODS:
        raise ParameterError(f"step method must be one of {', '.join(METHODS)}, got {method!r}")
    return method


def discrete_slices(shape: Shape) -> dict[str, slice]:
    """Field -> slice of the flat D vector (``g_psi`` only when p > 0)."""
    n, nl = shape.n, shape.n + shape.k
    sizes = [("ts", 1), ("a_eta", n * n), ("g_eta", n)]
    sizes += [("g_psi", n)] if shape.p else []
    sizes += [("a_lam", nl * nl), ("g_lam", nl)]
    out, start = {}, 0
    for key, size in sizes:
        out[key] = slice(start, start + size)
        start += size
    return out


def nd(shape: Shape) -> int:
    """Length of D (``ND``)."""
    return max(sl.stop for sl in discrete_slices(shape).values())


def discretization(shape: Shape, P: ArrayLike, ts: float) -> np.ndarray:
    """D for parameters P and sample period ts; with P of shape (NP, B), D is (ND, B).

    Parameters
    ----------
    shape : Shape
        The design's shape.
    P : array_like
        Flat parameter vector (NP,) or a batch (NP, B).
    ts : float
        Sample period, > 0, in internal time units.

    Returns
    -------
    numpy.ndarray
        The flat D vector (contract.md), a fresh array.

    Raises
    ------
    ParameterError
        Wrong length of P, ts not finite and positive, or a non-finite k_obs / d_lambda.
    """
    p = np.asarray(P, dtype=float)
    if p.shape[:1] != (shape.np,) or p.ndim > 2:
        raise ParameterError(f"P has shape {p.shape}; shape {shape.tag} needs ({shape.np},)")
    if not (np.isfinite(ts) and ts > 0):
        raise ParameterError(f"need a finite sample period ts > 0, got {ts}")
    if p.ndim == 2:
        return np.stack([discretization(shape, col, ts) for col in p.T], axis=1)
    sl = shape.param_slices
    linear = p[sl["k_obs"]]
    if shape.p:
        linear = np.concatenate([linear, p[sl["d_lambda"]]])
    if not np.all(np.isfinite(linear)):
        raise ParameterError("k_obs and d_lambda must be finite to discretize the K-filters")
    return np.array(_cached(shape, linear.tobytes(), float(ts)))


def step_discretization(shape: Shape, P: ArrayLike, ts: float) -> np.ndarray:
    """D as a step receives it: :func:`discretization`, or all NaN when ts or P's K-filters
    have none (a ts <= 0, a NaN k_obs), so that the step's own guard refuses the sample (a NaN
    ts is an invalid input, status EINPUT) just as it refuses a bad dt."""
    try:
        return discretization(shape, P, ts)
    except ParameterError:
        return np.full(nd(shape), np.nan)


@lru_cache(maxsize=256)
def _cached(shape: Shape, linear: bytes, ts: float) -> np.ndarray:
    """D from the bytes of [k_obs, d_lambda] (cached: a simulation asks once per sample)."""
    n, k = shape.n, shape.k
    values = np.frombuffer(linear, dtype=float)
    a0 = np.eye(n, k=1)
    a0[:, 0] = -values[:n]
    e_n = np.eye(n)[:, -1]
    a_eta, g_eta = _zoh(a0, e_n, ts)
    parts = [np.array([ts]), a_eta.ravel(), g_eta]
    if shape.p:
        f = np.zeros(n)
        f[n - shape.l - 1 :] = values[n:]
        parts.append(_zoh(a0, f, ts)[1])
    m = np.zeros((n + k, n + k))
    m[:n, :n] = a0
    if k:
        m[n - 1, n] = 1.0  # lambda_n' gets u = u-chain[0]
        m[n:, n:] = np.eye(k, k=1)  # u-chain: u^(j)' = u^(j+1)
    a_lam, g_lam = _zoh(m, np.eye(n + k)[:, -1], ts)
    parts += [a_lam.ravel(), g_lam]
    out = np.concatenate(parts)
    out.setflags(write=False)
    return out


def _zoh(m: np.ndarray, b: np.ndarray, ts: float) -> tuple[np.ndarray, np.ndarray]:
    """(expm(m ts) - I, int_0^ts expm(m s) ds b). One exponential of [[m, I, b], [0, 0, 0]] ts
    gives Phi = int_0^ts expm(m s) ds and Phi b; expm(m ts) - I = m Phi is then formed without
    subtracting I (no cancellation when m ts is small)."""
    size = m.shape[0]
    aug = np.zeros((2 * size + 1, 2 * size + 1))
    aug[:size, :size], aug[:size, size : 2 * size], aug[:size, -1] = m, np.eye(size), b
    e = scipy.linalg.expm(aug * ts)
    return m @ e[:size, size : 2 * size], e[:size, -1]

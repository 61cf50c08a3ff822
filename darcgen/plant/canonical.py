"""The coefficients a, b of method.md section 1, theta, and the observer canonical form."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike, NDArray

from ..exceptions import ParameterError
from .realize import as_statespace

if TYPE_CHECKING:
    pass

__all__ = ["canonical_coefficients", "observer_form", "theta_true"]

# A Markov parameter C A^j B smaller than this relative to ||C|| ||A||^j ||B|| is taken as zero
# when the relative degree is determined.
_MARKOV_RTOL = 1e-10



# -- canonical coefficients (method.md section 1) ----------------------------------------------
def _relative_degree(a: NDArray[np.float64], b: NDArray[np.float64], c: NDArray[np.float64]) -> int:
    """Smallest rho >= 1 with C A^(rho-1) B nonzero (relative to the norms), or 0 if none."""
    n = a.shape[0]
    na = max(float(np.linalg.norm(a, 2)), 1e-300)
    scale = float(np.linalg.norm(b)) * float(np.linalg.norm(c))
    v = b.copy()
    for j in range(n):
        if abs(float((c @ v)[0, 0])) > _MARKOV_RTOL * scale * na**j:
            return j + 1
        v = a @ v
    return 0


def canonical_coefficients(sys: Any) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Coefficients of ``G(s) = B(s) / A(s)`` in the order of method.md section 1.

    ``A(s) = s^n + a_{n-1} s^{n-1} + ... + a_0`` is formed from the eigenvalues of the state
    matrix and ``B(s) = b_m s^m + ... + b_0`` from the ``m = n - rho`` finite transmission
    zeros and the first nonzero Markov parameter ``b_m = C A^(rho-1) B``. Working from roots
    rather than from ``ss2tf`` avoids the cancellation of an expanded determinant, but
    polynomial coefficients are still only meaningful in well-scaled units (method.md
    section 7): scale the plant first (:func:`scale_time`, :func:`scale_output`).

    Parameters
    ----------
    sys : control.StateSpace or control.TransferFunction
        Strictly proper SISO continuous-time model. It should be minimal: every state's
        eigenvalue enters ``A(s)``.

    Returns
    -------
    a : numpy.ndarray, shape (n,)
        ``[a_{n-1}, ..., a_0]``.
    b : numpy.ndarray, shape (m + 1,)
        ``[b_m, ..., b_0]``.

    Raises
    ------
    ParameterError
        Non-SISO, biproper (``D != 0``), zero-order, or identically zero models.

    Examples
    --------
    >>> a, b = canonical_coefficients(control.tf([2.0, 6.0], [1.0, 3.0, 2.0]))
    >>> np.round(a, 12), np.round(b, 12)
    (array([3., 2.]), array([2., 6.]))
    """
    ss = as_statespace(sys, "canonical_coefficients")
    if ss.ninputs != 1 or ss.noutputs != 1:
        raise ParameterError(
            f"canonical_coefficients needs a SISO model, got {ss.noutputs} outputs and "
            f"{ss.ninputs} inputs"
        )
    a_m, b_m, c_m, d_m = (np.asarray(x, dtype=float) for x in (ss.A, ss.B, ss.C, ss.D))
    n = a_m.shape[0]
    if n == 0:
        raise ParameterError("canonical_coefficients needs a model of order n >= 1, got n = 0")
    if d_m[0, 0] != 0.0:
        raise ParameterError(
            f"canonical_coefficients needs a strictly proper model (relative degree >= 1), "
            f"got feedthrough D = {d_m[0, 0]:g}"
        )
    rho = _relative_degree(a_m, b_m, c_m)
    if rho == 0:
        raise ParameterError("canonical_coefficients: the transfer function is identically zero")
    m = n - rho
    a_poly = np.real(np.poly(np.linalg.eigvals(a_m)))
    bm = float((c_m @ np.linalg.matrix_power(a_m, rho - 1) @ b_m)[0, 0])
    if m > 0:
        # Finite generalized eigenvalues of the Rosenbrock pencil; the rho infinite ones come
        # out huge or inf, so keep the m smallest.
        pencil = np.block([[a_m, b_m], [c_m, d_m]])
        mass = np.zeros((n + 1, n + 1))
        mass[:n, :n] = np.eye(n)
        alpha, beta = scipy.linalg.eigvals(pencil, mass, homogeneous_eigvals=True)
        with np.errstate(divide="ignore", invalid="ignore"):
            lam = np.where(np.abs(beta) > 0, alpha / np.where(beta == 0, 1, beta), np.inf)
        lam = lam[np.isfinite(lam)]
        zeros = lam[np.argsort(np.abs(lam))][:m]
        if zeros.size < m:  # pragma: no cover - a numerical breakdown of the QZ step
            raise ParameterError("canonical_coefficients: could not compute the plant's zeros")
        b_poly = bm * np.real(np.poly(zeros))
    else:
        b_poly = np.array([bm])
    return a_poly[1:].astype(float), b_poly.astype(float)


def theta_true(a: ArrayLike, b: ArrayLike, sigma: ArrayLike = ()) -> NDArray[np.float64]:
    """True parameter vector in method.md order, ``[-a_{n-1}..-a_0, b_m..b_0, sigma...]``.

    The order is fixed by method.md section 1 (it is the order of Gamma, the bounds and every
    generated array), so it is built in exactly one place.

    Parameters
    ----------
    a : array_like, shape (n,)
        ``[a_{n-1}, ..., a_0]`` as returned by :func:`canonical_coefficients`.
    b : array_like, shape (m + 1,)
        ``[b_m, ..., b_0]``.
    sigma : array_like, shape (p,), optional
        Disturbance amplitudes.

    Returns
    -------
    numpy.ndarray, shape (n + m + 1 + p,)

    Raises
    ------
    ParameterError
        If ``b`` is longer than ``a`` (improper) or any vector is not 1-D.
    """
    av = np.atleast_1d(np.asarray(a, dtype=float))
    bv = np.atleast_1d(np.asarray(b, dtype=float))
    sv = np.atleast_1d(np.asarray(sigma, dtype=float))
    if av.ndim != 1 or bv.ndim != 1 or sv.ndim != 1:
        raise ParameterError("theta_true needs 1-D coefficient vectors a, b and sigma")
    if not 1 <= bv.size <= av.size:
        raise ParameterError(
            f"theta_true needs 1 <= len(b) <= len(a) (relative degree >= 1), "
            f"got len(a) = {av.size}, len(b) = {bv.size}"
        )
    return np.concatenate([-av, bv, sv])


def observer_form(
    a: ArrayLike, b: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Observer canonical form (A, B, C) of ``B(s) / A(s)`` as in method.md section 1.

    Row ``i`` (1-based) of ``x' = A x + B u`` is ``x_{i+1} - a_{n-i} y + b_{n-i} u`` (the
    ``b`` term only for ``i >= rho``) and ``y = x_1``: the first column of ``A`` is
    ``-[a_{n-1}, ..., a_0]``, the superdiagonal is ones, ``B`` is ``[0]*(rho-1) + b``. This is
    the realization in which the K-filters of method.md section 2 are written, so it must
    match that text index for index.

    Parameters
    ----------
    a : array_like, shape (n,)
        ``[a_{n-1}, ..., a_0]``.
    b : array_like, shape (m + 1,)
        ``[b_m, ..., b_0]`` with ``m < n`` and ``b_m != 0``.

    Returns
    -------
    A : numpy.ndarray, shape (n, n)
    B : numpy.ndarray, shape (n, 1)
    C : numpy.ndarray, shape (1, n)

    Raises
    ------
    ParameterError
        If ``len(b) > len(a)``, ``b_m = 0`` or a coefficient is not finite.

    Examples
    --------
    >>> A, B, C = observer_form([3.0, 2.0], [1.0])
    >>> A
    array([[-3.,  1.],
           [-2.,  0.]])
    """
    av = np.atleast_1d(np.asarray(a, dtype=float))
    bv = np.atleast_1d(np.asarray(b, dtype=float))
    if av.ndim != 1 or bv.ndim != 1:
        raise ParameterError("observer_form needs 1-D coefficient vectors a and b")
    n, m = av.size, bv.size - 1
    if n < 1 or not 0 <= m < n:
        raise ParameterError(
            f"observer_form needs n >= 1 and 1 <= len(b) <= n (relative degree >= 1), "
            f"got len(a) = {n}, len(b) = {bv.size}"
        )
    if not (np.all(np.isfinite(av)) and np.all(np.isfinite(bv))):
        raise ParameterError("observer_form: coefficients must be finite")
    if bv[0] == 0.0:
        raise ParameterError("observer_form: the leading numerator coefficient b_m must be nonzero")
    rho = n - m
    a_m = np.diag(np.ones(n - 1), 1)
    a_m[:, 0] = -av
    b_m = np.zeros((n, 1))
    b_m[rho - 1 :, 0] = bv
    c_m = np.zeros((1, n))
    c_m[0, 0] = 1.0
    return a_m, b_m, c_m

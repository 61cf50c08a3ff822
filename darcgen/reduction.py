"""Model reduction: balanced realization, balanced truncation, optimal Hankel-norm approximation,
and the additive split that lets a plant with poles on or right of the imaginary axis be reduced.

The second stage of the pipeline (plant -> reduction -> design). The seed paper reduces its
12th-order VCM to 4th order by Glover's optimal Hankel-norm approximation before designing the
controller; a backstepping design of order 12 would be both huge and non-minimum phase.
python-control's own reducers need slycot, which darcgen does not require, so this module
implements them on numpy/scipy alone, for python-control StateSpace objects (MIMO-safe).

Plants with a rigid body (1/s^2), an integrator or an unstable pole have no Gramians. Their
reduction (:func:`reduction`) splits them additively, ``G = G_u + G_s``, keeps ``G_u`` (the poles
on or right of the imaginary axis) exactly and reduces the stable ``G_s``, whose error bound is
the one reported: ``||G - G_r||_inf = ||G_s - G_s,r||_inf <= bound``.

Numerical care. Real plants are badly scaled (the VCM's poles span 90 to 6.7e4 rad/s), and a
Gramian computed in the user's units can lose most of its digits. Every routine here therefore
works on an internally rescaled copy: time is measured in units of ``1 / rho(A)`` (so the
poles are O(1)), with ``A -> T A, B -> sqrt(T) B, C -> sqrt(T) C``, a change that leaves both
Gramians, the Hankel singular values and the H-infinity norm unchanged, and the state is
diagonally balanced by exact powers of two. Results are mapped back exactly.

References
----------
K. Glover, "All optimal Hankel-norm approximations of linear multivariable systems and their
L-infinity error bounds", Int. J. Control 39(6), 1984. K. Zhou, J. C. Doyle, K. Glover,
*Robust and Optimal Control*, Prentice Hall 1996, ch. 7-8. N. A. Bruinsma, M. Steinbuch,
"A fast algorithm to compute the H-infinity norm of a transfer function matrix", Systems &
Control Letters 14, 1990.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
import scipy.linalg
import scipy.optimize
from numpy.typing import NDArray

from .exceptions import ParameterError
from .plant import as_statespace

if TYPE_CHECKING:
    import control

__all__ = [
    "Reduction",
    "additive_split",
    "balanced_realization",
    "balanced_truncation",
    "growing_split",
    "hankel_norm",
    "hankel_norm_approx",
    "hankel_singular_values",
    "hinf_norm",
    "reduce",
    "reduction",
]

Array = NDArray[np.float64]

#: Hankel singular values at or below this fraction of the largest one are treated as zero:
#: the corresponding states are numerically uncontrollable or unobservable (the Gramian
#: factors are accurate to about eps * sigma_1 in absolute terms, so this keeps a margin).
HSV_RTOL = 1e-12

#: Two Hankel singular values closer than this (relative) are treated as one repeated value.
#: Glover's formulas divide by sigma_i^2 - sigma_{k+1}^2, so near-equal values must be grouped.
MULTIPLICITY_RTOL = 1e-8

#: A pole is split off as stable when its real part is below ``-SPLIT_RTOL * rho(A)``. A double
#: integrator in other coordinates has eigenvalues of about ``sqrt(eps) rho(A)`` either side of
#: 0, so the margin must be far above that; a stable pole inside it is merely kept exactly.
SPLIT_RTOL = 1e-6


# -- input checking and internal scaling -------------------------------------------------------
@dataclass(frozen=True)
class _Scaled:
    """A stable system in internal units, and how to map realizations back.

    ``a = T S^-1 A S``, ``b = sqrt(T) S^-1 B``, ``c = sqrt(T) C S`` with ``S`` a diagonal
    power-of-two balancing of ``A`` and ``T`` the power of four nearest ``1 / rho(A)`` (so that
    ``T`` and ``sqrt(T)`` scale exactly). A realization ``(a', b', c')`` in internal units
    corresponds to ``(a' / T, b' / sqrt(T), c' / sqrt(T))`` in user units (the ``S``
    similarity is absorbed into the state coordinates, which are new anyway).
    """

    a: Array
    b: Array
    c: Array
    d: Array
    t: float

    def back(self, a: Array, b: Array, c: Array, d: Array) -> control.StateSpace:
        import control

        rt = math.sqrt(self.t)
        return control.ss(a / self.t, b / rt, c / rt, d)


def _scaled(sys: Any, what: str) -> _Scaled:
    """Validate ``sys`` (continuous, stable, order >= 1) and rescale it internally."""
    ss = as_statespace(sys, what)
    a = np.asarray(ss.A, dtype=float)
    b = np.asarray(ss.B, dtype=float)
    c = np.asarray(ss.C, dtype=float)
    d = np.asarray(ss.D, dtype=float)
    if a.shape[0] == 0:
        raise ParameterError(f"{what} needs a model with at least one state, got a static gain")
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b)) and np.all(np.isfinite(c))):
        raise ParameterError(f"{what}: the model's matrices must be finite")
    eig = np.linalg.eigvals(a)
    worst = float(np.max(eig.real))
    if worst >= 0.0:
        raise ParameterError(
            f"{what} needs an asymptotically stable model; it has a pole with real part "
            f"{worst:.6g} >= 0"
        )
    # time unit ~ 1 / rho(A), rounded to a power of four so that the scaling itself is exact
    t = 4.0 ** round(-math.log(float(np.max(np.abs(eig))), 4))
    _, (scale, _) = scipy.linalg.matrix_balance(a, permute=False, separate=True)
    rt = math.sqrt(t)
    a_s = t * (a * scale[None, :]) / scale[:, None]
    b_s = rt * b / scale[:, None]
    c_s = rt * c * scale[None, :]
    return _Scaled(a_s, b_s, c_s, d, t)


def _lyapunov_factor(a: Array, b: Array) -> Array:
    """Real square factor ``L`` of the solution of ``A P + P A^T + B B^T = 0`` (``P = L L^T``).

    Hammarling's method: it computes the factor directly instead of factoring ``P``. Factoring
    a computed ``P`` (Cholesky or eigen-decomposition) resolves its small eigen-directions only
    to ``sqrt(eps)``, which caps the accuracy of small Hankel singular values at about
    ``1e-8 sigma_1``; the direct factor is accurate to ``eps``, which is what makes, e.g., the
    Hankel norm of an approximation error (all HSVs equal, far below ``sigma_1`` of the
    realization it is built from) come out right.

    Works on the complex Schur form ``A = Z S Z^H``, ``S`` upper triangular: with
    ``U = [[U11, u12], [0, u22]]``, ``P~ = U U^H`` and ``B~ = Z^H B = [B1; b2]``, the last
    row/column of the Lyapunov equation gives

        u22 = ||b2|| / sqrt(-2 Re s22)
        (S11 + conj(s22) I) u12 = -(s12 u22 + B1 b2^H / conj(u22))

    and the leading block is the same equation for ``S11`` with ``B1 - u12 b2 / u22``. The
    complex factor ``Z U`` is made real by a QR step (``Re(L L^H) = P`` since ``P`` is real).
    """
    n = a.shape[0]
    s, z = scipy.linalg.schur(a.astype(complex), output="complex")
    bt = z.conj().T @ b.astype(complex)
    u = np.zeros((n, n), dtype=complex)
    for j in range(n - 1, -1, -1):
        b2 = bt[j].copy()
        nb = float(np.linalg.norm(b2))
        if nb == 0.0:
            continue
        u22 = nb / math.sqrt(-2.0 * s[j, j].real)
        u[j, j] = u22
        if j == 0:
            break
        rhs = -(s[:j, j] * u22 + bt[:j] @ b2.conj() / np.conj(u22))
        u12 = scipy.linalg.solve_triangular(s[:j, :j] + np.conj(s[j, j]) * np.eye(j), rhs)
        u[:j, j] = u12
        bt[:j] -= np.outer(u12, b2 / u22)
    lc = z @ u
    r = np.linalg.qr(np.hstack([lc.real, lc.imag]).T, mode="r")
    return np.asarray(r).T


def _gramian_factors(a: Array, b: Array, c: Array) -> tuple[Array, Array]:
    """Factors ``Lc``, ``Lo`` with ``P = Lc Lc^T`` and ``Q = Lo Lo^T`` (see _lyapunov_factor)."""
    return _lyapunov_factor(a, b), _lyapunov_factor(a.T, c.T)


def _balance(sc: _Scaled, tol: float) -> tuple[Array, Array, Array, Array]:
    """Square-root balancing in internal units.

    Returns ``(a, b, c, hsv)`` of the balanced realization of the states whose HSV exceeds
    ``tol * sigma_1`` (so the result is minimal), and the full vector of ``n`` HSVs.
    """
    lc, lo = _gramian_factors(sc.a, sc.b, sc.c)
    u, s, vt = np.linalg.svd(lo.T @ lc)
    if s[0] == 0.0:
        raise ParameterError("the model has no controllable and observable state (G = D)")
    r = int(np.sum(s > tol * s[0]))
    si = 1.0 / np.sqrt(s[:r])
    t_mat = lc @ vt[:r].T * si[None, :]
    ti_mat = si[:, None] * (u[:, :r].T @ lo.T)
    return ti_mat @ sc.a @ t_mat, ti_mat @ sc.b, sc.c @ t_mat, s


# -- public API --------------------------------------------------------------------------------
def hankel_singular_values(sys: Any) -> Array:
    """Hankel singular values ``sigma_1 >= ... >= sigma_n`` of a stable model.

    They are the square roots of the eigenvalues of ``P Q`` (controllability and observability
    Gramians), invariant under state transformations and under the time rescaling used
    internally; the paper calls them the "joint Gramians" of the balanced realization.

    Parameters
    ----------
    sys : control.StateSpace or control.TransferFunction
        Continuous-time, asymptotically stable.

    Returns
    -------
    numpy.ndarray, shape (n,)
        Descending, accurate to about ``eps * sigma_1`` in absolute terms (Hammarling
        factors); uncontrollable or unobservable states give values at that level, not
        exactly zero.

    Raises
    ------
    ParameterError
        If ``sys`` is unstable, discrete-time or a static gain.
    """
    sc = _scaled(sys, "hankel_singular_values")
    lc, lo = _gramian_factors(sc.a, sc.b, sc.c)
    return np.asarray(np.linalg.svd(lo.T @ lc, compute_uv=False), dtype=np.float64)


def balanced_realization(sys: Any, tol: float = HSV_RTOL) -> tuple[control.StateSpace, Array]:
    """Balanced realization (square-root method) and the Hankel singular values.

    In the returned coordinates both Gramians equal ``diag(hsv)``, which is what balanced
    truncation and Glover's formulas require, and what makes a realization well conditioned
    regardless of the units it was given in.

    Parameters
    ----------
    sys : control.StateSpace or control.TransferFunction
        Continuous-time, asymptotically stable.
    tol : float, optional
        States with ``sigma_i <= tol * sigma_1`` are removed (they are numerically
        uncontrollable or unobservable), so the result is minimal; its order is
        ``len(hsv)``.

    Returns
    -------
    balanced : control.StateSpace
        Same transfer function (same ``D``), state ordered by decreasing HSV.
    hsv : numpy.ndarray
        The HSVs of the returned states, descending.

    Raises
    ------
    ParameterError
        If ``sys`` is unstable, discrete-time or a static gain, or ``G - D`` is zero.

    Examples
    --------
    >>> g = control.ss([[-1.0]], [[2.0]], [[3.0]], [[0.0]])
    >>> bal, hsv = balanced_realization(g)
    >>> round(float(hsv[0]), 12)  # |b c| / (2 |a|)
    3.0
    """
    sc = _scaled(sys, "balanced_realization")
    a, b, c, s = _balance(sc, tol)
    r = a.shape[0]
    return sc.back(a, b, c, sc.d), s[:r].copy()


def hankel_norm(sys: Any) -> float:
    """Hankel norm ``||G||_H = sigma_1`` of a stable model (the largest HSV).

    It measures how much past input energy can show up as future output energy, and it is the
    norm in which Glover's approximation is optimal.

    Raises
    ------
    ParameterError
        If ``sys`` is unstable, discrete-time or a static gain.
    """
    return float(hankel_singular_values(sys)[0])


def _split_order(hsv: Array, order: int, what: str) -> tuple[int, int]:
    """Check that ``order`` does not split a repeated HSV; return ``(order, multiplicity)``."""
    sigma = hsv[order]
    same = np.flatnonzero(np.abs(hsv - sigma) <= MULTIPLICITY_RTOL * sigma)
    lo, hi = int(same[0]), int(same[-1]) + 1
    if lo < order:
        raise ParameterError(
            f"{what}: order {order} splits a repeated Hankel singular value "
            f"(sigma_{lo + 1} = ... = sigma_{hi} = {sigma:.6g}); use order {lo} or {hi}"
        )
    return order, hi - order


def _check_order(order: Any, n: int, what: str) -> int:
    if isinstance(order, bool) or not isinstance(order, int | np.integer):
        raise ParameterError(f"{what}: order must be an integer, got {order!r}")
    order = int(order)
    if not 1 <= order < n:
        raise ParameterError(f"{what}: order must be in 1..n-1 = {n - 1}, got {order}")
    return order


def balanced_truncation(sys: Any, order: int) -> control.StateSpace:
    """Balanced truncation to ``order`` states.

    Keeps the ``order`` states of largest HSV in balanced coordinates (and ``D``). The result
    is stable, balanced, and obeys ``||G - G_r||_inf <= 2 (sigma_{r+1} + ... + sigma_n)``
    (distinct values counted once), with the error concentrated at high frequency.

    Parameters
    ----------
    sys : control.StateSpace or control.TransferFunction
        Continuous-time, asymptotically stable, order ``n``.
    order : int
        ``1 <= order < n``; must not split a repeated HSV.

    Returns
    -------
    control.StateSpace

    Raises
    ------
    ParameterError
        Invalid order, unstable model, or an order inside a repeated HSV.
    """
    sc = _scaled(sys, "balanced_truncation")
    return _truncate(sc, _check_order(order, sc.a.shape[0], "balanced_truncation"))[0]


def _distinct_sum(hsv: Array) -> float:
    """Sum of the values of ``hsv`` (descending), a repeated value counted once."""
    total, last = 0.0, None
    for sigma in map(float, hsv):
        if last is None or last - sigma > MULTIPLICITY_RTOL * last:
            total += sigma
        last = sigma
    return total


def _truncate(sc: _Scaled, order: int) -> tuple[control.StateSpace, float]:
    """Balanced truncation of a scaled model to ``order >= 0`` states, and its bound
    ``2 (sigma_{r+1} + ... + sigma_n)`` on ``||G - G_r||_inf`` (distinct values once)."""
    a, b, c, s = _balance(sc, HSV_RTOL)
    nmin = a.shape[0]
    if order >= nmin:  # the minimal part is already small enough: exact up to the dropped HSVs
        return sc.back(a, b, c, sc.d), 2.0 * _distinct_sum(s[nmin:])
    _split_order(s[:nmin], order, "balanced_truncation")
    return (sc.back(a[:order, :order], b[:order], c[:, :order], sc.d),
            2.0 * _distinct_sum(s[order:]))  # fmt: skip


def _glover(
    a: Array, b: Array, c: Array, d: Array, hsv: Array, order: int
) -> tuple[Array, Array, Array, Array, float]:
    """Glover's all-pass dilation ``G_hat`` of a balanced ``(a, b, c, d)`` (ZDG Thm 8.5).

    With ``Sigma = diag(Sigma_1, sigma I_r)``, ``sigma = sigma_{k+1}`` of multiplicity ``r``,
    ``Gamma = Sigma_1^2 - sigma^2 I`` and a unitary ``U`` with ``B_2 = -C_2^T U``:

        A_hat = Gamma^-1 (sigma^2 A11^T + Sigma_1 A11 Sigma_1 - sigma C1^T U B1^T)
        B_hat = Gamma^-1 (Sigma_1 B1 + sigma C1^T U)
        C_hat = C1 Sigma_1 + sigma U B1^T
        D_hat = D - sigma U

    ``G - G_hat`` is all-pass with gain ``sigma``; ``A_hat`` has ``k`` stable and
    ``n - k - r`` antistable eigenvalues. Non-square systems are padded with zero inputs or
    outputs (which changes no Gramian) so that ``U`` can be unitary, and cut back afterwards.
    """
    n = a.shape[0]
    p, m = c.shape[0], b.shape[1]
    q = max(p, m)
    bq = np.zeros((n, q))
    bq[:, :m] = b
    cq = np.zeros((q, n))
    cq[:p, :] = c
    dq = np.zeros((q, q))
    dq[:p, :m] = d
    k, r = _split_order(hsv, order, "hankel_norm_approx")
    sigma = float(np.mean(hsv[k : k + r]))
    i1 = np.r_[0:k, k + r : n]
    i2 = np.r_[k : k + r]
    a11 = a[np.ix_(i1, i1)]
    b1, b2 = bq[i1], bq[i2]
    c1, c2 = cq[:, i1], cq[:, i2]
    s1 = hsv[i1]
    # U: the orthogonal Procrustes solution of min ||C2^T U + B2||, exact when B2 B2^T = C2^T C2.
    w, _, vt = np.linalg.svd(-c2 @ b2)
    u = w @ vt
    gam = s1**2 - sigma**2
    a_hat = (sigma**2 * a11.T + s1[:, None] * a11 * s1[None, :] - sigma * c1.T @ u @ b1.T) / gam[
        :, None
    ]
    b_hat = (s1[:, None] * b1 + sigma * c1.T @ u) / gam[:, None]
    c_hat = c1 * s1[None, :] + sigma * u @ b1.T
    d_hat = dq - sigma * u
    return a_hat, b_hat[:, :m], c_hat[:p], d_hat[:p, :m], sigma


def _split(
    a: Array, b: Array, c: Array, first: Callable[[float, float], bool]
) -> tuple[tuple[Array, Array, Array], tuple[Array, Array, Array]]:
    """``(a, b, c)`` as two decoupled subsystems, by an ordered real Schur form and a Sylvester
    solve; the eigenvalues for which ``first(re, im)`` holds go to the first.

    ``Z^T a Z = [[T11, T12], [0, T22]]``; the similarity ``[[I, X], [0, I]]`` with
    ``T11 X - X T22 = -T12`` removes ``T12``, which splits the transfer function exactly into
    the sum of the two parts (the Sylvester equation is uniquely solvable since the two spectra
    are disjoint).
    """
    n = a.shape[0]
    if n == 0:
        return (a, b, c), (a, b, c)
    t, z, sdim = scipy.linalg.schur(a, output="real", sort=first)
    bz = z.T @ b
    cz = c @ z
    t11, t12, t22 = t[:sdim, :sdim], t[:sdim, sdim:], t[sdim:, sdim:]
    if sdim in (0, n):
        return (t11, bz[:sdim], cz[:, :sdim]), (t22, bz[sdim:], cz[:, sdim:])
    x = scipy.linalg.solve_sylvester(t11, -t22, -t12)
    first_part = (t11, bz[:sdim] - x @ bz[sdim:], cz[:, :sdim])
    return first_part, (t22, bz[sdim:], cz[:, sdim:] + cz[:, :sdim] @ x)


def _stable_part(a: Array, b: Array, c: Array, expect: int) -> tuple[Array, Array, Array]:
    """Stable part of Glover's all-pass dilation (see :func:`_split`), which must have
    ``expect`` states."""
    stable, _ = _split(a, b, c, lambda re, im: re < 0.0)
    if stable[0].shape[0] != expect:
        raise ParameterError(
            f"hankel_norm_approx: the all-pass dilation has {stable[0].shape[0]} stable poles, "
            f"expected {expect}; the Hankel singular values are too close to separate "
            "numerically"
        )
    return stable


def hankel_norm_approx(
    sys: Any, order: int, feedthrough: Literal["optimal", "none"] = "optimal"
) -> control.StateSpace:
    """Glover's optimal Hankel-norm approximation of order ``order`` (its stable part).

    Balanced realization, all-pass dilation with ``sigma_{k+1}`` (any multiplicity; see
    :func:`_glover`), then the stable part of the dilation. The result ``G_k`` satisfies

    - ``||G - G_k||_H = sigma_{k+1}``, the smallest possible for any stable order-``k`` model;
    - ``||G - G_k - D_k||_inf <= sigma_{k+1} + 2 (sigma_{k+r+1} + ... + sigma_n)`` with
      Glover's feedthrough ``D_k = D - sigma_{k+1} U`` (``feedthrough="optimal"``), which is
      below ``2 (sigma_{k+1} + ...)`` (Glover 1984, ZDG ch. 8).

    Parameters
    ----------
    sys : control.StateSpace or control.TransferFunction
        Continuous-time, asymptotically stable, order ``n``.
    order : int
        ``k``, with ``1 <= k < n``; must not split a repeated HSV.
    feedthrough : {"optimal", "none"}
        ``"optimal"`` keeps Glover's ``D - sigma_{k+1} U`` (best H-infinity error for this
        method); ``"none"`` sets ``D = 0`` so the reduced model is strictly proper, as needed
        by a backstepping design (the seed's reduced VCM has relative degree 1).

    For a MIMO model with ``r`` smaller than the number of inputs/outputs, ``U`` is not unique
    (every choice is optimal); the orthogonal Procrustes solution used here is deterministic.
    Accuracy: Glover's formulas build ``G - G_k`` as a difference of terms of size
    ``sigma_1``, so the error of the computed ``G_k`` relative to ``sigma_{k+1}`` grows like
    ``eps (sigma_1 / sigma_{k+1})^2`` (measured: below 1e-8 for ratios up to 1e4; the VCM's
    ``sigma_1 / sigma_5`` is 34).

    Returns
    -------
    control.StateSpace
        Order ``order``, returned in balanced coordinates (well conditioned). If ``sys`` is
        not minimal and its minimal order is ``<= order``, the minimal balanced realization
        (exact) is returned instead.

    Raises
    ------
    ParameterError
        Invalid order or option, unstable model, or an order inside a repeated HSV.

    Examples
    --------
    >>> g = control.ss(control.tf([1.0], [1.0, 3.0, 2.0]))  # HSVs (sqrt(17) +- 3) / 24
    >>> gk = hankel_norm_approx(g, 1)
    >>> round(hankel_norm(g - gk), 12)  # sigma_2
    0.046796067734
    """
    _check_feedthrough(feedthrough)
    sc = _scaled(sys, "hankel_norm_approx")
    return _hankel(sc, _check_order(order, sc.a.shape[0], "hankel_norm_approx"), feedthrough)[0]


def _hankel(sc: _Scaled, order: int, feedthrough: str) -> tuple[control.StateSpace, float]:
    """:func:`hankel_norm_approx` of a scaled model to ``order >= 0`` states, and the bound
    ``sigma_{k+1} + 2 (sigma_{k+r+1} + ... + sigma_n) + ||D_k - D_r||`` on
    ``||G - G_r||_inf``, ``D_r`` the feedthrough returned (Glover's ``D_k``, or 0)."""
    a, b, c, s = _balance(sc, HSV_RTOL)
    nmin = a.shape[0]
    if order >= nmin:
        d = sc.d if feedthrough == "optimal" else np.zeros_like(sc.d)
        return sc.back(a, b, c, d), 2.0 * _distinct_sum(s[nmin:]) + _norm2(sc.d - d)
    a_hat, b_hat, c_hat, d_hat, sigma = _glover(a, b, c, sc.d, s[:nmin], order)
    r = _split_order(s[:nmin], order, "hankel_norm_approx")[1]
    a_k, b_k, c_k = _stable_part(a_hat, b_hat, c_hat, order)
    d_k = d_hat if feedthrough == "optimal" else np.zeros_like(d_hat)
    bound = sigma + 2.0 * _distinct_sum(s[order + r :]) + _norm2(d_hat - d_k)
    if order == 0:
        return sc.back(a_k, b_k, c_k, d_k), bound
    # Re-balance the result (still in internal units, where it is well scaled): Schur
    # coordinates are orthogonal but not balanced, and balanced ones are what later stages want.
    try:
        a_b, b_b, c_b, _ = _balance(_Scaled(a_k, b_k, c_k, d_k, 1.0), HSV_RTOL)
    except (ParameterError, np.linalg.LinAlgError):  # pragma: no cover - degenerate result
        a_b = np.zeros((0, 0))
    if a_b.shape[0] != order:  # pragma: no cover - numerically non-minimal: keep Schur form
        return sc.back(a_k, b_k, c_k, d_k), bound
    return sc.back(a_b, b_b, c_b, d_k), bound


def _check_feedthrough(feedthrough: Any) -> None:
    if feedthrough not in ("optimal", "none"):
        raise ParameterError(
            f"hankel_norm_approx: feedthrough must be 'optimal' or 'none', got {feedthrough!r}"
        )


def _norm2(m: Array) -> float:
    return float(np.linalg.norm(m, 2)) if m.size else 0.0


@dataclass(frozen=True)
class Reduction:
    """A reduced model ``G_r = G_u + G_s,r`` and what it is made of.

    Attributes
    ----------
    model : control.StateSpace
        ``G_r``: the kept part's states first, then the reduced stable part's.
    unstable : control.StateSpace
        ``G_u``, the poles on or right of the imaginary axis (rigid body, integrators, unstable
        poles), strictly proper, kept exactly; zero states for a stable model.
    stable, stable_reduced : control.StateSpace
        ``G_s`` (with the feedthrough) and its reduction ``G_s,r``.
    bound : float
        ``||G_s - G_s,r||_inf <= bound`` (method.md §16), which is also ``||G - G_r||_inf``'s.
    hsv : numpy.ndarray
        The Hankel singular values of ``G_s``.
    """

    model: control.StateSpace
    unstable: control.StateSpace
    stable: control.StateSpace
    stable_reduced: control.StateSpace
    bound: float
    hsv: Array


def additive_split(sys: Any) -> tuple[control.StateSpace, control.StateSpace]:
    """``G = G_u + G_s``: the poles on or right of the imaginary axis, and the stable rest.

    A pole counts as stable when its real part is below ``-SPLIT_RTOL rho(A)``, so a double
    integrator in any coordinates stays whole in ``G_u``. ``G_u`` is strictly proper; ``G_s``
    has the feedthrough. A stable model is returned as it is (with an empty ``G_u``); else the
    state is balanced by exact powers of two first.

    Parameters
    ----------
    sys : control.StateSpace or control.TransferFunction
        Continuous-time.

    Returns
    -------
    unstable, stable : control.StateSpace
        Either may have zero states.

    Raises
    ------
    ParameterError
        If ``sys`` is discrete-time or its matrices are not finite.

    Examples
    --------
    >>> g_u, g_s = additive_split(control.tf([1.0], [1.0, 1.0, 0.0]))  # 1/s - 1/(s + 1)
    >>> g_u.nstates, g_s.nstates
    (1, 1)
    """
    import control

    ss = as_statespace(sys, "additive_split")
    a, b, c, d = (np.asarray(m, dtype=float) for m in (ss.A, ss.B, ss.C, ss.D))
    if not all(np.all(np.isfinite(m)) for m in (a, b, c, d)):
        raise ParameterError("additive_split: the model's matrices must be finite")
    empty = control.ss(np.zeros((0, 0)), np.zeros((0, b.shape[1])), np.zeros((c.shape[0], 0)),
                       np.zeros_like(d))  # fmt: skip
    if a.shape[0] == 0:
        return empty, ss
    eig = np.linalg.eigvals(a)
    limit = -SPLIT_RTOL * float(np.max(np.abs(eig)))
    if np.all(eig.real < limit):  # stable: the model as it is
        return empty, ss
    _, (scale, _) = scipy.linalg.matrix_balance(a, permute=False, separate=True)
    a, b, c = (a * scale[None, :]) / scale[:, None], b / scale[:, None], c * scale[None, :]
    (a_u, b_u, c_u), (a_s, b_s, c_s) = _split(a, b, c, lambda re, im: re >= limit)
    return control.ss(a_u, b_u, c_u, np.zeros_like(d)), control.ss(a_s, b_s, c_s, d)


def growing_split(unstable: control.StateSpace,
                  scale: float) -> tuple[control.StateSpace, control.StateSpace]:  # fmt: skip
    """``G_u = G_0 + G_r`` of :func:`additive_split`'s ``G_u``: the poles on the imaginary axis
    (real part within ``SPLIT_RTOL * scale`` of it: a rigid body, an integrator) and those right
    of it (a magnetic levitation's unstable pole), so that a plant family can move the latter and
    keep the former. ``scale`` is the whole plant's spectral radius: a double integrator's
    eigenvalues scatter by about ``sqrt(eps)`` of it, not of ``G_u``'s own, which may be that
    scatter alone. Either part may have zero states; both are strictly proper."""
    import control

    a, b, c = (np.asarray(m, dtype=float) for m in (unstable.A, unstable.B, unstable.C))
    limit = SPLIT_RTOL * scale
    d = np.zeros((c.shape[0], b.shape[1]))
    if a.shape[0] == 0 or np.all(np.linalg.eigvals(a).real <= limit):  # G_u as it is
        return unstable, control.ss(np.zeros((0, 0)), np.zeros((0, b.shape[1])),
                                    np.zeros((c.shape[0], 0)), d)  # fmt: skip
    (a0, b0, c0), (ar, br, cr) = _split(a, b, c, lambda re, im: re <= limit)
    return control.ss(a0, b0, c0, d), control.ss(ar, br, cr, d)


def reduction(sys: Any, order: int, method: str = "hankel", **options: Any) -> Reduction:
    """Reduce a model to ``order`` states, keeping its poles on or right of the axis exactly.

    A stable model is reduced as it is. Otherwise :func:`additive_split` gives
    ``G = G_u + G_s``; ``G_u`` (``n_u`` states) is kept and ``G_s`` reduced to
    ``order - n_u`` states (to its feedthrough alone when that is 0).

    Parameters
    ----------
    sys : control.StateSpace or control.TransferFunction
        Continuous-time, order ``n``.
    order : int
        ``n_u <= order < n``.
    method : {"hankel", "balanced"}
        ``"hankel"``: :func:`hankel_norm_approx` (accepts ``feedthrough``);
        ``"balanced"``: :func:`balanced_truncation` (no options).
    **options
        Passed to the method; unknown names are an error, not silently ignored.

    Returns
    -------
    Reduction
        The model and the error bound of its stable part.

    Raises
    ------
    ParameterError
        Unknown method or option, invalid order, an order below ``n_u``.

    Examples
    --------
    >>> g = control.tf([1.0], [1.0, 3.0, 2.0, 0.0])  # an integrator and two stable poles
    >>> r = reduction(g, 2, method="balanced")
    >>> r.unstable.nstates, r.model.nstates
    (1, 2)
    """
    import control

    allowed = {"hankel": {"feedthrough"}, "balanced": set()}
    if method not in allowed:
        raise ParameterError(f"reduce: unknown method {method!r}; use 'hankel' or 'balanced'")
    unknown = sorted(set(options) - allowed[method])
    if unknown:
        raise ParameterError(f"reduce: method {method!r} has no option {unknown[0]!r}")
    feedthrough = options.get("feedthrough", "optimal")
    _check_feedthrough(feedthrough)
    ss = as_statespace(sys, "reduce")
    order = _check_order(order, ss.nstates, "reduce")
    unstable, stable = additive_split(ss)
    n_u = unstable.nstates
    if order < n_u:
        raise ParameterError(
            f"reduce: order {order} is below the {n_u} poles on or right of the imaginary axis, "
            f"which are kept exactly; use order >= {n_u}"
        )
    sc = _scaled(stable if n_u else ss, "reduce")
    if method == "hankel":
        reduced, bound = _hankel(sc, order - n_u, feedthrough)
    else:
        reduced, bound = _truncate(sc, order - n_u)
    if n_u:
        model = control.ss(
            scipy.linalg.block_diag(unstable.A, reduced.A),
            np.vstack([unstable.B, reduced.B]),
            np.hstack([unstable.C, reduced.C]),
            reduced.D,
        )
    else:
        model, stable = reduced, ss
    lc, lo = _gramian_factors(sc.a, sc.b, sc.c)
    hsv = np.asarray(np.linalg.svd(lo.T @ lc, compute_uv=False), dtype=np.float64)
    return Reduction(model, unstable, stable, reduced, bound, hsv)


def reduce(
    sys: Any, order: int, method: str = "hankel", **options: Any
) -> control.StateSpace:
    """Reduce a model to ``order`` states: :func:`reduction`'s model.

    A single entry point so that case files and the CLI name the method as a string. See
    :func:`reduction` for the parameters; poles on or right of the imaginary axis are kept.

    Returns
    -------
    control.StateSpace

    Raises
    ------
    ParameterError
        Unknown method or option, invalid order, an order below the kept poles' count.

    Examples
    --------
    >>> g = control.ss(control.tf([1.0], [1.0, 3.0, 2.0]))
    >>> reduce(g, 1, method="balanced").nstates
    1
    """
    return reduction(sys, order, method, **options).model


def without_fast_zeros(sys: Any, limit: float
                       ) -> tuple[control.StateSpace, NDArray[np.complex128]]:  # fmt: skip
    """``sys`` with every zero of modulus above ``limit`` removed, and those zeros (complex;
    the output-error identifier puts real ones back as factors 1 - s / z, method.md §23).

    Each such zero's factor (s - z) becomes -z (a pair's, |z|^2), so the response is unchanged
    for |s| << |z|: the DC gain, or with integrators the gain of the lowest power of s, stays,
    and the relative degree grows by one per zero. A sampled loop cannot invert a zero much
    faster than its bandwidth (D-ARC would: it cancels the design model's zeros); dropping it
    leaves a model whose high-frequency gain is the plant's response beyond that zero.

    Parameters
    ----------
    sys : control.StateSpace or control.TransferFunction
        SISO, continuous-time, strictly proper or biproper.
    limit : float
        > 0, in rad per the model's time unit.

    Raises
    ------
    ParameterError
        ``limit`` is not a positive number.
    """
    import control

    if not limit > 0 or not np.isfinite(limit):
        raise ParameterError(f"the fastest zero kept must be a positive frequency, got {limit!r}")
    ss = as_statespace(sys, "without_fast_zeros")
    a, b, c, d = (np.asarray(m, dtype=float) for m in (ss.A, ss.B, ss.C, ss.D))
    # the invariant zeros and the first nonzero Markov parameter, not ss2tf's coefficients
    # (whose rounding leaves a tiny leading term, a spurious zero near infinity)
    zeros = np.asarray(control.zeros(ss), dtype=complex)
    zeros = zeros[np.isfinite(zeros)]
    rho = a.shape[0] - zeros.size
    high = float(d[0, 0]) if rho == 0 else float((c @ np.linalg.matrix_power(a, rho - 1) @ b)[0, 0])
    fast = np.abs(zeros) > limit
    if not np.any(fast):
        return ss, zeros[fast]
    num = np.real(high * np.prod(-zeros[fast]) * np.poly(zeros[~fast]))
    den = np.real(np.poly(np.linalg.eigvals(a)))
    return control.ss(control.tf(num, den)), zeros[fast]


# -- H-infinity norm ---------------------------------------------------------------------------
def _sigma_max(a: Array, b: Array, c: Array, d: Array, w: Array) -> Array:
    """Largest singular value of ``G(jw)`` for each frequency in ``w`` (batched solves)."""
    n = a.shape[0]
    w = np.atleast_1d(np.asarray(w, dtype=float))
    m = 1j * w[:, None, None] * np.eye(n)[None] - a[None]
    g = c[None] @ np.linalg.solve(m, np.broadcast_to(b, (w.size, *b.shape))) + d[None]
    if g.shape[1] == 1 and g.shape[2] == 1:
        return np.abs(g[:, 0, 0])
    return np.asarray(np.linalg.svd(g, compute_uv=False)[:, 0], dtype=np.float64)


def _imaginary_crossings(a: Array, b: Array, c: Array, d: Array, gamma: float) -> Array:
    """Frequencies ``w >= 0`` at which some singular value of ``G(jw)`` equals ``gamma``.

    They are the imaginary eigenvalues of the Hamiltonian (Bruinsma-Steinbuch)
    ``[[A - B R^-1 D^T C, -gamma B R^-1 B^T], [gamma C^T S^-1 C, -A^T + C^T D R^-1 B^T]]``,
    ``R = D^T D - gamma^2 I``, ``S = D D^T - gamma^2 I``, valid for ``gamma > sigma_max(D)``.
    """
    m, p = b.shape[1], c.shape[0]
    r = d.T @ d - gamma**2 * np.eye(m)
    s = d @ d.T - gamma**2 * np.eye(p)
    ri = np.linalg.inv(r)
    si = np.linalg.inv(s)
    h = np.block(
        [
            [a - b @ ri @ d.T @ c, -gamma * b @ ri @ b.T],
            [gamma * c.T @ si @ c, -a.T + c.T @ d @ ri @ b.T],
        ]
    )
    lam = np.linalg.eigvals(h)
    scale = max(float(np.max(np.abs(lam))), 1.0)
    on_axis = lam[np.abs(lam.real) <= 1e-6 * scale]
    return np.unique(np.abs(on_axis.imag))


def hinf_norm(sys: Any, rtol: float = 1e-10) -> float:
    """H-infinity norm ``sup_w sigma_max(G(jw))`` of a stable model.

    A dense logarithmic grid (including every pole's frequency and ``w = 0``) gives a lower
    bound; Bruinsma-Steinbuch iterations on the Hamiltonian then move to the next peak until no
    frequency exceeds the bound, and a bounded Brent search polishes the peak. Every returned
    value is attained at a real frequency, so the result is never an overestimate, and the
    Hamiltonian test certifies it to about ``rtol`` (rounding permitting, ~1e-9 relative).

    Parameters
    ----------
    sys : control.StateSpace or control.TransferFunction
        Continuous-time, asymptotically stable.
    rtol : float, optional
        Relative tolerance of the Hamiltonian test.

    Returns
    -------
    float

    Raises
    ------
    ParameterError
        If ``sys`` is unstable or discrete-time.

    Examples
    --------
    >>> round(hinf_norm(control.tf([1.0], [1.0, 0.2, 1.0])), 9)  # 1 / (2 zeta sqrt(1 - zeta^2))
    5.025189076
    """
    ss = as_statespace(sys, "hinf_norm")
    d0 = np.asarray(ss.D, dtype=float)
    if ss.nstates == 0:
        return float(np.linalg.norm(d0, 2))
    sc = _scaled(ss, "hinf_norm")
    a, b, c, d = sc.a, sc.b, sc.c, sc.d
    eig = np.linalg.eigvals(a)
    mags = np.abs(eig)
    lo_w = max(float(np.min(mags)), 1e-12) * 1e-2
    grid = np.concatenate(
        [
            [0.0],
            np.logspace(math.log10(lo_w), 2.0, 1200),  # rho(a) = 1 in internal units
            mags,
            np.abs(eig.imag),
        ]
    )
    vals = _sigma_max(a, b, c, d, grid)
    best_i = int(np.argmax(vals))
    best, w_best = float(vals[best_i]), float(grid[best_i])
    dmax = float(np.linalg.norm(d, 2)) if d.size else 0.0
    if dmax >= best:  # the supremum is approached as w -> infinity
        best, w_best = dmax, math.inf
    for _ in range(60):
        gamma = best * (1.0 + 2.0 * rtol)
        if gamma <= dmax:  # pragma: no cover - only if the norm equals ||D|| exactly
            break
        cross = _imaginary_crossings(a, b, c, d, gamma)
        if cross.size == 0:
            break
        cand = np.concatenate([cross, 0.5 * (cross[:-1] + cross[1:])])
        cv = _sigma_max(a, b, c, d, cand)
        j = int(np.argmax(cv))
        if cv[j] <= best * (1.0 + 0.5 * rtol):
            break
        best, w_best = float(cv[j]), float(cand[j])
    if math.isfinite(w_best):
        # polish: the peak is a smooth maximum, Brent finds it to rounding level
        lo = w_best / 1.01 if w_best > 0 else 0.0
        hi = w_best * 1.01 if w_best > 0 else 1e-6
        res = scipy.optimize.minimize_scalar(
            lambda x: -float(_sigma_max(a, b, c, d, np.array([x]))[0]),
            bounds=(lo, hi),
            method="bounded",
            options={"xatol": 1e-14 * max(hi, 1e-300)},
        )
        best = max(best, -float(res.fun))
    return best

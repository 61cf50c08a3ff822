"""The plants of the VCM study: truth, design model, and the uncertain families around them.

* :func:`full_model`: the seed's 12th-order model (biproper, non-minimum phase) in ms/um/V.
* :func:`design_model`: its order-4 optimal Hankel-norm approximation without feedthrough
  (strictly proper, relative degree 1), the model the controllers are derived for.
* :func:`sample_reduced`: a plant of the design model's structure with theta drawn uniformly in
  the parameter box (the "reduced" Monte Carlo family).
* :func:`perturb_full`: the 12th-order model with every resonance's natural frequency and
  damping ratio scaled by independent factors in [1 - frac, 1 + frac], modal constants fixed
  (the "full" Monte Carlo family). Fixing the modal constants, as in the paper's
  ``G_v = sum A_i / (s^2 + 2 xi_i omega_i s + omega_i^2)``, means a 10 % lower first resonance
  raises the static gain by about 11 %: the family varies the gain (about 85..104 um/V
  against the nominal 93.6) as well as the resonances.
* :func:`input_floor`: the least input RMS with which *any* input sequence (open loop, non-causal,
  knowing the plant exactly) reaches a given RMS tracking error; it shows which L2[u] targets
  a plant permits at all.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import control
import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..exceptions import ParameterError
from ..plant import canonical_coefficients, observer_form, scale_time, theta_true, vcm_full_model
from ..reduction import hankel_norm, hankel_norm_approx, hankel_singular_values, hinf_norm
from .scenario import TIME_UNIT_S

__all__ = [
    "DesignModel",
    "design_model",
    "full_model",
    "input_floor",
    "perturb_full",
    "sample_reduced",
    "scale_modes",
    "theta_box",
]

Array = NDArray[np.float64]

#: Order of the design model (the paper's choice: four dominant Hankel singular values).
DESIGN_ORDER = 4


def full_model() -> control.StateSpace:
    """The 12th-order VCM model with time in ms (input V, output um)."""
    return scale_time(vcm_full_model(), TIME_UNIT_S)


@dataclass(frozen=True)
class DesignModel:
    """The reduced model and what the report says about it.

    Attributes
    ----------
    sys : control.StateSpace
        Order-4 strictly proper approximation, ms/um/V.
    a, b : ndarray
        ``[a_3..a_0]``, ``[b_3..b_0]`` (method.md section 1) in ms units.
    theta : ndarray
        ``theta_true(a, b)``, the centre of the parameter box.
    hsv : ndarray
        Hankel singular values of the full model (invariant under the time scaling).
    hankel_error, hinf_error : float
        Hankel and H-infinity norms of ``full - reduced`` (um/V).
    """

    sys: control.StateSpace
    a: Array
    b: Array
    theta: Array
    hsv: Array
    hankel_error: float
    hinf_error: float

    def poles_zeros(self) -> tuple[Array, Array]:
        """Poles and zeros in rad/s (the paper's Table 3 units)."""
        poles = np.linalg.eigvals(np.asarray(self.sys.A)) / TIME_UNIT_S
        zeros = np.asarray(control.zeros(self.sys)) / TIME_UNIT_S
        return _sorted(poles), _sorted(zeros)


def _sorted(roots: ArrayLike) -> Array:
    r = np.asarray(roots, dtype=complex)
    return r[np.lexsort((r.imag, np.abs(r)))]


def design_model(full: control.StateSpace | None = None) -> DesignModel:
    """Reduce the full model to order 4 (optimal Hankel-norm, no feedthrough).

    Parameters
    ----------
    full : control.StateSpace, optional
        The model to reduce (default :func:`full_model`), in internal units.

    Returns
    -------
    DesignModel

    Without feedthrough the approximation is strictly proper with relative degree 1, as the
    K-filter design needs; the error's Hankel norm stays sigma_5 (the Hankel norm ignores D),
    its H-infinity norm grows (for the VCM 6.82 um/V against 4.94 with Glover's D = -3.61).
    """
    full = full_model() if full is None else full
    red = hankel_norm_approx(full, DESIGN_ORDER, feedthrough="none")
    a, b = canonical_coefficients(red)
    error = full - red
    return DesignModel(
        sys=red,
        a=a,
        b=b,
        theta=theta_true(a, b),
        hsv=hankel_singular_values(full),
        hankel_error=hankel_norm(error),
        hinf_error=hinf_norm(error),
    )


def theta_box(theta: ArrayLike, box: float) -> tuple[Array, Array]:
    """``theta -+ box |theta|``: the parameter box of relative half-width ``box``."""
    th = np.asarray(theta, dtype=float)
    if not 0.0 < box < 1.0:
        raise ParameterError(f"relative box half-width must be in (0, 1), got {box}")
    return th - box * np.abs(th), th + box * np.abs(th)


def sample_reduced(theta: ArrayLike, box: float, rng: np.random.Generator) -> control.StateSpace:
    """A plant with the design model's structure, theta drawn uniformly in the box.

    Returned in observer canonical form (method.md section 1), whose matrices hold the
    coefficients themselves (well scaled in ms units). Some draws are open-loop unstable (the
    design model's lightly damped zero pair sits almost on a pole pair, and independent
    coefficient changes split them); the controllers must cope with that.
    """
    lo, hi = theta_box(theta, box)
    draw = rng.uniform(lo, hi)
    n = (draw.size + 1) // 2  # relative degree 1: n_theta = 2 n
    a_m, b_m, c_m = observer_form(-draw[:n], draw[n:])
    return control.ss(a_m, b_m, c_m, np.zeros((1, 1)))


def _modes(sys: control.StateSpace) -> tuple[NDArray[np.complex128], NDArray[np.complex128], float]:
    """Poles (Im > 0 of each pair), their residues, and D, of a plant with complex poles only."""
    a, b, c, d = (np.asarray(m, dtype=float) for m in (sys.A, sys.B, sys.C, sys.D))
    lam, vec = np.linalg.eig(a)
    residues = (c @ vec)[0] * np.linalg.solve(vec, b)[:, 0]
    upper = lam.imag > 0
    if 2 * int(np.sum(upper)) != lam.size:
        raise ParameterError("perturb_full needs a plant whose poles are all complex pairs")
    return lam[upper], residues[upper], float(d[0, 0])


def _from_modes(
    poles: NDArray[np.complex128], residues: NDArray[np.complex128], d: float
) -> control.StateSpace:
    """Real modal realization of ``d + sum 2 Re(R / (s - p))`` (one 2x2 block per pair)."""
    n = 2 * poles.size
    a_m, b_m, c_m = np.zeros((n, n)), np.zeros((n, 1)), np.zeros((1, n))
    for i, (p, r) in enumerate(zip(poles, residues, strict=True)):
        j, sigma, omega = 2 * i, p.real, p.imag
        # 2 Re(R / (s - p)) = (beta1 s + beta0) / den; (sI - A)^-1 [0, 1]^T = [omega, s - sigma]
        beta1, beta0 = 2.0 * r.real, -2.0 * (r * np.conj(p)).real
        c_raw = np.array([(beta0 + beta1 * sigma) / omega, beta1])
        g = float(np.sqrt(np.linalg.norm(c_raw))) or 1.0
        a_m[j : j + 2, j : j + 2] = [[sigma, omega], [-omega, sigma]]
        b_m[j + 1, 0] = g
        c_m[0, j : j + 2] = c_raw / g
    return control.ss(a_m, b_m, c_m, [[d]])


def scale_modes(
    full: control.StateSpace, omega_factors: ArrayLike, zeta_factors: ArrayLike
) -> control.StateSpace:
    """The full model with mode i's omega_i and zeta_i multiplied by the given factors.

    Modes are ordered by natural frequency; modal constants (residues) and the feedthrough are
    kept (see the module docstring for what that implies for the static gain). Scalars apply
    to every mode.
    """
    poles, residues, d = _modes(full)
    order = np.argsort(np.abs(poles))
    poles, residues = poles[order], residues[order]
    omega = np.abs(poles) * np.broadcast_to(np.asarray(omega_factors, dtype=float), poles.shape)
    zeta = np.minimum(
        -poles.real / np.abs(poles) * np.broadcast_to(np.asarray(zeta_factors, float), poles.shape),
        0.999,
    )
    if np.any(omega <= 0) or np.any(zeta <= 0):
        raise ParameterError("scaled modes need positive natural frequencies and dampings")
    return _from_modes(-zeta * omega + 1j * omega * np.sqrt(1.0 - zeta**2), residues, d)


def perturb_full(
    full: control.StateSpace, frac: float, rng: np.random.Generator
) -> control.StateSpace:
    """:func:`scale_modes` with independent factors drawn uniformly in [1 - frac, 1 + frac]."""
    if not 0.0 <= frac < 1.0:
        raise ParameterError(f"perturbation fraction must be in [0, 1), got {frac}")
    count = _modes(full)[0].size
    return scale_modes(
        full,
        rng.uniform(1.0 - frac, 1.0 + frac, count),
        rng.uniform(1.0 - frac, 1.0 + frac, count),
    )


def input_floor(
    sys: control.StateSpace,
    reference: Callable[[ArrayLike], Array],
    horizon: float,
    target_l2e: float,
    dt: float = 0.05,
) -> float:
    """Least RMS input that reaches RMS tracking error ``target_l2e`` on ``sys``.

    Solves ``min ||u||^2`` subject to ``rms(H u - y_r) <= target`` over piecewise-constant
    inputs on a grid of step ``dt`` (``H`` the lower-triangular Toeplitz matrix of the ZOH
    plant's Markov parameters, feedthrough included) by bisection on the Tikhonov weight of
    ``||H u - y_r||^2 + lambda ||u||^2``, whose solutions trace the Pareto front. No feedback
    law (causal or not) does better on this grid, so an L2[u] target below the floor is
    physically out of reach.

    Parameters
    ----------
    sys : control.StateSpace
        Stable SISO plant (internal units).
    reference : callable
        ``t -> array`` whose row 0 is y_r.
    horizon, target_l2e, dt : float
        Horizon, RMS error allowed, and grid step (internal units).

    Returns
    -------
    float
        The input RMS (V).
    """
    steps = int(round(horizon / dt))
    t = np.arange(steps + 1) * dt
    disc = control.c2d(sys, dt, "zoh")
    a, b, c, d = (np.asarray(m, dtype=float) for m in (disc.A, disc.B, disc.C, disc.D))
    markov = np.empty(steps + 1)
    markov[0] = d[0, 0]
    x = b[:, 0]
    for i in range(1, steps + 1):
        markov[i] = c[0] @ x
        x = a @ x
    idx = np.arange(steps + 1)
    h = np.where(idx[:, None] >= idx[None, :], markov[np.abs(idx[:, None] - idx[None, :])], 0.0)
    yr = np.asarray(reference(t), dtype=float)[0]
    left, sv, right = np.linalg.svd(h)
    proj = left.T @ yr

    def solve(lam: float) -> tuple[Array, float]:
        u = right.T @ (sv * proj / (sv**2 + lam))
        return u, float(np.sqrt(np.mean((h @ u - yr) ** 2)))

    lo, hi = 1e-12, 1e8
    for _ in range(80):
        mid = float(np.sqrt(lo * hi))
        if solve(mid)[1] > target_l2e:
            hi = mid
        else:
            lo = mid
    u, _ = solve(lo)
    return float(np.sqrt(np.mean(u**2)))

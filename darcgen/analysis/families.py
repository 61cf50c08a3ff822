"""Uncertain plant families for Monte Carlo runs: the parameter box and perturbed modes.

* "box": the design model's structure with theta uniform in the parameter box
  (:func:`box_member`; the box of relative half-width r is :func:`theta_box`).
* "modal": a plant whose resonances' natural frequencies and damping ratios are scaled by
  independent factors in [1 - frac, 1 + frac], modal constants fixed (:func:`perturb_full`).
  Fixing the modal constants, as in ``G = sum A_i / (s^2 + 2 xi_i omega_i s + omega_i^2)``,
  means a 10 % lower first resonance raises the static gain by about 11 %: the family varies
  the gain as well as the resonances.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..exceptions import ParameterError
from ..plant import observer_form

if TYPE_CHECKING:
    import control

__all__ = ["box_member", "perturb_full", "scale_modes", "theta_box"]

Array = NDArray[np.float64]


def theta_box(theta: ArrayLike, box: float) -> tuple[Array, Array]:
    """``theta -+ box |theta|``: the parameter box of relative half-width ``box``."""
    th = np.asarray(theta, dtype=float)
    if not 0.0 < box < 1.0:
        raise ParameterError(f"relative box half-width must be in (0, 1), got {box}")
    return th - box * np.abs(th), th + box * np.abs(th)


def box_member(lo: ArrayLike, hi: ArrayLike, n: int, m: int,
               rng: np.random.Generator) -> control.StateSpace:  # fmt: skip
    """A plant of order ``n`` (numerator degree ``m``) with theta drawn uniformly in [lo, hi].

    theta is ``(-a, b)`` of method.md section 1, followed by any entries (sigma) that do not
    shape the plant but are drawn all the same, so the stream of random numbers depends on the
    box alone. Returned in observer canonical form, whose matrices hold the coefficients
    themselves (well scaled in internal units). Some draws are open-loop unstable (a lightly
    damped zero pair almost on a pole pair splits when the coefficients move independently);
    the controllers must cope with that.
    """
    import control

    draw = rng.uniform(np.asarray(lo, float), np.asarray(hi, float))
    a_m, b_m, c_m = observer_form(-draw[:n], draw[n : n + m + 1])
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
    import control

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

"""The plants of the VCM study: truth and design model, and what inputs they permit.

* :func:`vcm_full_model`: the seed's 12th-order model (biproper, non-minimum phase) as the
  shipped case file ``darcgen/cases/vcm.toml`` writes it (s/um/V), the one source of the plant;
  :func:`full_model` is it in ms/um/V.
* :func:`design_model`: its order-4 optimal Hankel-norm approximation without feedthrough
  (strictly proper, relative degree 1), the model the controllers are derived for.
* the uncertain families around them are :mod:`darcgen.analysis.families`.
* :func:`input_floor`: the least input RMS with which *any* input sequence (open loop, non-causal,
  knowing the plant exactly) reaches a given RMS tracking error; it shows which L2[u] targets
  a plant permits at all.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..analysis.metrics import TIME_UNIT_S
from ..cases import CASES_DIR, load
from ..exceptions import ParameterError
from ..plant import canonical_coefficients, scale_time, theta_true
from ..reduction import hankel_norm, hankel_norm_approx, hankel_singular_values, hinf_norm

if TYPE_CHECKING:
    import control

__all__ = [
    "VCM_CASE",
    "DesignModel",
    "design_model",
    "full_model",
    "input_floor",
    "vcm_full_model",
]

Array = NDArray[np.float64]

#: Order of the design model (the paper's choice: four dominant Hankel singular values).
DESIGN_ORDER = 4


#: The shipped VCM case file: plant, seek, runout, units, box and family of the study.
VCM_CASE: Path = CASES_DIR / "vcm.toml"


def vcm_full_model() -> control.StateSpace:
    """The seed paper's 12th-order VCM model (Table 1) of :data:`VCM_CASE`, input V, output um,
    time s.

    Biproper (12 poles, 12 zeros, so ``D = gain``), non-minimum phase, DC gain about
    +93.6 um/V. The case file's ``[plant]`` comment says how the gain was pinned.

    Raises
    ------
    CaseError
        If the case file is malformed or its ``[plant]`` defines no plant.
    """
    import control

    case = load(VCM_CASE)
    try:
        sys = case.plant.model()
    except ParameterError as exc:
        raise case.error("[plant]", f"does not define a plant: {exc}") from None
    return control.ss(sys.A, sys.B, sys.C, sys.D, inputs=["u"], outputs=["y"], name="vcm")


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
        import control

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
    import control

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

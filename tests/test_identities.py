"""method.md §5.1 (K-filter identity) and §5.2 (z-system identity), in closed loop."""

from __future__ import annotations

import numpy as np
import pytest
from closed_loop import (
    a0_matrix,
    observer_gain,
    params,
    random_plant,
    simulate,
    sine_reference,
    state_estimate,
)
from emit_support import module
from scipy.linalg import expm

from darcgen.shape import Shape

SHAPES = [
    (1, 1, 0), (2, 1, 0), (2, 1, 1), (3, 1, 0), (3, 1, 1), (3, 1, 2), (3, 2, 0), (3, 2, 1),
    (3, 3, 0), (4, 1, 0), (4, 1, 1), (4, 1, 2), (4, 1, 3), (4, 2, 0), (4, 2, 1), (4, 2, 2),
    (5, 2, 1),
]
DISTURBED = [Shape(3, 1, 1, p=1, l=0), Shape(4, 2, 1, p=2, l=1)]
ALL = [Shape(*s) for s in SHAPES] + DISTURBED


def _ideal_params(shape: Shape, theta: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """The z-identity gains: Gamma = W = delta = g = kappa = d = 0 (method.md §5.2)."""
    nt, big_n = shape.ntheta, shape.nsteps
    span = np.abs(theta) + 1.0
    lo, hi = theta - span, theta + span
    ib = shape.ib
    lo[ib], hi[ib] = 0.5 * theta[ib], 2.0 * theta[ib]  # b_low = b_m / 2
    zeros_nt, zeros_n = np.zeros(nt), np.zeros(big_n)
    return params(shape, {
        "k_obs": observer_gain(-np.linspace(2.0, 3.0, shape.n)),
        "theta_min": lo, "theta_max": hi, "gamma": zeros_nt, "w": zeros_nt, "delta": 0.0,
        "f": rng.uniform(0.8, 1.5, big_n), "g": zeros_n, "kappa": zeros_n, "d": zeros_n,
        "r": np.ones(big_n), "d_lambda": _d_lambda(shape),
    })


def _d_lambda(shape: Shape) -> np.ndarray:
    return np.linspace(1.0, 0.5, shape.ndl)


def _setup(shape: Shape, seed: int):
    rng = np.random.default_rng(seed)
    plant = random_plant(shape, rng)
    plant.d_lambda = _d_lambda(shape)
    theta = plant.theta
    P = _ideal_params(shape, theta, rng)
    x0 = np.zeros(shape.nx)
    sl = shape.state_slices
    x0[sl["eta"]] = rng.normal(0, 0.3, shape.n)
    x0[sl["lambda"]] = rng.normal(0, 0.3, shape.n)
    x0[sl["psi"]] = rng.normal(0, 0.3, shape.p * shape.n)
    x0[sl["theta_hat"]] = theta
    x0[sl["u_chain"]] = rng.normal(0, 0.3, shape.k)
    return plant, P, x0, rng


def _q(shape: Shape):
    return lambda t: np.array([np.cos(0.7 * t + j) for j in range(shape.p)])


def _z_matrix(shape: Shape, P: np.ndarray, b_m: float, b_low: float) -> np.ndarray:
    """A_z of method.md §5.2."""
    big_n = shape.nsteps
    c = P[shape.param_slices["f"]]
    A_z = np.zeros((big_n, big_n))
    A_z[0, 0] = -(b_m / b_low) * c[0]
    for i in range(1, big_n):
        A_z[i, i] = -c[i]
    for i in range(big_n - 1):
        A_z[i, i + 1] = b_m if i == 0 else 1.0
        A_z[i + 1, i] = -b_m if i == 0 else -1.0
    return A_z


@pytest.mark.parametrize("shape", ALL, ids=lambda s: s.tag)
def test_z_system_identity(shape: Shape) -> None:
    ev = module(shape)  # the emitted NumPy module
    plant, P, x0, _ = _setup(shape, seed=shape.n * 100 + shape.rho * 10 + shape.k)
    # zero filter error: the plant starts at the K-filter estimate
    k_obs = P[shape.param_slices["k_obs"]]
    xp0 = state_estimate(shape, x0, plant.theta, k_obs)
    yr = sine_reference(shape.nsteps)
    t_eval = np.linspace(0.0, 2.0, 41)
    t, _, _, z = simulate(shape, ev, plant, P, x0, xp0, yr, _q(shape), 2.0, t_eval)
    b_m = plant.b[0]
    A_z = _z_matrix(shape, P, b_m, 0.5 * b_m)
    z_pred = np.array([expm(A_z * tj) @ z[:, 0] for tj in t]).T
    scale = np.max(np.abs(z_pred))
    assert scale > 1e-3  # a trajectory that actually moves
    rel = np.max(np.abs(z - z_pred)) / scale
    assert rel <= 1e-6, f"z-system identity violated: relative error {rel:.2e}"


@pytest.mark.parametrize("shape", ALL, ids=lambda s: s.tag)
def test_k_filter_identity(shape: Shape) -> None:
    ev = module(shape)  # the emitted NumPy module
    plant, P, x0, rng = _setup(shape, seed=7 + shape.n + shape.k)
    k_obs = P[shape.param_slices["k_obs"]]
    xp0 = rng.normal(0, 0.5, shape.n)  # deliberately not the estimate
    x0 = ev.init_chain(x0, xp0[0], sine_reference(shape.nsteps)(0.0), _q(shape)(0.0), P)
    yr = sine_reference(shape.nsteps)
    t_eval = np.linspace(0.0, 1.5, 31)
    t, xp, xc, _ = simulate(shape, ev, plant, P, x0, xp0, yr, _q(shape), 1.5, t_eval)
    A0 = a0_matrix(k_obs)
    err0 = xp0 - state_estimate(shape, xc[:, 0], plant.theta, k_obs)
    scale = np.max(np.abs(xp))
    worst = 0.0
    for j, tj in enumerate(t):
        err = xp[:, j] - state_estimate(shape, xc[:, j], plant.theta, k_obs)
        worst = max(worst, np.max(np.abs(err - expm(A0 * tj) @ err0)))
    assert worst / scale <= 1e-6, f"K-filter identity violated: relative error {worst / scale:.2e}"

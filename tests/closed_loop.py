"""Test fixtures written independently of darcgen's core: an exact plant in observer canonical
form, the K-filter state estimate by matrix powers, parameter vectors, and a closed-loop
integration with scipy's DOP853 (method.md §5 identities)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

from darcgen.shape import Shape


@dataclass
class TruePlant:
    shape: Shape
    a: np.ndarray  # a_{n-1} .. a_0
    b: np.ndarray  # b_m .. b_0
    sigma: np.ndarray  # sigma_1 .. sigma_p
    d_lambda: np.ndarray  # d_l .. d_0

    @property
    def theta(self) -> np.ndarray:
        return np.concatenate([-self.a, self.b, self.sigma])

    def matrices(self):
        """x' = A x - a y + b u + F Lambda in observer canonical form (method.md §1)."""
        n, rho = self.shape.n, self.shape.rho
        shift = np.eye(n, k=1)
        A = shift.copy()
        A[:, 0] -= self.a
        bvec = np.zeros(n)
        bvec[rho - 1:] = self.b
        F = np.zeros(n)
        if self.shape.p:
            F[n - self.shape.l - 1:] = self.d_lambda
        return A, bvec, F


def random_plant(shape: Shape, rng: np.random.Generator) -> TruePlant:
    n, m = shape.n, shape.m
    poles = -rng.uniform(0.5, 2.0, n)
    zeros = -rng.uniform(0.5, 2.0, m)
    a = np.poly(poles)[1:]
    b = rng.uniform(0.8, 1.5) * np.atleast_1d(np.poly(zeros))
    sigma = rng.uniform(0.2, 0.8, shape.p)
    d_lambda = rng.uniform(0.5, 1.0, shape.ndl)
    return TruePlant(shape, a, b, sigma, d_lambda)


def a0_matrix(k_obs: np.ndarray) -> np.ndarray:
    n = len(k_obs)
    A0 = np.eye(n, k=1)
    A0[:, 0] -= k_obs
    return A0


def observer_gain(poles: np.ndarray) -> np.ndarray:
    return np.real(np.poly(poles)[1:])


def state_estimate(shape: Shape, x: np.ndarray, theta: np.ndarray, k_obs: np.ndarray):
    """x_hat = xi + Xi theta_a + sum_j b_j v_j + sum_j sigma_j Psi_j, by matrix powers."""
    n, m, p = shape.n, shape.m, shape.p
    sl = shape.state_slices
    eta, lam = x[sl["eta"]], x[sl["lambda"]]
    psi = x[sl["psi"]].reshape(p, n) if p else np.zeros((0, n))
    A0 = a0_matrix(k_obs)
    powers = [np.eye(n)]
    for _ in range(n):
        powers.append(A0 @ powers[-1])
    theta_a, b, sig = theta[:n], theta[n:n + m + 1], theta[n + m + 1:]
    x_hat = -powers[n] @ eta
    for i in range(1, n + 1):
        x_hat = x_hat + theta_a[i - 1] * (powers[n - i] @ eta)
    for idx, j in enumerate(range(m, -1, -1)):
        x_hat = x_hat + b[idx] * (powers[j] @ lam)
    for j in range(p):
        x_hat = x_hat + sig[j] * psi[j]
    return x_hat


def params(shape: Shape, values: dict[str, np.ndarray | float]) -> np.ndarray:
    P = np.zeros(shape.np)
    for name, sl in shape.param_slices.items():
        P[sl] = values[name]
    return P


def sine_reference(order: int, amps=(0.7, 0.3), freqs=(0.9, 2.1)):
    """y_r = sum a sin(w t + 0.3) and its derivatives 0..order."""

    def yr(t: float) -> np.ndarray:
        out = np.zeros(order + 1)
        for a, w in zip(amps, freqs, strict=True):
            for j in range(order + 1):
                out[j] += a * w**j * np.sin(w * t + 0.3 + j * np.pi / 2)
        return out

    return yr


def simulate(shape, evaluator, plant: TruePlant, P, x0_ctrl, x0_plant, yr, q, t_end, t_eval):
    """Integrate plant + controller; returns (t, plant states, controller states, u, z)."""
    A, bvec, F = plant.matrices()
    n, nx = shape.n, shape.nx

    def f(t, s):
        xp, xc = s[:n], s[n:]
        y = xp[0]
        r = yr(t)
        qt = q(t)
        xdot, u, _ = evaluator.rhs(xc, y, r, qt, P)
        lam = float(plant.sigma @ qt) if shape.p else 0.0
        xp_dot = A @ xp + bvec * float(u) + F * lam
        return np.concatenate([xp_dot, xdot])

    sol = solve_ivp(f, (0.0, t_end), np.concatenate([x0_plant, x0_ctrl]), method="DOP853",
                    rtol=1e-11, atol=1e-13, t_eval=t_eval)
    assert sol.success, sol.message
    xs_plant, xs_ctrl = sol.y[:n], sol.y[n:n + nx]
    z = np.array([evaluator.rhs(xs_ctrl[:, j], xs_plant[0, j], yr(t), q(t), P)[2]
                  for j, t in enumerate(sol.t)]).T
    return sol.t, xs_plant, xs_ctrl, z

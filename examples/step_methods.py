"""Which one-sample step carries the VCM study's sampled gains (docs/method.md section 22.6).

Runs darcgen/cases/vcm_sampled.toml on its truth plant (the 12th-order VCM at Ts = 25 us, ZOH,
double) with the two emitted steps, ``_step_rk4`` and the exact ``_step``, and with explicit
Runge-Kutta and exponential Rosenbrock steps of the emitted NumPy rhs written here (y, yr and q
held over the sample as every step holds them), and prints e_M and L2[e] per step with its rhs
evaluations per sample.
The gains are the case's, tuned with ``_step_rk4``; the question is which cheaper step keeps
them.

    python examples/step_methods.py                  # about 90 s
    python examples/step_methods.py --heun-search 60 # random scalings of the set, Heun step
"""

from __future__ import annotations

import argparse
import dataclasses
from typing import Any

import numpy as np
import scipy.linalg

from darcgen.cases import load, runs
from darcgen.cases.schema import CASES_DIR
from darcgen.pipeline import build_controller

#: Explicit Runge-Kutta methods: the rows of A below the diagonal, and the weights b.
TABLEAUX: dict[str, tuple[list[list[float]], list[float]]] = {
    "explicit midpoint": ([[], [0.5]], [0.0, 1.0]),
    "Ralston": ([[], [2 / 3]], [0.25, 0.75]),
    "Heun": ([[], [1.0]], [0.5, 0.5]),
    "Kutta RK3": ([[], [0.5], [-1.0, 2.0]], [1 / 6, 4 / 6, 1 / 6]),
    "RK4": ([[], [0.5], [0.0, 0.5], [0.0, 0.0, 1.0]], [1 / 6, 1 / 3, 1 / 3, 1 / 6]),
}


class ExplicitStep:
    """A controller whose sample is ``substeps`` steps of an explicit Runge-Kutta method on
    rhs, theta_hat clamped into its box at the end. With ``theta_euler`` theta_hat is held in
    the stages and advanced by Euler, as the exact ``_step`` advances it. Everything else is
    the wrapped controller's."""

    def __init__(self, ctl: Any, method: str, substeps: int = 1, theta_euler: bool = False):
        self._ctl, (self._a, self._b) = ctl, TABLEAUX[method]
        self._substeps, self._theta_euler = substeps, theta_euler
        self._theta = ctl.shape.state_slices["theta_hat"]
        self.evaluations = len(self._b) * substeps

    def __getattr__(self, name: str) -> Any:
        return getattr(self._ctl, name)

    def step(self, x: Any, y: float, yr: Any, q: Any, P: Any, dt: float,
             **_: Any) -> tuple[np.ndarray, float]:  # fmt: skip
        sl, th = self._ctl.shape.param_slices, self._theta
        h, x = dt / self._substeps, np.array(x, dtype=float)
        u = self._ctl.rhs(x, y, yr, q, P)[1]
        for _ in range(self._substeps):
            k: list[np.ndarray] = []
            theta_rate = None
            for row in self._a:
                kj = np.array(self._ctl.rhs(x + h * _combine(row, k, x), y, yr, q, P)[0])
                if self._theta_euler:  # the stages see x's theta_hat; its rate is x's
                    theta_rate = kj[th].copy() if theta_rate is None else theta_rate
                    kj[th] = 0.0
                k.append(kj)
            x = x + h * _combine(self._b, k, x)
            if theta_rate is not None:
                x[th] += h * theta_rate
        x[th] = np.clip(x[th], P[sl["theta_min"]], P[sl["theta_max"]])
        return x, u


class RosenbrockStep:
    """A controller whose sample is one exponential Rosenbrock-Euler step of rhs,
    x + int_0^Ts expm(J s) ds rhs(x), theta_hat clamped: exact when rhs is affine in x with
    Jacobian J. J is rhs's Jacobian (central differences) at each sample's (x, y, yr, q), or,
    with ``frozen_at``, once at that point: the law's dependence on every state folded into a
    fixed update, which would cost the exact step nothing per sample."""

    def __init__(self, ctl: Any, frozen_at: tuple[Any, ...] | None = None):
        self._ctl, self._frozen_at = ctl, frozen_at
        self._phi: dict[float, np.ndarray] = {}
        self.evaluations = 1 if frozen_at is not None else 1 + 2 * ctl.shape.nx

    def __getattr__(self, name: str) -> Any:
        return getattr(self._ctl, name)

    def _phi_of(self, x: np.ndarray, y: float, yr: Any, q: Any, P: Any, dt: float) -> np.ndarray:
        """int_0^dt expm(J s) ds for rhs's Jacobian J at (x, y, yr, q)."""
        nx = x.size
        aug = np.zeros((2 * nx, 2 * nx))
        aug[:nx, nx:] = np.eye(nx)
        for i in range(nx):
            h = 1e-6 * max(1.0, abs(x[i]))
            up, down = x.copy(), x.copy()
            up[i] += h
            down[i] -= h
            aug[:nx, i] = (self._ctl.rhs(up, y, yr, q, P)[0] - self._ctl.rhs(down, y, yr, q, P)[0]
                           ) / (2 * h)  # fmt: skip
        return scipy.linalg.expm(aug * dt)[:nx, nx:]

    def step(self, x: Any, y: float, yr: Any, q: Any, P: Any, dt: float,
             **_: Any) -> tuple[np.ndarray, float]:  # fmt: skip
        x = np.array(x, dtype=float)
        xdot, u, _z = self._ctl.rhs(x, y, yr, q, P)
        if self._frozen_at is None:
            phi = self._phi_of(x, y, yr, q, P, dt)
        else:
            if dt not in self._phi:
                x0, y0, yr0, q0 = self._frozen_at
                self._phi[dt] = self._phi_of(np.asarray(x0, dtype=float), y0, yr0, q0, P, dt)
            phi = self._phi[dt]
        sl, th = self._ctl.shape.param_slices, self._ctl.shape.state_slices["theta_hat"]
        x = x + phi @ np.asarray(xdot)
        x[th] = np.clip(x[th], P[sl["theta_min"]], P[sl["theta_max"]])
        return x, u


def _combine(weights: list[float], ks: list[np.ndarray], like: np.ndarray) -> np.ndarray:
    """sum_j weights_j ks_j (zero for no stages)."""
    return sum((w * kj for w, kj in zip(weights, ks, strict=False)), np.zeros_like(like))


def _run(case: Any, controller: Any, method: str = "rk4", P: np.ndarray | None = None
         ) -> tuple[str, float | None, float | None]:  # fmt: skip
    """(verdict, e_M, L2[e]) of the case's run with ``controller`` (its P, or ``P``)."""
    sim = dataclasses.replace(case.simulation, step_method=method)
    model = dataclasses.replace(case, simulation=sim).build()
    if P is not None:
        model = dataclasses.replace(model, P=P)
    res = runs.run(model, ctl=controller)
    m = runs.metrics(model, res)
    return res.verdict, m["e_M"], m["L2_e"]


def _scaled(P: np.ndarray, shape: Any, scales: np.ndarray) -> np.ndarray:
    """P with f_1..f_3, Gamma, Gamma of a_0 and b_0, and the observer poles' magnitude scaled."""
    sl, P = shape.param_slices, P.copy()
    P[sl["f"]] *= scales[:3]
    P[sl["gamma"]] *= scales[3]
    for j in (shape.n - 1, shape.ntheta - 1):  # -a_0 and b_0 (method.md §1's order)
        P[sl["gamma"].start + j] *= scales[4]
    k_obs = P[sl["k_obs"]]  # the observer polynomial's coefficients: roots times scales[5]
    P[sl["k_obs"]] = k_obs * scales[5] ** np.arange(1, k_obs.size + 1)
    return P


def heun_search(case: Any, ctl: Any, candidates: int, seed: int = 1) -> None:
    """Random log-normal scalings of the case's set, each run with a Heun step; the best eight."""
    model = case.build()
    rng = np.random.default_rng(seed)
    spread = np.array([0.4, 0.4, 0.4, 0.4, 0.3, 0.15])
    trials = [np.ones(6)] + [np.exp(rng.normal(0.0, spread)) for _ in range(candidates)]
    step, found = ExplicitStep(ctl, "Heun"), []
    for scales in trials:
        verdict, e_m, l2 = _run(case, step, P=_scaled(model.P, model.shape, scales))
        if e_m is not None:
            found.append((e_m, l2, scales))
    print(f"Heun step: {len(found)} of {len(trials)} candidates keep the loop")
    print("e_M um  L2[e] um  scales of f_1, f_2, f_3, Gamma, Gamma(a_0, b_0), observer poles")
    for e_m, l2, scales in sorted(found, key=lambda r: r[0])[:8]:
        print(f"{e_m:6.3f}  {l2:8.3f}  " + " ".join(f"{v:.3f}" for v in scales))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--heun-search", type=int, metavar="N",
                        help="instead: N random scalings of the set, run with a Heun step")
    options = parser.parse_args()
    case = load(CASES_DIR / "vcm_sampled.toml")
    ctl = build_controller(case.build().shape, case.name, prefer="numpy")
    if options.heun_search:
        heun_search(case, ctl, options.heun_search)
        return
    rows: list[tuple[str, int, Any, str]] = [
        ("_step_rk4 (emitted)", 4, ctl, "rk4"),
        ("_step, exact (emitted)", 1, ctl, "exact"),
    ]
    for name in TABLEAUX:
        rows.append((name, len(TABLEAUX[name][1]), ExplicitStep(ctl, name), "rk4"))
    held = ExplicitStep(ctl, "RK4", theta_euler=True)
    rows.append(("RK4, theta_hat by Euler", held.evaluations, held, "rk4"))
    shape = ctl.shape
    rest = (case.build().x0(), 0.0, np.zeros(shape.nyr), np.zeros(shape.nq) if shape.nq else None)
    frozen = RosenbrockStep(ctl, rest)
    rows.append(("Rosenbrock, J frozen at x0", frozen.evaluations, frozen, "rk4"))
    online = RosenbrockStep(ctl)
    rows.append(("Rosenbrock, J per sample", online.evaluations, online, "rk4"))
    for substeps in (2, 20):
        fine = ExplicitStep(ctl, "RK4", substeps)
        rows.append((f"RK4 at Ts/{substeps}", fine.evaluations, fine, "rk4"))
    print(f"{'step':<26} {'rhs/sample':>10} {'verdict':>8} {'e_M um':>8} {'L2[e] um':>9}")
    for label, evaluations, controller, method in rows:
        verdict, e_m, l2 = _run(case, controller, method)
        e_text = "-" if e_m is None else f"{e_m:.3f}"
        l2_text = "-" if l2 is None else f"{l2:.3f}"
        print(f"{label:<26} {evaluations:>10} {verdict:>8} {e_text:>8} {l2_text:>9}")


if __name__ == "__main__":
    main()

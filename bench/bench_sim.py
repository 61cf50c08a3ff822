"""Simulation benchmark (issue: VCM study): the 20 ms closed loop three ways, in one run.

First-order D-ARC (the paper's controller) on the 12th-order VCM model, the study's scenario
(septic seek, runout at 10 ms), continuous time:

* C: the emitted C99 with the closed-loop harness (``darcgen.simulation`` fast path, RK4 at the
  study's 10 us step, one call into C);
* NumPy: the emitted NumPy module driven by the simulator's Python loop (same RK4, same step);
* baseline: what one writes without darcgen: the design's rhs program through
  ``sympy.lambdify`` (:meth:`Design.lambdify`), and ``scipy.integrate.solve_ivp`` (RK45) on
  plant and controller jointly.

Goals: C <= 1 s and >= 100x faster than the baseline; the three must agree on the error trace.
"""

from __future__ import annotations

import time

import numpy as np
from scipy.integrate import solve_ivp

from darcgen.design import derive
from darcgen.simulation import simulate
from darcgen.study.vcm import Study, build_controller

K = 1
GOAL_C_S = 1.0
GOAL_RATIO = 100.0


def _timed(fn):
    start = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - start


def _baseline(study: Study) -> tuple[object, float, float, int]:
    """(error-trace function, lambdify seconds, solve_ivp seconds, rhs evaluations)."""
    shape = study.shape(K)
    start = time.perf_counter()
    design = derive(shape)
    outputs = design.outputs["rhs"]
    rhs_u = design.lambdify({"xdot_u": outputs["xdot"] + outputs["u"]})

    def f(x, y, yr, q, P):
        return rhs_u(x, y[0], yr, q, P)["xdot_u"]

    build = time.perf_counter() - start

    a, b, c, d = (np.asarray(m, dtype=float) for m in (study.full.A, study.full.B,
                                                       study.full.C, study.full.D))  # fmt: skip
    P = study.parameters(K)
    sc = study.scenario
    reference = sc.reference(shape.nyr)
    n = a.shape[0]
    i_u = shape.state_slices["u_chain"].start
    calls = [0]

    def output(t: float, xp: np.ndarray, u: float) -> float:
        return float(c[0] @ xp + d[0, 0] * u + sc.runout(t))

    def rhs(t: float, state: np.ndarray) -> np.ndarray:
        calls[0] += 1
        xp, x = state[:n], state[n:]
        y = output(t, xp, x[i_u])
        values = f(x, [y], reference(t)[:, 0], [], P)
        return np.concatenate([a @ xp + b[:, 0] * values[-1], values[:-1]])

    x0 = study.x0(K)
    x0 = np.asarray(build_controller(K).init_chain(x0, 0.0, reference(0.0)[:, 0], None, P))
    t_eval = np.arange(int(round(sc.horizon / study.dt)) + 1) * study.dt
    sol, run = _timed(
        lambda: solve_ivp(
            rhs,
            (0.0, sc.horizon),
            np.concatenate([np.zeros(n), x0]),
            method="RK45",
            rtol=1e-8,
            atol=1e-8,
            t_eval=t_eval,
        )
    )
    y = np.array([output(t, sol.y[:n, j], sol.y[n + i_u, j]) for j, t in enumerate(sol.t)])
    return y - reference(sol.t)[0], build, run, calls[0]


def _emitted(study: Study, prefer: str) -> tuple[object, float, float]:
    """(result, build seconds, run seconds) of the emitted controller, C or NumPy."""
    ctl, build = _timed(lambda: build_controller(K, prefer))
    sc = study.scenario

    def once():
        return simulate(study.full, ctl, study.parameters(K), sc.horizon, study.dt,
                        mode="continuous", reference=sc.reference(study.shape(K).nyr),
                        output_disturbance=sc.runout, x0=study.x0(K))  # fmt: skip

    once()  # warm up (library load, first-call costs)
    res, seconds = _timed(once)
    return res, build, seconds


def run() -> None:
    study = Study.default()
    rows = []
    for label, prefer in (("C (emitted, harness)", "c"), ("NumPy (emitted)", "numpy")):
        res, build, seconds = _emitted(study, prefer)
        rows.append((label, res.engine, build, seconds, res.e))
    e_base, build, seconds, calls = _baseline(study)
    rows.append((f"baseline (lambdify + solve_ivp, {calls} rhs calls)", "scipy", build, seconds,
                 e_base))  # fmt: skip

    base_s = rows[-1][3]
    e_c = rows[0][4]
    print("20 ms closed loop, D-ARC k=1 on the 12th-order VCM model (continuous time)")
    print(
        f"{'path':<52} {'engine':>7} {'build s':>8} {'run s':>9} {'speed-up':>9} "
        f"{'e_M um':>8} {'max|de| um':>11}"
    )
    for label, engine, build_s, run_s, e in rows:
        print(
            f"{label:<52} {engine:>7} {build_s:8.2f} {run_s:9.4f} {base_s / run_s:8.0f}x "
            f"{np.max(np.abs(e)):8.4f} {np.max(np.abs(e - e_c)):11.2e}"
        )
    c_s = rows[0][3]
    print(
        f"goals: C <= {GOAL_C_S:g} s: {'met' if c_s <= GOAL_C_S else 'MISSED'} ({c_s:.4f} s); "
        f">= {GOAL_RATIO:g}x the baseline: {'met' if base_s / c_s >= GOAL_RATIO else 'MISSED'} "
        f"({base_s / c_s:.0f}x)"
    )


if __name__ == "__main__":
    run()

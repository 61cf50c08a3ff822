"""Input delay: the sampled engine's exact delay against an independent integration of the
delayed plant, and the continuous mode's Pade approximant against e^{-s tau}."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from darcgen.cases import load
from darcgen.exceptions import ParameterError
from darcgen.pipeline import build_controller
from darcgen.simulation import simulate
from darcgen.simulation.engine import pade_plant, plant_matrices

CASE = "examples/cases/stage.toml"


@pytest.fixture(scope="module")
def stage():
    model = load(CASE).build()
    return model, build_controller(model.shape, model.case.name)


def _run(model, ctl, delay, horizon, engine="auto"):
    sim = model.simulation()
    return simulate(model.truth, ctl, model.P, horizon, sim.ts, mode="sampled",
                    reference=model.reference().signal(model.shape.nyr),
                    disturbance=model.basis(), x0=model.x0(), delay=delay, u_prev=0.0,
                    engine=engine)  # fmt: skip


def _delayed_output(sys, u, ts, delay):
    """y_j of the plant driven by u_c(t) = u_{floor((t - delay) / ts)} (0 before), integrated
    by DOP853 at rtol 1e-12 over sub-intervals split at every switch instant j ts + delay."""
    a, b, c, d = plant_matrices(sys)
    steps = u.size - 1
    times = np.arange(steps + 1) * ts
    switches = times + delay
    knots = np.unique(np.concatenate([times, switches[switches < times[-1]]]))
    x, xs = np.zeros(a.shape[0]), {0: np.zeros(a.shape[0])}

    def held(t0):  # the input the plant holds on [t0, next knot)
        j = int(np.floor((t0 - delay) / ts + 1e-9))
        return u[j] if j >= 0 else 0.0

    for t0, t1 in zip(knots[:-1], knots[1:], strict=True):
        v = held(t0)
        sol = solve_ivp(lambda t, x, v=v: a @ x + b * v, (t0, t1), x, method="DOP853",
                        rtol=1e-12, atol=1e-14 * (1.0 + np.abs(x).max()))  # fmt: skip
        x = sol.y[:, -1]
        j = int(round(t1 / ts))
        if abs(t1 - j * ts) < 1e-9 * ts:
            xs[j] = x
    before = [held(t - 0.5 * min(ts, delay) if delay else t - 0.5 * ts) for t in times]
    return np.array([c @ xs[j] + d * before[j] for j in range(steps + 1)])


@pytest.mark.parametrize("fraction", [0.25, 1.0, 2.6])
def test_sampled_delay_is_exact(stage, fraction):
    """The loop's measurements equal the delayed plant integrated independently, to 1e-9
    relative, for the inputs the controller produced (a quarter sample, one, and 2.6 samples)."""
    model, ctl = stage
    ts = model.simulation().ts
    res = _run(model, ctl, fraction * ts, 300 * ts)
    assert res.diverged_at is None and res.u.size == 301  # ran to the end (mid-move)
    y_ref = _delayed_output(model.truth, res.u, ts, fraction * ts)
    err = np.max(np.abs(res.y - y_ref)) / np.max(np.abs(y_ref))
    assert err < 1e-9
    no_delay = _delayed_output(model.truth, res.u, ts, 0.0)  # the check sees the delay
    assert np.max(np.abs(res.y - no_delay)) / np.max(np.abs(y_ref)) > 1e-6


def test_sampled_delay_c_equals_python(stage):
    """The C harness runs the augmented plant the same way as the Python loop."""
    model, ctl = stage
    ts = model.simulation().ts
    c_run, py_run = (_run(model, ctl, 1.3 * ts, 200 * ts, engine=e) for e in ("c", "python"))
    assert c_run.engine == "c" and py_run.engine == "python"
    np.testing.assert_allclose(c_run.y, py_run.y, rtol=1e-10, atol=1e-12 * np.abs(py_run.y).max())


def test_pade_approximates_the_delay():
    """Order 3: |G(jw) - e^{-jw tau}| < 1e-4 for w tau <= 0.5 (the (3,3) approximant's error
    is ~(w tau)^7 / 100800 there), and the plant behind it is the series connection."""
    tau, order = 0.4, 3
    a, b, c = np.array([[0.0]]), np.array([1.0]), np.array([1.0])  # an integrator
    aa, ba, ca, da, xp0 = pade_plant(a, b, c, 0.0, tau, order, 0.01, np.zeros(1))
    assert xp0.shape == (1 + order,) and da == 0.0
    for w in np.linspace(0.05, 0.5 / tau, 7):
        s = 1j * w
        g = ca @ np.linalg.solve(s * np.eye(aa.shape[0]) - aa, ba) + da
        assert abs(g * s - np.exp(-s * tau)) < 1e-4


def test_pade_step_too_long():
    with pytest.raises(ParameterError, match="RK4 needs dt <="):
        pade_plant(np.zeros((1, 1)), np.ones(1), np.ones(1), 0.0, 1e-3, 3, 1e-3, np.zeros(1))

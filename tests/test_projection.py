"""The discontinuous projection of method.md §3: inactive inside the box, blocks the way out."""

from __future__ import annotations

import numpy as np
from emit_support import design as derived
from emit_support import module

from darcgen.shape import Shape

SHAPE = Shape(3, 1, 1)


def _setup():
    design = derived(SHAPE)
    rng = np.random.default_rng(3)
    ps, sl = SHAPE.param_slices, SHAPE.state_slices
    P = rng.uniform(0.2, 1.0, SHAPE.np)
    P[ps["theta_min"]] = -2.0
    P[ps["theta_max"]] = 2.0
    P[ps["theta_min"].start + SHAPE.ib] = 0.5
    x = rng.uniform(-0.5, 0.5, SHAPE.nx)
    x[sl["theta_hat"]] = rng.uniform(-1.0, 1.0, SHAPE.ntheta)
    x[sl["theta_hat"].start + SHAPE.ib] = 1.0
    return design, P, x


def test_projection_inactive_inside_and_blocking_at_the_faces() -> None:
    design, P, x = _setup()
    ev = module(SHAPE)
    tau = design.lambdify({"tau": design.named["tau"].entries})
    gamma = P[SHAPE.param_slices["gamma"]]
    sl = SHAPE.state_slices["theta_hat"]
    y, yr, q = 0.3, np.array([0.1, 0.2, -0.1]), np.zeros(0)

    def rates(x_):
        return ev.rhs(x_, y, yr, q, P)[0][sl], gamma * np.array(tau(x_, y, yr, q, P)["tau"])

    theta_dot, free = rates(x)
    assert np.all(free != 0)
    np.testing.assert_allclose(theta_dot, free, rtol=1e-14)  # inside: exactly Gamma tau
    # put every entry on the face it is pushed towards: the projection stops them all
    x_out = x.copy()
    lo, hi = P[SHAPE.param_slices["theta_min"]], P[SHAPE.param_slices["theta_max"]]
    x_out[sl] = np.where(free > 0, hi, lo)
    theta_dot, free_out = rates(x_out)
    pushing_out = np.where(x_out[sl] >= hi, free_out > 0, free_out < 0)
    assert np.any(pushing_out)
    assert np.all(theta_dot[pushing_out] == 0.0)
    np.testing.assert_allclose(theta_dot[~pushing_out], free_out[~pushing_out], rtol=1e-14)


def test_projection_keeps_theta_hat_in_its_box() -> None:
    """Forward Euler of the projected rates: theta_hat leaves its box by at most one step's
    worth (then the projection holds it), where the unprojected rates Gamma tau leave it far."""
    design, P, x0 = _setup()
    ev = module(SHAPE)
    tau = design.lambdify({"tau": design.named["tau"].entries})
    P[SHAPE.param_slices["gamma"]] = 5.0
    gamma = P[SHAPE.param_slices["gamma"]]
    sl = SHAPE.state_slices["theta_hat"]
    lo, hi = P[SHAPE.param_slices["theta_min"]], P[SHAPE.param_slices["theta_max"]]
    dt = 1e-3
    for projected in (True, False):
        x, worst_rate, overshoot = x0.copy(), 0.0, 0.0
        for j in range(2000):
            t = j * dt
            y = 0.8 * np.sin(3 * t)
            yr = np.array([np.cos(2 * t), -2 * np.sin(2 * t), -4 * np.cos(2 * t)])
            xdot, _, _ = ev.rhs(x, y, yr, np.zeros(0), P)
            if not projected:
                xdot[sl] = gamma * np.array(tau(x, y, yr, np.zeros(0), P)["tau"])
            x = x + dt * xdot
            worst_rate = max(worst_rate, float(np.max(np.abs(xdot[sl]))))
            overshoot = max(overshoot, float(np.max(np.maximum(x[sl] - hi, lo - x[sl]))))
            if overshoot > 0.5:
                break
        if projected:
            assert overshoot <= dt * worst_rate
        else:
            assert overshoot > 0.5  # without projection the estimate leaves the box

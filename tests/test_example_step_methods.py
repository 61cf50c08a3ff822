"""examples/step_methods.py's Runge-Kutta steps are what they say: its RK4 is the emitted
``_step_rk4``, its Heun is two rhs evaluations combined by hand, and holding theta_hat in the
stages gives theta_hat + Ts times its rate at x (the exact step's Euler)."""

from __future__ import annotations

import numpy as np
import pytest
from scripts import load_script

from darcgen.build.driver import sample_inputs
from darcgen.pipeline import build_controller
from darcgen.shape import Shape


@pytest.fixture(scope="module")
def example():
    return load_script("examples/step_methods.py")


@pytest.fixture(scope="module")
def setting():
    shape = Shape(3, 1, 1)
    ctl = build_controller(shape, "ex_steps", prefer="numpy")
    P, (case,) = sample_inputs(shape, 1)
    return ctl, P, case


def test_its_rk4_is_the_emitted_step(example, setting):
    ctl, P, c = setting
    mine, u = example.ExplicitStep(ctl, "RK4").step(c.x, c.y, c.yr, c.q, P, c.dt)
    emitted, u_emitted = ctl.step(c.x, c.y, c.yr, c.q, P, c.dt, method="rk4")
    np.testing.assert_allclose(mine, emitted, rtol=1e-12, atol=1e-12)
    assert u == u_emitted


def test_heun_and_the_held_theta_hat(example, setting):
    ctl, P, c = setting
    th = ctl.shape.state_slices["theta_hat"]
    lo, hi = P[ctl.shape.param_slices["theta_min"]], P[ctl.shape.param_slices["theta_max"]]
    k1 = ctl.rhs(c.x, c.y, c.yr, c.q, P)[0]
    k2 = ctl.rhs(c.x + c.dt * k1, c.y, c.yr, c.q, P)[0]
    want = c.x + 0.5 * c.dt * (k1 + k2)
    want[th] = np.clip(want[th], lo, hi)
    heun, _ = example.ExplicitStep(ctl, "Heun").step(c.x, c.y, c.yr, c.q, P, c.dt)
    np.testing.assert_allclose(heun, want, rtol=1e-13, atol=1e-13)
    held, _ = example.ExplicitStep(ctl, "Heun", theta_euler=True).step(c.x, c.y, c.yr, c.q, P,
                                                                       c.dt)  # fmt: skip
    np.testing.assert_allclose(held[th], np.clip(c.x[th] + c.dt * k1[th], lo, hi), rtol=1e-13)
    assert not np.allclose(held[th], heun[th], rtol=1e-9, atol=0)


def test_rosenbrock_is_exact_for_an_affine_controller(example, setting):
    """Gamma = 0 and no robust or damping terms (w = g = kappa = d = 0): rhs is affine in x, so one
    Rosenbrock step is the held-input solution, here RK4 at Ts/400."""
    ctl, P, c = setting
    P = P.copy()
    for key in ("gamma", "w", "g", "kappa", "d"):
        P[ctl.shape.param_slices[key]] = 0.0
    dt = 20 * c.dt
    one, _ = example.RosenbrockStep(ctl).step(c.x, c.y, c.yr, c.q, P, dt)
    frozen, _ = example.RosenbrockStep(ctl, (c.x, c.y, c.yr, c.q)).step(c.x, c.y, c.yr, c.q, P, dt)
    fine, _ = example.ExplicitStep(ctl, "RK4", substeps=400).step(c.x, c.y, c.yr, c.q, P, dt)
    assert np.max(np.abs(one - c.x)) > 1e-3  # the sample moves x
    np.testing.assert_allclose(one, fine, rtol=1e-8, atol=1e-9)
    np.testing.assert_allclose(frozen, one, rtol=1e-14, atol=1e-14)

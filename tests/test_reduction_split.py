"""Reduction of plants with poles on or right of the imaginary axis (method.md §16).

The additive split must be exact (G = G_u + G_s on a frequency grid), the reduced model must
keep G_u exactly (a rigid body's double integrator, an integrator, an unstable pole), and the
reported bound must hold for the stable part: ||G_s - G_s,r||_inf <= bound, measured on a dense
grid that includes every pole's frequency.
"""

from __future__ import annotations

import control
import numpy as np
import pytest

from darcgen.cases import parse
from darcgen.exceptions import ParameterError
from darcgen.plant import modal_sum
from darcgen.reduction import additive_split, reduce, reduction

#: A rigid body plus three lightly damped resonances (an HDD-like plant, rad/s).
RIGID = modal_sum([1.0, -0.5, 0.3, 0.2], [0.0, 50.0, 120.0, 300.0], [0.0, 0.02, 0.01, 0.015])
#: The DC motor of issue 11: 50 / (s (s/200 + 1)).
MOTOR = control.ss(control.tf([50.0], [1.0 / 200.0, 1.0, 0.0]))
#: An unstable pole at s = 1 with a resonance and a real stable pole.
UNSTABLE = control.ss(control.tf([1000.0], [1.0, -1.0]) * control.tf([1.0], [1.0, 2.0, 100.0])
                      * control.tf([1.0], [1.0, 10.0]))  # fmt: skip


def response(sys: control.StateSpace, w: np.ndarray) -> np.ndarray:
    """G(jw) by batched solves (SISO)."""
    a, b, c, d = (np.asarray(m, dtype=float) for m in (sys.A, sys.B, sys.C, sys.D))
    n = a.shape[0]
    if n == 0:
        return np.full(w.shape, d[0, 0], dtype=complex)
    m = 1j * w[:, None, None] * np.eye(n)[None] - a[None]
    return (c[None] @ np.linalg.solve(m, np.broadcast_to(b, (w.size, n, 1))))[:, 0, 0] + d[0, 0]


def grid(sys: control.StateSpace) -> np.ndarray:
    """Dense log grid over the poles' range, plus 0 and every pole's frequency."""
    lam = np.linalg.eigvals(np.asarray(sys.A))
    mags = np.abs(lam)
    mags = mags[mags > 0]
    dense = np.logspace(np.log10(mags.min()) - 2, np.log10(mags.max()) + 2, 20000)
    return np.unique(np.r_[0.0, dense, mags, np.abs(lam.imag)])


@pytest.mark.parametrize("sys", [RIGID, MOTOR, UNSTABLE], ids=["rigid", "motor", "unstable"])
def test_split_is_exact(sys):
    g_u, g_s = additive_split(sys)
    assert np.all(np.linalg.eigvals(g_s.A).real < 0)
    assert g_u.nstates + g_s.nstates == sys.nstates
    w = np.logspace(-1, 3, 200)  # no pole on the axis at these frequencies
    gu, gs = response(g_u, w), response(g_s, w)
    # rounding relative to the parts, which cancel where G rolls off faster than either
    assert np.all(np.abs(gu + gs - response(sys, w)) <= 1e-12 * (np.abs(gu) + np.abs(gs)))


def test_rigid_body_part_is_the_double_integrator():
    g_u, _ = additive_split(RIGID)
    w = np.logspace(-1, 3, 50)
    # G_u = A_0 / s^2 with A_0 = 1: s^2 G_u(s) = 1 exactly
    np.testing.assert_allclose((1j * w) ** 2 * response(g_u, w), 1.0, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize(("method", "options"), [("hankel", {"feedthrough": "optimal"}),
                                                 ("hankel", {"feedthrough": "none"}),
                                                 ("balanced", {})])  # fmt: skip
@pytest.mark.parametrize("order", [2, 4, 6])
def test_rigid_body_reduction_keeps_it_and_bound_holds(method, options, order):
    r = reduction(RIGID, order, method, **options)
    assert r.model.nstates == order and r.unstable.nstates == 2
    # the kept part is the double integrator, exactly, and the model is it plus G_s,r
    assert np.array_equal(np.asarray(r.model.A)[:2, :2], np.asarray(r.unstable.A))
    w = np.logspace(-1, 3, 100)
    np.testing.assert_allclose(response(r.model, w),
                               response(r.unstable, w) + response(r.stable_reduced, w),
                               rtol=1e-12)  # fmt: skip
    np.testing.assert_allclose((1j * w) ** 2 * response(r.unstable, w), 1.0, rtol=1e-12)
    # Hankel / balanced bound on the stable part, on a grid (rounding margin 1e-9 relative)
    w = grid(r.stable)
    err = np.max(np.abs(response(r.stable, w) - response(r.stable_reduced, w)))
    assert err <= r.bound * (1 + 1e-9)
    assert err >= r.hsv[order - 2] * (1 - 1e-6)  # no stable model of that order does better


def test_motor_keeps_integrator_and_bound_is_attained():
    r = reduction(MOTOR, 1, "hankel", feedthrough="none")
    # G = 50/s - 50/(s + 200): the stable part reduces to nothing, G_r = 50/s
    w = np.logspace(-1, 4, 50)
    np.testing.assert_allclose(1j * w * response(r.model, w), 50.0, rtol=1e-12)
    # sigma_1 of -50/(s + 200) is 50/400; the bound 2 sigma_1 = ||G_s||_inf = 0.25, at w = 0
    assert r.hsv[0] == pytest.approx(0.125, rel=1e-12)
    assert r.bound == pytest.approx(0.25, rel=1e-12)
    err = np.max(np.abs(response(r.stable, grid(r.stable)) - response(r.stable_reduced,
                                                                      grid(r.stable))))  # fmt: skip
    assert err == pytest.approx(r.bound, rel=1e-12)


@pytest.mark.parametrize("method", ["hankel", "balanced"])
def test_unstable_pole_kept_exactly(method):
    r = reduction(UNSTABLE, 3, method)
    poles = np.linalg.eigvals(np.asarray(r.model.A))
    assert np.min(np.abs(poles - 1.0)) < 1e-12
    assert np.sum(poles.real > 0) == 1
    w = grid(r.stable)
    err = np.max(np.abs(response(r.stable, w) - response(r.stable_reduced, w)))
    assert err <= r.bound * (1 + 1e-9)


def test_stable_model_is_reduced_as_before():
    sys = control.ss(control.tf([1.0, 3.0], [1.0, 6.0, 11.0, 6.0]))
    r = reduction(sys, 1)
    assert r.unstable.nstates == 0
    w = grid(sys)
    err = np.max(np.abs(response(sys, w) - response(r.model, w)))
    assert err <= r.bound * (1 + 1e-9)
    np.testing.assert_array_equal(reduce(sys, 1).A, r.model.A)


def test_order_below_kept_part():
    with pytest.raises(ParameterError, match="order 1 is below the 2 poles"):
        reduction(RIGID, 1)


CASE = """
[units]
time = "s"
output = "um"
input = "V"
internal_time = "ms"
[plant]
residues = [1.0e6, -5.0e5]
omegas = [0.0, 5.0e3]
zetas = [0.0, 0.02]
[reduction]
order = 2
[design]
k = 0
[box]
theta_min = [-1.0, -1.0, 0.5]
theta_max = [1.0, 1.0, 1.5]
[gains]
observer_poles = [-1.0, -2.0]
gamma = [1.0, 1.0, 1.0]
w_scale = 1.0
delta = 0.0
f = [1.0, 1.0]
g = [0.0, 0.0]
kappa = [0.0, 0.0]
d = [0.0, 0.0]
r = [1.0, 1.0]
[reference]
kind = "septic"
height = 1.0
time = 1.0e-3
[simulation]
horizon = 2.0e-3
dt = 1.0e-6
"""


def test_case_file_reduces_a_rigid_body_plant():
    """[reduction] of a rigid body + a resonance to order 2: the design model is the rigid
    body alone, 1e6 um/V/s^2 = 1 um/V/ms^2 (the Hankel approximation of order 0 drops the
    feedthrough), and the truth is simulated unreduced."""
    model = parse(CASE, "rigid.toml").build()
    assert model.design.nstates == 2 and model.truth.nstates == 4
    w = np.logspace(-3, 1, 20)
    np.testing.assert_allclose((1j * w) ** 2 * response(model.design, w), 1.0, rtol=1e-12)
    np.testing.assert_allclose(model.theta, [0.0, 0.0, 1.0], atol=1e-12)
    # the reported bound (file units: um/V) holds for truth - design, the stable part's error
    w = grid(model.truth)[1:]  # not w = 0, the double integrator's pole
    err = np.max(np.abs(response(model.truth, w) - response(model.design, w)))
    err *= model.units.input_factor / model.units.output_factor
    assert err <= model.reduction_bound * (1 + 1e-9)

"""Closed-loop simulator: closed forms, sampled-data convergence, divergence, C/NumPy agreement.

The controller is the contract-form fake of tests/fixtures/fake_controller.py; with gamma = r =
w = 0 its loop with a linear plant is linear, so the exact response is an expm.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import control
import numpy as np
import pytest
import scipy.linalg

from darcgen import pipeline
from darcgen.build.ctypes_controller import CController
from darcgen.build.numpy_controller import NumpyController, load_module
from darcgen.exceptions import CompilerError, ParameterError, ShapeError
from darcgen.pipeline import load_controller
from darcgen.shape import Shape
from darcgen.simulation import SimulationResult, simulate

fake = load_module(Path(__file__).parent / "fixtures" / "fake_controller.py")

S0 = Shape(1, 1, 0)  # static law: u = alpha
S1 = Shape(2, 1, 1)  # one-state u-chain
SP = Shape(2, 1, 1, p=1, l=0)  # with a disturbance basis q

PLANT1 = control.ss([[-1.0]], [[2.0]], [[1.0]], [[0.0]])
PLANT2 = control.ss([[0.0, 1.0], [-5.0, -2.0]], [[0.0], [3.0]], [[1.0, 0.0]], [[0.0]])
PLANT2_BIPROPER = control.ss(PLANT2.A, PLANT2.B, PLANT2.C, [[0.5]])


@pytest.fixture(scope="module")
def c_controllers(requires_cc):
    """Compiled fakes (with harness) for every test shape, built once per module."""
    return {s: CController.from_sources(fake.c_sources(s, f"fk_{s.tag}"), s) for s in (S0, S1, SP)}


def _numpy(shape: Shape) -> NumpyController:
    return NumpyController(fake.numpy_module(shape))


def _closed_form(sys, shape, P, xp0, yr, w, t):
    """Exact y(t) of the fake (gamma = r = w = kappa = 0) with plant sys, constant yr and w."""
    a, b = np.asarray(sys.A, float), np.asarray(sys.B, float).ravel()
    c, d = np.asarray(sys.C, float).ravel(), float(np.asarray(sys.D).squeeze())
    ps = shape.param_slices
    f, g, ko = P[ps["f"]][0], P[ps["g"]][0], P[ps["k_obs"]][0]
    n = a.shape[0]
    ns = n + 1 + shape.k  # states [xp, eta0, (u)]; inputs v = [yr, w]
    if shape.k == 0:  # u = -f (y - yr) - g eta with y = C xp + D u + w, solved for u
        den = 1.0 + f * d
        ku, kv = np.r_[-f * c, -g] / den, np.array([f, -f]) / den
    else:
        ku, kv = np.r_[np.zeros(n + 1), 1.0], np.zeros(2)
    cy = np.r_[c, 0.0, np.zeros(shape.k)] + d * ku
    dy = np.array([0.0, 1.0]) + d * kv
    m, nv = np.zeros((ns, ns)), np.zeros((ns, 2))
    m[:n, :n] = a
    m[:n] += np.outer(b, ku)
    nv[:n] = np.outer(b, kv)
    m[n] = cy
    m[n, n] -= ko
    nv[n] = dy
    u0 = -f * (c @ xp0 + w - yr) / (1.0 + f * d)
    s0 = np.r_[xp0, 0.0, [u0] * shape.k]
    if shape.k:  # u' = -d1 (u - alpha), alpha = -f (y - yr) - g eta
        d1 = P[ps["d"]][1]
        alpha_s = -f * cy - g * np.eye(ns)[n]
        alpha_v = -f * dy + np.array([f, 0.0])
        m[n + 1] = -d1 * (np.eye(ns)[n + 1] - alpha_s)
        nv[n + 1] = d1 * alpha_v
    assert np.all(np.linalg.eigvals(m).real < 0), "closed-form test loop must be stable"
    v = np.array([yr, w])
    s_ss = -np.linalg.solve(m, nv @ v)
    h = t[1] - t[0]
    assert np.allclose(np.diff(t), h)
    step, dev, ys = scipy.linalg.expm(m * h), s0 - s_ss, []
    for _ in t:  # s(t_j) - s_ss = expm(m h)^j (s0 - s_ss)
        ys.append(cy @ (s_ss + dev) + dy @ v)
        dev = step @ dev
    return np.array(ys)


def _const(value, nyr):
    return lambda t: np.r_[value, np.zeros(nyr - 1)]


# -- exactness ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "shape, sys",
    [(S0, PLANT1), (S0, PLANT2_BIPROPER), (S1, PLANT2), (S1, PLANT2_BIPROPER)],
    ids=["k0", "k0-biproper", "k1", "k1-biproper"],
)
@pytest.mark.parametrize("form", ["numpy", "c"])
def test_continuous_matches_closed_form(shape, sys, form, request):
    ctl = _numpy(shape) if form == "numpy" else request.getfixturevalue("c_controllers")[shape]
    P = fake.params(shape)
    xp0 = np.full(sys.nstates, 0.3)
    t_final = 3.0 if form == "c" else 1.0
    res = simulate(sys, ctl, P, t_final, 1e-3, mode="continuous", reference=_const(1.0, shape.nyr),
                   output_disturbance=lambda t: 0.1, xp0=xp0)  # fmt: skip
    assert res.stable and res.diverged_at is None
    assert res.engine == ("c" if form == "c" else "python")
    exact = _closed_form(sys, shape, P, xp0, 1.0, 0.1, res.time)
    assert np.max(np.abs(res.y - exact)) <= 1e-6 * np.max(np.abs(exact))
    np.testing.assert_allclose(res.e, res.y - 1.0)
    np.testing.assert_allclose(res.z[0], res.y - 1.0)
    if shape.k:  # the chain was initialised so that z2(0) = 0
        assert abs(res.z[1, 0]) < 1e-12


@pytest.mark.parametrize("form", ["numpy", "c"])
def test_sampled_converges_to_continuous_first_order_in_ts(form, request):
    ctl = _numpy(S1) if form == "numpy" else request.getfixturevalue("c_controllers")[S1]
    P = fake.params(S1)
    errors = []
    for ts in (4e-3, 2e-3, 1e-3):
        res = simulate(PLANT2, ctl, P, 1.0, ts, mode="sampled", reference=_const(1.0, S1.nyr))
        assert res.stable and res.mode == "sampled" and res.dt == ts
        exact = _closed_form(PLANT2, S1, P, np.zeros(2), 1.0, 0.0, res.time)
        errors.append(np.max(np.abs(res.y - exact)))
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    assert errors[-1] < 2e-3
    assert np.all((ratios > 1.7) & (ratios < 2.3)), (errors, ratios)


@pytest.mark.parametrize("form", ["numpy", "c"])
def test_sampled_measurement_timing_biproper(form, request):
    """y_j = C x_j + D u_{j-1} + w_j and u_j from (x_j, y_j): checked against a hand recursion."""
    ctl = _numpy(S0) if form == "numpy" else request.getfixturevalue("c_controllers")[S0]
    P = fake.params(S0)
    sys = control.ss([[-1.0]], [[2.0]], [[1.0]], [[0.4]])
    ts, steps, u_prev = 0.01, 60, 0.25
    res = simulate(sys, ctl, P, steps * ts, ts, mode="sampled", reference=_const(1.0, S0.nyr),
                   output_disturbance=lambda t: 0.05 * np.sin(7 * t), u_prev=u_prev)  # fmt: skip
    ps = S0.param_slices
    f, g, ko = P[ps["f"]][0], P[ps["g"]][0], P[ps["k_obs"]][0]
    ad, bd = np.exp(-ts), 2.0 * (1.0 - np.exp(-ts))
    zk = -ko * ts
    rk4 = 1 + zk + zk**2 / 2 + zk**3 / 6 + zk**4 / 24  # RK4 of eta' = -ko eta + y, y held
    xp, eta, ys, us = 0.0, 0.0, [], []
    for j in range(steps + 1):
        y = xp + 0.4 * u_prev + 0.05 * np.sin(7 * j * ts)
        u = -f * (y - 1.0) - g * eta
        ys.append(y)
        us.append(u)
        eta = rk4 * eta + (rk4 - 1) / (-ko) * y
        xp, u_prev = ad * xp + bd * u, u
    np.testing.assert_allclose(res.y, ys, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(res.u, us, rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("form", ["numpy", "c"])
def test_multirate_reads_the_sample_and_updates_the_input_m_times(form, request):
    """multirate = 3: the plant holds u for Ts / 3 and the controller steps at Ts / 3 on
    (y, y_r) read at the samples j Ts only; y is recorded at every update. Checked against a
    hand recursion of the static fake law, with a feedthrough and an output disturbance."""
    ctl = _numpy(S0) if form == "numpy" else request.getfixturevalue("c_controllers")[S0]
    P = fake.params(S0)
    sys = control.ss([[-1.0]], [[2.0]], [[1.0]], [[0.4]])
    ts, m, samples, u_prev = 0.03, 3, 20, 0.25

    def ref(t):
        t = np.asarray(t, dtype=float)
        return np.array([1.0 + np.sin(3 * t), 3 * np.cos(3 * t)][: S0.nyr])

    res = simulate(sys, ctl, P, samples * ts, ts, mode="sampled", reference=ref, multirate=m,
                   output_disturbance=lambda t: 0.05 * np.sin(7 * t), u_prev=u_prev)  # fmt: skip
    ps = S0.param_slices
    f, g, ko = P[ps["f"]][0], P[ps["g"]][0], P[ps["k_obs"]][0]
    h = ts / m
    ad, bd = np.exp(-h), 2.0 * (1.0 - np.exp(-h))
    zk = -ko * h
    rk4 = 1 + zk + zk**2 / 2 + zk**3 / 6 + zk**4 / 24
    xp, eta, ys, us = 0.0, 0.0, [], []
    for j in range(samples * m + 1):
        y = xp + 0.4 * u_prev + 0.05 * np.sin(7 * j * h)
        if j % m == 0:
            y_s, yr_s = y, 1.0 + np.sin(3 * j * h)
        u = -f * (y_s - yr_s) - g * eta
        ys.append(y)
        us.append(u)
        eta = rk4 * eta + (rk4 - 1) / (-ko) * y_s
        xp, u_prev = ad * xp + bd * u, u
    assert res.dt == pytest.approx(h) and res.time.size == samples * m + 1
    np.testing.assert_allclose(res.y, ys, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(res.u, us, rtol=1e-12, atol=1e-14)
    assert not np.allclose(us[1::m], us[:-1:m])  # the input moves between the samples


# -- agreement of the two forms and the two engines ---------------------------------------------


def _rich_inputs(shape):
    P = fake.params(shape, gamma=3.0, r=0.3, w=0.4, kappa=0.2, delta=0.1, d_lambda=0.2,
                    theta_box=(-0.3, 0.25))  # fmt: skip

    def ref(t):
        t = np.asarray(t, dtype=float)
        return np.array([np.sin(2 * t), 2 * np.cos(2 * t), -4 * np.sin(2 * t)][: shape.nyr])

    return dict(
        P=P,
        reference=ref,
        disturbance=(lambda t: np.array([np.cos(3 * np.asarray(t))])) if shape.p else None,
        output_disturbance=lambda t: 0.05 * np.sin(11 * np.asarray(t)),
        xp0=None,
    )


@pytest.mark.parametrize("shape", [S0, S1, SP], ids=lambda s: s.tag)
@pytest.mark.parametrize("mode", ["continuous", "sampled", "multirate"])
def test_c_and_numpy_controllers_give_the_same_trajectory(c_controllers, shape, mode):
    # biproper: for k = 0 the continuous loop solver is exercised; |f D| < 1 keeps the sampled
    # loop u_j = -f D u_{j-1} + ... of a static law stable
    sys = control.ss(PLANT2.A, PLANT2.B, PLANT2.C, [[0.2]])
    kw = _rich_inputs(shape)
    P = kw.pop("P")
    if mode == "multirate":  # 2 input updates per sample of 4e-3: the same 751 records
        kw.update(mode="sampled", multirate=2)
        dt = 4e-3
    else:
        kw.update(mode=mode)
        dt = 2e-3
    runs = [
        simulate(sys, _numpy(shape), P, 1.5, dt, **kw),
        simulate(sys, c_controllers[shape], P, 1.5, dt, engine="c", **kw),
        simulate(sys, c_controllers[shape], P, 1.5, dt, engine="python", **kw),
    ]
    assert [r.engine for r in runs] == ["python", "c", "python"]
    ref = runs[0]
    assert ref.stable and ref.time.size == 751
    assert np.ptp(ref.theta_hat) > 0.1  # adaptation (and the projection) is active
    for other in runs[1:]:
        assert other.stable
        for name in ("y", "u", "z", "theta_hat"):
            a, b = getattr(ref, name), getattr(other, name)
            np.testing.assert_allclose(b, a, rtol=1e-9, atol=1e-11 * max(1.0, np.abs(a).max()))


@pytest.mark.parametrize("mode", ["continuous", "sampled"])
def test_theta_hat_stays_in_its_box(mode):
    P = fake.params(S1, gamma=50.0, theta_box=(-0.2, 0.1))
    res = simulate(PLANT2, _numpy(S1), P, 1.0, 2e-3, mode=mode, reference=_const(1.0, S1.nyr))
    assert res.theta_hat.min() >= -0.2 and res.theta_hat.max() <= 0.1
    assert np.isclose(res.theta_hat.min(), -0.2)  # z1 < 0 drives theta_hat onto its lower bound


# -- failures are results -----------------------------------------------------------------------


UNSTABLE = control.ss([[-1.0]], [[22.0]], [[1.0]], [[0.0]])  # with f = -0.5: y' = 10 y


@pytest.mark.parametrize("form", ["numpy", "c"])
def test_divergence_is_reported_with_its_time(form, request):
    ctl = _numpy(S0) if form == "numpy" else request.getfixturevalue("c_controllers")[S0]
    P = fake.params(S0, f=-0.5, g=0.0)
    res = simulate(UNSTABLE, ctl, P, 3.0, 1e-3, mode="continuous", xp0=[1.0], max_abs=1e6)
    t_cross = np.log(1e6) / 10.0  # y = e^{10 t} leaves |y| <= 1e6 here
    assert not res.stable
    assert t_cross <= res.diverged_at <= t_cross + 1e-3 + 1e-12
    assert "diverged" in res.message
    assert res.time[-1] < res.diverged_at and np.all(np.abs(res.y) <= 1e6)
    assert res.y.size == res.u.size == res.z.shape[1] == res.theta_hat.shape[1] == res.time.size

    sampled = simulate(UNSTABLE, ctl, P, 3.0, 1e-2, mode="sampled", xp0=[1.0], max_abs=1e6)
    assert not sampled.stable and 1.2 < sampled.diverged_at < 1.6


@pytest.mark.parametrize("form", ["numpy", "c"])
def test_overflow_to_inf_is_divergence_not_an_exception(form, request):
    ctl = _numpy(S0) if form == "numpy" else request.getfixturevalue("c_controllers")[S0]
    P = fake.params(S0, f=-5.0, g=0.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        res = simulate(UNSTABLE, ctl, P, 20.0, 1e-2, mode="sampled", xp0=[1.0], max_abs=np.inf)
    assert not res.stable and 0 < res.diverged_at < 20.0
    assert np.all(np.isfinite(res.y))


@pytest.mark.parametrize("form", ["numpy", "c"])
def test_unsolvable_algebraic_loop_is_reported(form, request):
    ctl = _numpy(S0) if form == "numpy" else request.getfixturevalue("c_controllers")[S0]
    P = fake.params(S0, f=2.0)
    sys = control.ss([[-1.0]], [[2.0]], [[1.0]], [[-0.5]])  # 1 + f D = 0: no solution y
    res = simulate(sys, ctl, P, 1.0, 1e-3, mode="continuous", reference=_const(1.0, S0.nyr))
    assert not res.stable and res.diverged_at == 0.0
    assert "algebraic loop" in res.message
    # the same plant is harmless in sampled mode (y_j uses u_{j-1}) ...
    assert simulate(sys, ctl, P, 0.1, 1e-3, mode="sampled").message == "completed"
    # ... and for k >= 1 (u is a state); only the chain's initialisation would face the loop
    P1 = fake.params(S1, f=2.0)
    sys2 = control.ss(PLANT2.A, PLANT2.B, PLANT2.C, [[-0.5]])
    res1 = simulate(sys2, _numpy(S1), P1, 0.1, 1e-3, mode="continuous",
                    reference=_const(1.0, S1.nyr))  # fmt: skip
    assert not res1.stable and "algebraic loop" in res1.message


# -- options, inputs and validation -------------------------------------------------------------


def test_record_every_and_controller_state_trace():
    P = fake.params(S1)
    kw = dict(mode="continuous", reference=_const(1.0, S1.nyr))
    full = simulate(PLANT2, _numpy(S1), P, 0.5, 1e-3, record_x=True, **kw)
    dec = simulate(PLANT2, _numpy(S1), P, 0.5, 1e-3, record_every=10, **kw)
    assert full.x.shape == (S1.nx, 501) and dec.x is None
    assert dec.time.size == 51 and np.allclose(np.diff(dec.time), 1e-2)
    np.testing.assert_array_equal(dec.y, full.y[::10])
    np.testing.assert_array_equal(full.theta_hat, full.x[S1.state_slices["theta_hat"]])
    np.testing.assert_array_equal(full.u, full.x[S1.state_slices["u_chain"].start])


def test_transfer_function_plant_and_scalar_signals():
    P = fake.params(S1)
    tf = control.tf([3.0], [1.0, 2.0, 5.0])
    ref = _const(1.0, S1.nyr)

    def scalar_ref(t):  # not vectorised: called per point
        return [1.0 if t >= 0 else 0.0, 0.0, 0.0]

    a = simulate(tf, _numpy(S1), P, 1.0, 1e-3, mode="continuous", reference=ref)
    b = simulate(PLANT2, _numpy(S1), P, 1.0, 1e-3, mode="continuous", reference=scalar_ref)
    np.testing.assert_allclose(a.y, b.y, rtol=1e-9, atol=1e-12)


def test_default_controller_state_centres_theta_hat():
    P = fake.params(S0, gamma=0.0, theta_box=(0.5, 1.5))
    res = simulate(PLANT1, _numpy(S0), P, 0.01, 1e-3, mode="sampled")
    np.testing.assert_allclose(res.theta_hat, 1.0)


def test_invalid_inputs_raise_parameter_errors():
    ctl, P = _numpy(S0), fake.params(S0)
    with pytest.raises(ParameterError, match="NP"):
        simulate(PLANT1, ctl, P[:-1], 1.0, 1e-3)
    with pytest.raises(ParameterError, match="SISO"):
        mimo = control.ss(-np.eye(2), np.eye(2), np.eye(2), np.zeros((2, 2)))
        simulate(mimo, ctl, P, 1.0, 1e-3)
    with pytest.raises(ParameterError, match="continuous-time"):
        simulate(control.ss(0.5, 1, 1, 0, 0.1), ctl, P, 1.0, 0.1)
    with pytest.raises(ParameterError, match="mode"):
        simulate(PLANT1, ctl, P, 1.0, 1e-3, mode="discrete")
    with pytest.raises(ParameterError, match="dt"):
        simulate(PLANT1, ctl, P, 1.0, 0.0)
    with pytest.raises(ParameterError, match="xp0"):
        simulate(PLANT1, ctl, P, 1.0, 1e-3, xp0=[0.0, 0.0])
    with pytest.raises(ParameterError, match="reference"):
        simulate(PLANT1, ctl, P, 0.01, 1e-3, reference=lambda t: [1.0])
    with pytest.raises(ParameterError, match="engine='c'"):
        simulate(PLANT1, ctl, P, 1.0, 1e-3, engine="c")
    for bad in (0, 1.5, "2"):
        with pytest.raises(ParameterError, match="multirate must be an integer >= 1"):
            simulate(PLANT1, ctl, P, 1.0, 1e-3, multirate=bad)
    with pytest.raises(ParameterError, match="multirate > 1 needs mode='sampled'"):
        simulate(PLANT1, ctl, P, 1.0, 1e-3, mode="continuous", multirate=2)
    for value in (np.nan, np.inf):  # a NaN gain ran and came back "diverged" (a QA pass)
        bad_p = P.copy()
        bad_p[S0.param_slices["f"].start] = value
        with pytest.raises(ParameterError, match="P has a non-finite entry in f; every "):
            simulate(PLANT1, ctl, bad_p, 1.0, 1e-3)


def test_numpy_controller_checks_module_and_broadcasts():
    mod = fake.numpy_module(S1)
    mod.NX = 99
    with pytest.raises(ShapeError, match="NX"):
        NumpyController(mod)
    ctl, P = _numpy(S1), fake.params(S1, gamma=1.0, r=0.2)
    rng = np.random.default_rng(0)
    xb, yb, yrb = rng.normal(size=(S1.nx, 3)), rng.normal(size=3), rng.normal(size=(S1.nyr, 3))
    xn, un = ctl.step(xb, yb, yrb, None, P, 0.01)
    for i in range(3):
        x1, u1 = ctl.step(xb[:, i], yb[i], yrb[:, i], None, P, 0.01)
        np.testing.assert_allclose(xn[:, i], x1, rtol=1e-14)
        np.testing.assert_allclose(un[i], u1, rtol=1e-14)


def test_load_controller_prefers_c_and_falls_back_without_compiler(monkeypatch, requires_cc):
    mod, src = fake.numpy_module(S1), fake.c_sources(S1, "fk_load")
    assert isinstance(load_controller(mod, src), CController)
    assert isinstance(load_controller(mod, src, prefer="numpy"), NumpyController)
    assert isinstance(load_controller(c_sources=src, shape=S1), CController)
    monkeypatch.setattr(pipeline, "find_compiler", lambda: None)
    assert isinstance(load_controller(mod, src), NumpyController)
    with pytest.raises(CompilerError, match="no C compiler"):
        load_controller(c_sources=src, shape=S1)
    with pytest.raises(ParameterError):
        load_controller()


def test_float_build_tracks_the_double_build(c_controllers):
    fl = CController.from_sources(fake.c_sources(S1, "fk_float"), S1, float_build=True)
    assert fl.dtype == np.float32 and c_controllers[S1].dtype == np.float64
    P = fake.params(S1, gamma=1.0)
    kw = dict(mode="sampled", reference=_const(1.0, S1.nyr))
    a = simulate(PLANT2, c_controllers[S1], P, 1.0, 1e-3, **kw)
    b = simulate(PLANT2, fl, P, 1.0, 1e-3, **kw)
    assert b.engine == "c" and b.stable
    np.testing.assert_allclose(b.y, a.y, rtol=0, atol=1e-5)


def test_plot_is_headless_safe(tmp_path):
    mpl = pytest.importorskip("matplotlib")
    mpl.use("Agg")
    res = simulate(UNSTABLE, _numpy(S0), fake.params(S0, f=-0.5), 2.0, 1e-2, xp0=[1.0],
                   max_abs=1e3)  # fmt: skip
    assert isinstance(res, SimulationResult) and not res.stable
    axes = res.plot()
    assert len(axes) == 3
    axes[0].figure.savefig(tmp_path / "run.png")
    assert (tmp_path / "run.png").stat().st_size > 0

"""The emitted NumPy module: contract constants, agreement with sympy.lambdify of the design,
batching, step."""

from __future__ import annotations

import ast

import numpy as np
import pytest
from emit_support import DISTURBED, IDS, SHAPES, design, inputs, module, name_of, rendered

from darcgen.build.numpy_controller import NumpyController
from darcgen.discretization import discretization
from darcgen.shape import Shape

ALL = [*SHAPES, DISTURBED]
ALL_IDS = [*IDS, DISTURBED.tag]


@pytest.mark.parametrize("shape", ALL, ids=ALL_IDS)
def test_module_constants_follow_the_contract(shape):
    mod = module(shape)
    assert mod.SHAPE == shape.as_dict()
    sizes = (mod.NX, mod.NTHETA, mod.NYR, mod.NQ, mod.NSTEPS, mod.NP)
    assert sizes == (shape.nx, shape.ntheta, shape.nyr, shape.nq, shape.nsteps, shape.np)
    assert mod.STATE_SLICES == shape.state_slices
    assert mod.PARAM_SLICES == shape.param_slices
    NumpyController(mod)  # the simulator's own check of a generated module


def test_module_is_pure_numpy():
    tree = ast.parse(rendered(Shape(4, 1, 3))[f"{name_of(Shape(4, 1, 3))}.py"])
    imports = [node for node in ast.walk(tree) if isinstance(node, ast.Import | ast.ImportFrom)]
    imported = {alias.name for node in imports for alias in node.names}
    assert imported == {"numpy"}


@pytest.mark.parametrize("shape", ALL, ids=ALL_IDS)
def test_emitted_numpy_equals_lambdify_of_the_design(shape):
    """Two independent printers of the same program: darcgen's emitter and sympy.lambdify."""
    mod, d = module(shape), design(shape)
    ref = {fn: d.lambdify(d.outputs[fn]) for fn in d.outputs}
    P, cases = inputs(shape)
    for c in cases:
        args = (c.x, c.y, c.yr, c.q, P)
        want = ref["rhs"](*args)
        for got, key in zip(mod.rhs(*args), ("xdot", "u", "z"), strict=True):
            np.testing.assert_allclose(np.atleast_1d(got), want[key], rtol=1e-13, atol=0)
        np.testing.assert_allclose(mod.law(*args), ref["law"](*args)["u_k"][0], rtol=1e-13, atol=0)
        np.testing.assert_allclose(mod.init_chain(*args), ref["init_chain"](*args)["x_out"],
                                   rtol=1e-13)


@pytest.mark.parametrize("shape", [Shape(4, 1, 1), DISTURBED], ids=["n4r1k1", DISTURBED.tag])
@pytest.mark.parametrize("batched_params", [False, True], ids=["P", "P_batch"])
def test_batch_of_1000_equals_scalar_calls(shape, batched_params):
    mod = module(shape)
    P0, cases = inputs(shape)
    rng = np.random.default_rng(3)
    batch = 1000
    pick = rng.integers(0, len(cases), batch)
    x = np.stack([cases[i].x for i in pick], axis=1)
    y = np.array([cases[i].y for i in pick])
    yr = np.stack([cases[i].yr for i in pick], axis=1)
    q = np.stack([cases[i].q for i in pick], axis=1)
    P = P0[:, None] * rng.uniform(0.9, 1.1, (shape.np, batch)) if batched_params else P0
    xdot, u, z = mod.rhs(x, y, yr, q, P)
    law, x_init = mod.law(x, y, yr, q, P), mod.init_chain(x, y, yr, q, P)
    assert xdot.shape == (shape.nx, batch) and z.shape == (shape.nsteps, batch)
    assert u.shape == law.shape == (batch,) and x_init.shape == (shape.nx, batch)
    for b in range(0, batch, 7):
        pb = P[:, b] if batched_params else P
        args = (x[:, b], y[b], yr[:, b], q[:, b], pb)
        s_xdot, s_u, s_z = mod.rhs(*args)
        np.testing.assert_array_equal(xdot[:, b], s_xdot)
        np.testing.assert_array_equal(u[b], s_u)
        np.testing.assert_array_equal(z[:, b], s_z)
        np.testing.assert_array_equal(law[b], mod.law(*args))
        np.testing.assert_array_equal(x_init[:, b], mod.init_chain(*args))


def test_scalar_calls_return_arrays():
    shape = Shape(4, 1, 0)
    mod = module(shape)
    P, cases = inputs(shape)
    c = cases[0]
    xdot, u, z = mod.rhs(c.x, c.y, c.yr, c.q, P)
    assert isinstance(xdot, np.ndarray) and xdot.shape == (shape.nx,)
    assert isinstance(z, np.ndarray) and z.shape == (1,)
    assert np.ndim(u) == 0 and u == mod.law(c.x, c.y, c.yr, c.q, P)  # k = 0: u is the law
    x_init = mod.init_chain(c.x, c.y, c.yr, c.q, P)
    np.testing.assert_array_equal(x_init, c.x)  # no u-chain to set
    assert x_init is not c.x


def test_arguments_of_another_size_are_refused_by_name():
    """The programs index the first axis only: a P one entry too long (another design's), an x
    batched on the leading axis or a q of None ran, or failed as 'NoneType' object is not
    subscriptable; each is one ValueError naming the argument and its size."""
    shape = DISTURBED
    mod = module(shape)
    P, cases = inputs(shape)
    c = cases[0]
    D = discretization(shape, P, c.dt)
    args = {"x": c.x, "y": c.y, "yr": c.yr, "q": c.q, "P": P}
    bad = {"P": np.append(P, 1.0), "x": np.tile(c.x, (3, 1)), "yr": c.yr[:-1], "q": None}
    calls = {"rhs": {}, "law": {}, "init_chain": {}, "step": {"D": D}, "step_rk4": {"dt": c.dt}}
    for what, value in bad.items():
        size = {"P": shape.np, "x": shape.nx, "yr": shape.nyr, "q": shape.nq}[what]
        for fn, extra in calls.items():
            with pytest.raises(ValueError, match=rf"^{what} has shape .*; expected \({size},\)"):
                getattr(mod, fn)(**{**args, what: value}, **extra)
    with pytest.raises(ValueError, match=rf"^D has shape \({D.size + 1},\); expected"):
        mod.step(**args, D=np.append(D, 0.0))
    # a list, a batch on the trailing axis and no q at NQ = 0 still run
    mod.rhs(list(c.x), c.y, list(c.yr), list(c.q), list(P))
    P0, cases0 = inputs(Shape(4, 1, 0))
    module(Shape(4, 1, 0)).rhs(cases0[0].x, cases0[0].y, cases0[0].yr, None, P0)


def test_init_chain_zeroes_the_dynamic_errors():
    shape = Shape(4, 1, 3)
    mod = module(shape)
    P, cases = inputs(shape)
    for c in cases:
        x0 = mod.init_chain(c.x, c.y, c.yr, c.q, P)
        _, _, z = mod.rhs(x0, c.y, c.yr, c.q, P)
        scale = np.max(np.abs(mod.rhs(c.x, c.y, c.yr, c.q, P)[2]))
        assert np.all(np.abs(z[shape.rho:]) <= 1e-9 * scale)


@pytest.mark.parametrize("shape", [Shape(4, 1, 1), DISTURBED], ids=["n4r1k1", DISTURBED.tag])
def test_step_rk4_is_rk4_of_rhs_with_the_box_clamp_and_both_steps_batch(shape):
    """step_rk4 = one RK4 step of rhs at held inputs, theta_hat clamped; a batch of either
    step (per-column dt, so per-column D for the exact one) equals its columns. (That they
    equal the C steps to 1e-12 is test_emit_c.test_double_c_equals_numpy; that the exact step
    equals the continuous filters is test_discretization.)"""
    mod = module(shape)
    P, cases = inputs(shape)
    sl, ps = shape.state_slices["theta_hat"], shape.param_slices
    for c in cases:
        args = (c.x, c.y, c.yr, c.q, P)
        x_next, u = mod.step_rk4(*args, c.dt)
        assert u == mod.rhs(*args)[1]
        k1 = mod.rhs(*args)[0]
        k2 = mod.rhs(c.x + c.dt / 2 * k1, *args[1:])[0]
        k3 = mod.rhs(c.x + c.dt / 2 * k2, *args[1:])[0]
        k4 = mod.rhs(c.x + c.dt * k3, *args[1:])[0]
        want = c.x + c.dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        want[sl] = np.clip(want[sl], P[ps["theta_min"]], P[ps["theta_max"]])
        np.testing.assert_allclose(x_next, want, rtol=1e-13, atol=1e-15)
    # a step that leaves the box is clamped onto it
    c = cases[0]
    for x_next, _ in (mod.step_rk4(c.x, c.y, c.yr, c.q, P, 1e3 * c.dt),
                      mod.step(c.x, c.y, c.yr, c.q, P, discretization(shape, P, 1e3 * c.dt))):
        assert np.all(x_next[sl] >= P[ps["theta_min"]])
        assert np.all(x_next[sl] <= P[ps["theta_max"]])
    batch = len(cases)
    x = np.stack([c.x for c in cases], axis=1)
    y, dt = np.array([c.y for c in cases]), np.array([c.dt for c in cases])
    yr, q = np.stack([c.yr for c in cases], axis=1), np.stack([c.q for c in cases], axis=1)
    D = np.stack([discretization(shape, P, c.dt) for c in cases], axis=1)
    for params in (P, np.repeat(P[:, None], batch, axis=1)):
        for step, last in ((mod.step_rk4, dt), (mod.step, D)):
            xb, ub = step(x, y, yr, q, params, last)
            assert xb.shape == (shape.nx, batch) and ub.shape == (batch,)
            for b, c in enumerate(cases):
                x_b, u_b = step(c.x, c.y, c.yr, c.q, P, last[..., b])
                np.testing.assert_allclose(xb[:, b], x_b, rtol=1e-14, atol=1e-16)
                assert ub[b] == u_b

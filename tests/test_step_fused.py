"""The fused ``_step`` and ``_step_compensated`` (method.md §11, §12): one program of their own,
their constants of P prepared in D, against the former composition (rhs once, D's update, Euler
with the projected rate, clamp, accept), which the same design emitted unfused computes."""

from __future__ import annotations

import ctypes
from functools import cache
from unittest import mock

import numpy as np
import pytest
import sympy
from emit_support import (
    DISTURBED,
    SHAPES,
    c_controller,
    c_files,
    design,
    inputs,
    name_of,
    relative_error,
)

from darcgen.build.compiler import FLOAT_FLAGS, STRICT_FLAGS
from darcgen.build.ctypes_controller import CController
from darcgen.discretization import nd, step_discretization
from darcgen.emit import render
from darcgen.emit import step as fused_step
from darcgen.emit.core import build_program
from darcgen.emit.step import CONSTANTS, TS, prepared_constants
from darcgen.shape import Shape

#: k = 0 and k >= 1, rho > 1, p > 0 (a Psi filter and q).
ALL = [*SHAPES, DISTURBED]
ALL_IDS = [s.tag for s in ALL]


@cache
def former(shape: Shape, cc: str, float_build: bool = False) -> CController:
    """The design emitted unfused (as above FUSED_OPS): its steps are the former composition."""
    name = f"former_{name_of(shape, float_build)}"
    with mock.patch.object(fused_step, "FUSED_OPS", 0):
        files = render(design(shape), name, "c", float_build=float_build)
    flags = (*STRICT_FLAGS, "-O2", *(FLOAT_FLAGS if float_build else ()))
    return CController.from_sources({f: files[f] for f in (f"{name}.h", f"{name}.c")}, shape,
                                    name, cc=cc, flags=flags, float_build=float_build,
                                    harness=False)  # fmt: skip


def compensated(ctl: CController, shape: Shape, x: np.ndarray, y: float, yr: np.ndarray,
                q: np.ndarray | None, P: np.ndarray, dt: float, xc: np.ndarray | None = None
                ) -> tuple[int, np.ndarray, float, np.ndarray]:  # fmt: skip
    """``ctl``'s ``_step_compensated`` from xc (default 0): (status, x after, u, xc after)."""
    real = ctl._real
    fn = getattr(ctl.lib, f"{ctl.name}_step_compensated")
    fn.argtypes = [ctypes.c_void_p] * 4 + [real] + [ctypes.c_void_p] * 3
    fn.restype = ctypes.c_int
    pv = np.ascontiguousarray(P, dtype=ctl.dtype)
    D = ctl._discrete(pv, dt)  # as CController.step: from P in the build's real type
    xv, u = np.array(x, dtype=ctl.dtype), real()
    xc = np.zeros(shape.nx, dtype=ctl.dtype) if xc is None else np.array(xc, dtype=ctl.dtype)
    qv = None if q is None or shape.nq == 0 else np.ascontiguousarray(q, dtype=ctl.dtype)
    yv = np.ascontiguousarray(yr, dtype=ctl.dtype)
    status = fn(pv.ctypes.data, D.ctypes.data, xv.ctypes.data, xc.ctypes.data, y, yv.ctypes.data,
                None if qv is None else qv.ctypes.data, ctypes.byref(u))  # fmt: skip
    return status, xv, float(u.value), xc


@pytest.mark.parametrize("float_build", [False, True], ids=["double", "float"])
@pytest.mark.parametrize("shape", ALL, ids=ALL_IDS)
def test_fused_step_equals_rhs_then_the_update(shape, float_build, cc):
    """On the conformance states (theta_hat inside its box and on both ends), the fused step
    and rhs + update + projected Euler + clamp give the same status, and x and u to rounding
    (double 1e-12, float 1e-4 relative, as C against NumPy); a theta_hat entry the former step
    puts on a box end (its projection or its clamp) is that end exactly in the fused one."""
    ctl = c_controller(shape, cc, float_build)
    P, cases = inputs(shape)
    tol = 1e-4 if float_build else 1e-12
    th, ps = shape.state_slices["theta_hat"], shape.param_slices
    ends = np.r_[P[ps["theta_min"]], P[ps["theta_max"]]].astype(ctl.dtype)
    on_an_end = 0
    old = former(shape, cc, float_build)
    for c in cases:
        x_fused, u_fused = ctl.step(c.x, c.y, c.yr, c.q, P, c.dt, method="exact")
        status, x_old, u_old, _ = compensated(old, shape, c.x, c.y, c.yr, c.q, P, c.dt)
        assert ctl.step_status == status == 0
        assert relative_error(x_fused, x_old) <= tol
        assert relative_error([u_fused], [u_old]) <= tol
        at_end = np.isin(x_old[th], ends)
        np.testing.assert_array_equal(x_fused[th][at_end], x_old[th][at_end])
        on_an_end += int(np.sum(at_end))
        assert not np.allclose(x_fused, c.x)  # a real step
    assert on_an_end > 0  # the clamp's and the projection's cases were exercised


@pytest.mark.parametrize("float_build", [False, True], ids=["double", "float"])
@pytest.mark.parametrize("shape", ALL, ids=ALL_IDS)
def test_fused_compensated_step_from_zero_is_the_plain_one(shape, float_build, cc):
    """From xc = 0 the compensated sum adds dx + 0 = dx, so the fused _step_compensated gives
    the fused _step's x and u bit for bit; its xc is what each sum lost (within an ulp of x),
    zero where the selections put theta_hat on an end."""
    ctl = c_controller(shape, cc, float_build)
    P, cases = inputs(shape)
    th, ps = shape.state_slices["theta_hat"], shape.param_slices
    eps = float(np.finfo(ctl.dtype).eps)
    for c in cases:
        x_plain, u_plain = ctl.step(c.x, c.y, c.yr, c.q, P, c.dt, method="exact")
        status, x_comp, u_comp, xc = compensated(ctl, shape, c.x, c.y, c.yr, c.q, P, c.dt)
        assert ctl.step_status == status == 0
        np.testing.assert_array_equal(x_comp, x_plain)
        assert u_comp == u_plain
        assert np.all(np.abs(xc) <= eps * np.abs(x_comp))
        ends = np.isin(x_comp[th], np.r_[P[ps["theta_min"]], P[ps["theta_max"]]])
        assert np.all(xc[th][ends] == 0.0)


@pytest.mark.parametrize("float_build", [False, True], ids=["double", "float"])
@pytest.mark.parametrize("shape", ALL, ids=ALL_IDS)
def test_fused_compensated_run_equals_the_former(shape, float_build, cc):
    """Forty samples carrying xc: the fused _step_compensated and the former one (rhs, D's
    update, the compensated sum in _finish) keep x, u and x + xc together to rounding (double
    1e-12, float 1e-4 relative); with xc carried, x + xc is the state (the compensation kept)."""
    ctl, old = c_controller(shape, cc, float_build), former(shape, cc, float_build)
    P, cases = inputs(shape)
    c = cases[1]
    tol = 1e-4 if float_build else 1e-12
    runs = []
    for lib in (ctl, old):
        x, xc, us = c.x, np.zeros(shape.nx), []
        for _ in range(40):
            status, x, u, xc = compensated(lib, shape, x, c.y, c.yr, c.q, P, c.dt, xc)
            assert status == 0
            us.append(u)
        runs.append((x, xc, np.array(us)))
    (x_new, xc_new, u_new), (x_old, xc_old, u_old) = runs
    assert relative_error(x_new, x_old) <= tol
    assert relative_error(u_new, u_old) <= tol
    total = [x.astype(float) + xc.astype(float) for x, xc in ((x_new, xc_new), (x_old, xc_old))]
    assert relative_error(*total) <= tol
    assert np.any(xc_new != 0.0) and not np.allclose(x_new, c.x)  # a real run, xc in use


@pytest.mark.parametrize("shape", ALL, ids=ALL_IDS)
def test_fused_compensated_float_step_keeps_what_the_plain_sum_loses(shape, cc):
    """Why float firmware calls it (method.md §12): 200 samples at a thousandth of the case's
    period, each increment a few ulps of x. Against the double step, the float fused
    _step_compensated's x + xc stays within 5 % of the plain float _step's error (measured:
    0.3 % to 1.7 % over these shapes); a step that dropped xc would be the plain one."""
    single, double = c_controller(shape, cc, True), c_controller(shape, cc)
    P, cases = inputs(shape)
    c = cases[1]
    dt = c.dt * 1e-3
    x_d, x_p = c.x.copy(), c.x.astype(np.float32)
    x_c, xc = x_p.copy(), np.zeros(shape.nx, dtype=np.float32)
    for _ in range(200):
        x_d, _ = double.step(x_d, c.y, c.yr, c.q, P, dt, method="exact")
        x_p, _ = single.step(x_p, c.y, c.yr, c.q, P, dt, method="exact")
        status, x_c, _, xc = compensated(single, shape, x_c, c.y, c.yr, c.q, P, dt, xc)
        assert status == single.step_status == 0
    plain = np.max(np.abs(x_p - x_d))
    assert np.max(np.abs(x_c.astype(float) + xc - x_d)) <= 0.05 * plain
    assert plain > 1e2 * float(np.finfo(np.float32).eps) * np.max(np.abs(x_d - c.x))


@pytest.mark.parametrize("shape", [Shape(4, 1, 0), Shape(4, 1, 1), DISTURBED],
                         ids=["n4r1k0", "n4r1k1", DISTURBED.tag])  # fmt: skip
def test_fused_step_refuses_what_the_former_step_refuses(shape, cc):
    """Non-finite y, yr or q: EINPUT; a state whose update overflows: ESTATE. Either way x is
    left as it was and u is the held input, exactly as rhs + update did; the fused compensated
    step refuses them too, with xc left as it was."""
    ctl = c_controller(shape, cc)
    P, cases = inputs(shape)
    c = cases[1]
    chain = shape.state_slices["u_chain"]
    big = c.x.copy()
    big[shape.state_slices["eta"]] = 1e308  # D's update of eta overflows to inf
    yr_nan = c.yr.copy()
    yr_nan[-1] = np.nan
    samples = [(c.x, np.nan, c.yr, c.q, 5), (c.x, np.inf, c.yr, c.q, 5),
               (c.x, c.y, yr_nan, c.q, 5), (big, c.y, c.yr, c.q, 6)]  # fmt: skip
    if shape.nq:
        q_nan = c.q.copy()
        q_nan[0] = np.nan
        samples.append((c.x, c.y, c.yr, q_nan, 5))
    old = former(shape, cc)
    for x, y, yr, q, code in samples:
        x_new, u = ctl.step(x, y, yr, q, P, c.dt, method="exact")
        status, x_old, u_old, _ = compensated(old, shape, x, y, yr, q, P, c.dt)
        status_c, x_c, u_c, xc = compensated(ctl, shape, x, y, yr, q, P, c.dt, np.ones(shape.nx))
        assert ctl.step_status == status == status_c == code
        np.testing.assert_array_equal(x_new, x)
        np.testing.assert_array_equal(x_old, x)
        np.testing.assert_array_equal(x_c, x)
        np.testing.assert_array_equal(xc, 1.0)  # a refused sample leaves xc alone too
        assert u_c == u
        assert u == u_old == (x[chain.start] if shape.k else 0.0)


@pytest.mark.parametrize("shape", [Shape(4, 1, 0), Shape(4, 1, 1)], ids=["n4r1k0", "n4r1k1"])
def test_a_nan_increment_lands_on_theta_max(shape, cc, monkeypatch):
    """A NaN theta_hat increment (here: D's constant T Gamma_j made NaN) passes no comparison,
    so the fused step's two selections put theta_hat_j on theta_max, as _clamp does for the
    other steps; the sample is accepted and every other value is the one of the plain step."""
    ctl = c_controller(shape, cc)
    P, cases = inputs(shape)
    c, th, ps = cases[1], shape.state_slices["theta_hat"], shape.param_slices
    x_plain, u_plain = ctl.step(c.x, c.y, c.yr, c.q, P, c.dt, method="exact")
    plain = ctl._discrete
    j = int(np.flatnonzero(x_plain[th] != P[ps["theta_max"]])[0])  # an entry off theta_max

    def poisoned(pv: np.ndarray, dt: float) -> np.ndarray:
        D = plain(pv, dt)
        gain = D[nd(shape):]
        hit = gain == dt * P[ps["gamma"]][j]  # T Gamma_j, the increment's constant
        assert np.sum(hit) == 1
        gain[hit] = np.nan
        return D

    monkeypatch.setattr(ctl, "_discrete", poisoned)
    x_nan, u_nan = ctl.step(c.x, c.y, c.yr, c.q, P, c.dt, method="exact")
    assert ctl.step_status == 0
    assert x_nan[th][j] == P[ps["theta_max"]][j] != x_plain[th][j]
    keep = np.arange(shape.nx) != th.start + j
    np.testing.assert_array_equal(x_nan[keep], x_plain[keep])
    assert u_nan == u_plain


@pytest.mark.parametrize("shape", ALL, ids=ALL_IDS)
def test_prepared_constants_equal_the_c_prepare(shape, cc):
    """Python evaluates _prepare's program (for a parameter header): the C function's values,
    to rounding; and _prepare leaves darcgen.discretization's part of D as it was."""
    ctl = c_controller(shape, cc)
    P, cases = inputs(shape)
    D = ctl._discrete(P, cases[0].dt)
    matrices = step_discretization(shape, P, cases[0].dt)
    np.testing.assert_array_equal(D[: nd(shape)], matrices)
    want = prepared_constants(design(shape), P, cases[0].dt)
    assert len(want) == len(D) - nd(shape) > 0
    assert relative_error(D[nd(shape):], want) <= 1e-14


@pytest.mark.parametrize("shape", [Shape(2, 1, 1), Shape(4, 1, 1), DISTURBED],
                         ids=["n2r1k1", "n4r1k1", DISTURBED.tag])  # fmt: skip
def test_hoisting_and_combining_keep_every_output(shape):
    """The program transformations alone, in exact arithmetic's stead double: the step program
    (rhs pruned) and the fused one (one division per divisor, coefficients combined, the
    P-only part computed by prepare and read back as leaves) give the same u, u^(k) and
    theta_hat increments at random points, to 1e-12."""
    d = design(shape)
    rhs = build_program(d, "rhs")
    sl = shape.state_slices
    plain = fused_step.step_program(rhs, sl["theta_hat"], sl["u_chain"])
    hoisted = fused_step.fused(rhs, shape)
    assert hoisted is not None
    assert hoisted.step.op_count < plain.op_count  # the constants left the sample
    inputs_ = d.inputs
    args = [inputs_.x, inputs_.y, inputs_.yr, inputs_.q, inputs_.P, TS]
    keys = list(plain.outputs)
    assert keys == list(hoisted.step.outputs)
    P, cases = inputs(shape)
    c_symbols = sorted((s for s, leaf in hoisted.step.leaves.items() if leaf.group == CONSTANTS),
                       key=lambda s: hoisted.step.leaves[s].index)  # fmt: skip
    assert len(c_symbols) == len(prepared_constants(d, P, cases[0].dt))

    def evaluate(program, extra_args, extra_values, case):
        flat = [e for key in keys for e in program.outputs[key]]
        line = [(a.symbol, a.expr) for a in program.assignments]
        f = sympy.lambdify(args + extra_args, flat, modules="numpy", cse=lambda _: (line, flat))
        q = case.q if shape.nq else np.zeros(0)
        return np.array(f(case.x, case.y, case.yr, q, P, case.dt, *extra_values), dtype=float)

    for case in cases:
        want = evaluate(plain, [], [], case)
        got = evaluate(hoisted.step, c_symbols, list(prepared_constants(d, P, case.dt)), case)
        assert relative_error(got, want) <= 1e-12


def test_factor_sums_takes_the_most_shared_factor_out_first():
    """a x + a y + b x z + 3: a is in two terms, x too; a goes first (met first), then x stays
    in one term only. The result is the same polynomial with one multiplication fewer."""
    a, b, x, y, z = sympy.symbols("a b x y z")
    e = a * x + a * y + b * x * z + 3
    got = fused_step._factored(e)
    assert sympy.expand(got - e) == 0
    assert sympy.count_ops(got) == sympy.count_ops(e) - 1
    assert any(m.is_Mul and any(t.is_Add for t in m.args) for m in got.args)
    assert fused_step._factored(sympy.Integer(2) * (x + y)) == 2 * x + 2 * y  # nothing shared


@pytest.mark.parametrize("shape", [Shape(4, 1, 1), DISTURBED], ids=["n4r1k1", DISTURBED.tag])
def test_factor_sums_is_exact_and_shorter(shape):
    """Each assignment and output of the step program, its common factors taken out, equals
    the one before, expanded (exact algebra, checked symbolically), and the program has fewer
    operations; so has the fused step it goes into."""
    rhs = build_program(design(shape), "rhs")
    sl = shape.state_slices
    program = fused_step.combine(fused_step.share_reciprocals(
        fused_step.step_program(rhs, sl["theta_hat"], sl["u_chain"])))  # fmt: skip
    factored = fused_step.factor_sums(program)
    assert factored.op_count < program.op_count
    with mock.patch.object(fused_step, "factor_sums", lambda p: p):
        without = fused_step.fused(rhs, shape)
    with_factors = fused_step.fused(rhs, shape)
    assert without is not None and with_factors is not None
    assert with_factors.step.op_count < without.step.op_count
    pairs = list(zip(program.assignments, factored.assignments, strict=True))
    assert all(p.symbol == f.symbol for p, f in pairs)
    exprs = [(p.expr, f.expr) for p, f in pairs]
    exprs += [(p, f) for key in program.outputs
              for p, f in zip(program.outputs[key], factored.outputs[key], strict=True)]
    for before, after in exprs:
        if isinstance(before, sympy.Piecewise):  # arm by arm, the same conditions
            assert [c for _, c in before.args] == [c for _, c in after.args]
            exprs += [(b, a) for (b, _), (a, _) in zip(before.args, after.args, strict=True)]
            continue
        assert sympy.expand(before - after) == 0, (before, after)


def test_a_big_design_steps_through_rhs(cc, monkeypatch, tmp_path):
    """Above FUSED_OPS the step is the former composition (one copy of the law in the file):
    D has no block c, _prepare does nothing, and _step equals _step_compensated from xc = 0
    bit for bit."""
    shape = Shape(2, 1, 1)
    monkeypatch.setattr(fused_step, "FUSED_OPS", 0)
    name = "big_n2r1k1"
    files = render(design(shape), name, "c")
    assert f"#define {name.upper()}_NC 0\n" in files[f"{name}.h"]
    assert f"#define {name.upper()}_ND {nd(shape)}\n" in files[f"{name}.h"]
    assert f"{name}_rhs(" in files[f"{name}.c"].split(f"int {name}_step(")[0]
    assert len(prepared_constants(design(shape), *inputs(shape)[:1], 0.01)) == 0
    sources = {f: files[f] for f in (f"{name}.h", f"{name}.c")}
    ctl = CController.from_sources(sources, shape, name, cc=cc, harness=False,
                                   flags=(*STRICT_FLAGS, "-O2"))  # fmt: skip
    P, cases = inputs(shape)
    for c in cases:
        x_new, u = ctl.step(c.x, c.y, c.yr, c.q, P, c.dt, method="exact")
        status, x_old, u_old, _ = compensated(ctl, shape, c.x, c.y, c.yr, c.q, P, c.dt)
        assert ctl.step_status == status
        np.testing.assert_array_equal(x_new, x_old)
        assert u == u_old


def test_the_float_files_of_the_fused_step_compile_strictly(cc, tmp_path):
    """The float pair with its fused step and _prepare under -Werror and -Wdouble-promotion
    (the contract's strict flags), loaded: its _prepare fills D->c."""
    shape = Shape(4, 1, 1)
    ctl = CController.from_sources(c_files(shape, True), shape, name_of(shape, True), cc=cc,
                                   harness=False, float_build=True,
                                   flags=(*STRICT_FLAGS, *FLOAT_FLAGS, "-O2"))  # fmt: skip
    P, cases = inputs(shape)
    D = ctl._discrete(P, cases[0].dt)
    assert D.dtype == np.float32 and np.all(np.isfinite(D[nd(shape):]))


def test_vcm_sampled_run_moves_less_than_one_percent(tmp_path, cc):
    """The VCM case sampled at 25 us with the exact step: the loop run on the fused _step and
    on the former one (the design emitted unfused) give the same tracking error within 1 %."""
    from darcgen.cases import CASES_DIR, load
    from darcgen.pipeline import build_controller
    from darcgen.simulation.engine import simulate

    text = (CASES_DIR / "vcm_firmware.toml").read_text()
    text = text.replace('extends = "vcm.toml"', f'extends = "{CASES_DIR / "vcm.toml"}"')
    text = text.replace("horizon = 0.020", "horizon = 0.004")
    text = text.replace('mode = "sampled"', 'mode = "sampled"\nstep_method = "exact"')
    path = tmp_path / "vcm_exact.toml"
    path.write_text(text)
    model = load(path).build()
    sim = model.simulation()
    controllers = {"fused": build_controller(model.shape, model.case.name),
                   "former": former(model.shape, cc)}  # fmt: skip
    runs = {key: simulate(model.truth, ctl, model.P, sim.horizon, sim.step, mode=sim.mode,
                          step_method="exact", reference=model.reference().signal(model.shape.nyr),
                          disturbance=model.basis(),
                          output_disturbance=model.output_disturbance(), x0=model.x0(),
                          delay=model.delay + sim.compute_delay, pade_order=sim.pade_order,
                          engine="python")
            for key, ctl in controllers.items()}  # fmt: skip
    assert all(r.stable for r in runs.values())
    for measure in (lambda v: np.max(np.abs(v)), lambda v: np.sqrt(np.mean(v * v))):
        fused, former_ = measure(runs["fused"].e), measure(runs["former"].e)
        assert abs(fused - former_) <= 0.01 * former_

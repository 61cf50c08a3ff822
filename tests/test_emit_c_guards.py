"""The guards of the emitted C: ``_check_params`` against certificates.validate on random P, and
steps that refuse a NaN/inf/huge sample (status, x kept, u held) and go on as if the sample
had been skipped, under ASan/UBSan in double and float."""

from __future__ import annotations

import ctypes
import re

import numpy as np
import pytest
from emit_support import (
    SANITIZE_ENV,
    c_controller,
    c_files,
    inputs,
    module,
    name_of,
    sanitized_driver,
)

from darcgen.build.driver import Case, run_cases
from darcgen.certificates import validate
from darcgen.discretization import METHODS, discretization
from darcgen.emit.c99_backend import FINITE_CODES
from darcgen.exceptions import ParameterError
from darcgen.shape import Shape

SHAPES = [Shape(4, 1, 0), Shape(2, 1, 1), Shape(3, 1, 1, p=1, l=1)]
IDS = [s.tag for s in SHAPES]


def codes(shape: Shape, float_build: bool = False) -> dict[str, int]:
    """The status codes as the header defines them."""
    name = name_of(shape, float_build)
    header = c_files(shape, float_build)[f"{name}.h"]
    found = re.finditer(rf"#define {name.upper()}_(E\w+|OK) (\d+)", header)
    return {m[1]: int(m[2]) for m in found}


def python_verdict(shape: Shape, P: np.ndarray) -> str:
    """The code certificates.validate's first complaint stands for (OK: none)."""
    try:
        validate(shape, P)
    except ParameterError as exc:
        text = str(exc)
        if m := re.match(r"parameter (\w+) has a non-finite entry", text):
            return FINITE_CODES.get(m[1], "EGAIN")
        if text.startswith("parameter box is empty"):
            return "EBOX"
        if text.startswith("the b_m interval"):
            return "EBM"
        assert text.startswith("gains "), text
        return "EGAIN"
    return "OK"


def broken(shape: Shape, P: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """P with one to three random faults of the kinds validate knows (or none, one time in 8)."""
    P = P.copy()
    ps, ib = shape.param_slices, shape.ib
    for _ in range(rng.integers(0, 4) if rng.random() > 0.125 else 0):
        kind = rng.integers(0, 5)
        if kind == 0:  # a non-finite entry anywhere
            P[rng.integers(0, shape.np)] = rng.choice([np.nan, np.inf, -np.inf])
        elif kind == 1:  # an empty box: swapped or equal ends
            j = rng.integers(0, shape.ntheta)
            lo, hi = ps["theta_min"].start + j, ps["theta_max"].start + j
            P[lo], P[hi] = (P[hi], P[lo]) if rng.random() < 0.5 else (P[hi], P[hi])
        elif kind == 2:  # a b_m interval through or touching 0
            P[ps["theta_min"].start + ib] = rng.choice([0.0, -abs(P[ps["theta_min"].start + ib])])
        elif kind == 3:  # f or r zero or negative
            key = rng.choice(["f", "r"])
            P[ps[key].start + rng.integers(0, ps[key].stop - ps[key].start)] = -rng.random()
        else:  # a negative gain that must be >= 0
            key = rng.choice(["gamma", "w", "delta", "g", "kappa", "d"])
            P[ps[key].start + rng.integers(0, ps[key].stop - ps[key].start)] = -rng.random() - 1e-3
    return P


@pytest.mark.parametrize("float_build", [False, True], ids=["double", "float"])
@pytest.mark.parametrize("shape", SHAPES, ids=IDS)
def test_check_params_agrees_with_validate_on_random_p(shape, float_build, requires_cc):
    ctl = c_controller(shape, requires_cc, float_build)
    code = codes(shape, float_build)
    assert sorted(code.values()) == list(range(len(code)))  # distinct, 0 = OK
    P0, _ = inputs(shape)
    rng = np.random.default_rng(11)
    seen = set()
    for _ in range(300):
        P = broken(shape, P0, rng)
        want = python_verdict(shape, P.astype(ctl.dtype).astype(float))
        assert ctl.check_params(P) == code[want], (want, P.tolist())
        seen.add(want)
    assert seen == {"OK", "EOBS", "EBOX", "EBM", "EGAIN"}  # every rule was exercised


def _step(ctl, shape: Shape, x: np.ndarray, y: float, yr, q, P, dt: float, method: str):
    out, u = ctl.step(x, y, yr, q, P, dt, method=method)
    return out, u, ctl.step_status


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("shape", SHAPES, ids=IDS)
def test_a_refused_sample_equals_a_skipped_one(shape, method, requires_cc):
    """x runs 12 samples; one of them NaN / inf / 1e154 (or a bad dt). The refused sample keeps
    x and holds u; the run then equals, bit for bit, the run that never had that sample."""
    ctl = c_controller(shape, requires_cc)
    code = codes(shape)
    P, cases = inputs(shape)
    c = cases[0]
    ys = np.sin(np.arange(12.0)) * abs(c.y)
    chain = shape.state_slices["u_chain"]

    def run(skip: int | None, bad: dict[str, float]) -> list[np.ndarray]:
        x, xs = c.x.copy(), []
        for j, y in enumerate(ys):
            if j == skip:
                if not bad:
                    continue
                x_bad, u_bad, status = _step(ctl, shape, x, bad.get("y", y), c.yr, c.q, P,
                                             bad.get("dt", c.dt), method)  # fmt: skip
                assert status == code[bad["want"]], bad
                np.testing.assert_array_equal(x_bad, x)  # state unchanged
                assert u_bad == (x[chain.start] if shape.k else 0.0)  # the held input
                continue
            x, _, status = _step(ctl, shape, x, y, c.yr, c.q, P, c.dt, method)
            assert status == code["OK"]
            xs.append(x)
        return xs

    skipped = run(5, {})
    for bad in ({"y": np.nan, "want": "EINPUT"}, {"y": np.inf, "want": "EINPUT"},
                {"y": -np.inf, "want": "EINPUT"}, {"y": 1e154, "want": "ESTATE"},
                {"dt": 0.0, "want": "EINPUT"}, {"dt": -c.dt, "want": "EINPUT"},
                {"dt": np.nan, "want": "EINPUT"}):  # fmt: skip
        refused = run(5, bad)
        assert len(refused) == len(skipped) == len(ys) - 1
        for a, b in zip(refused, skipped, strict=True):
            np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("float_build", [False, True], ids=["double", "float"])
@pytest.mark.parametrize("shape", [s for s in SHAPES if s.k], ids=[s.tag for s in SHAPES if s.k])
def test_a_nan_chain_holds_zero_not_nan(shape, float_build, requires_cc):
    """init_chain of a NaN first measurement gives a NaN u-chain, which every step refuses: the
    held u was that NaN, for the actuator, sample after sample; it is 0 (the C steps and the
    NumPy module's)."""
    ctl, mod = c_controller(shape, requires_cc, float_build), module(shape)
    code = codes(shape, float_build)
    P, cases = inputs(shape)
    c = cases[0]
    x = ctl.init_chain(c.x, np.nan, c.yr, c.q, P)
    assert np.isnan(x[shape.state_slices["u_chain"].start])
    for method in METHODS:
        x_next, u, status = _step(ctl, shape, x, c.y, c.yr, c.q, P, c.dt, method)
        assert status == code["ESTATE"] and u == 0.0, (method, u)
        np.testing.assert_array_equal(x_next, x)
    _, u_exact = mod.step(x, c.y, c.yr, c.q, P, discretization(shape, P, c.dt))
    _, u_rk4 = mod.step_rk4(x, c.y, c.yr, c.q, P, c.dt)
    assert u_exact == 0.0 and u_rk4 == 0.0


@pytest.mark.parametrize("shape", SHAPES, ids=IDS)
def test_nan_in_xc_puts_theta_hat_on_theta_max(shape, requires_cc):
    """A NaN that reaches theta_hat through the compensation is put on theta_max, the rule of
    every step's clamp (its xc entry zeroed); the other entries step as they would from
    xc = 0."""
    ctl = c_controller(shape, requires_cc)
    name, code = name_of(shape), codes(shape)
    fn = getattr(ctl.lib, f"{name}_step_compensated")
    fn.argtypes = [ctypes.c_void_p] * 4 + [ctypes.c_double] + [ctypes.c_void_p] * 3
    fn.restype = ctypes.c_int
    P, cases = inputs(shape)
    c, th, ps = cases[1], shape.state_slices["theta_hat"], shape.param_slices
    q = c.q.ctypes.data if shape.nq else None
    x, xc, u = c.x.copy(), np.zeros(shape.nx), ctypes.c_double()
    xc[th.start] = np.nan
    D = ctl._discrete(P, c.dt)  # with the block c that _prepare fills
    status = fn(P.ctypes.data, D.ctypes.data, x.ctypes.data, xc.ctypes.data, c.y,
                c.yr.ctypes.data, q, ctypes.byref(u))  # fmt: skip
    assert status == code["OK"]
    assert x[th.start] == P[ps["theta_max"].start] and xc[th.start] == 0.0
    x_plain, xc_plain, u_plain = c.x.copy(), np.zeros(shape.nx), ctypes.c_double()
    assert fn(P.ctypes.data, D.ctypes.data, x_plain.ctypes.data, xc_plain.ctypes.data, c.y,
              c.yr.ctypes.data, q, ctypes.byref(u_plain)) == code["OK"]  # fmt: skip
    keep = np.arange(shape.nx) != th.start
    np.testing.assert_array_equal(x[keep], x_plain[keep])
    assert u.value == u_plain.value


def _bad_cases(shape: Shape, c: Case) -> list[Case]:
    yr_nan = c.yr.copy()
    yr_nan[0] = np.nan
    return [Case(c.x, y, c.yr, c.q, c.dt) for y in (np.nan, np.inf, -np.inf, 1e154)] + [
        Case(c.x, c.y, yr_nan, c.q, c.dt), Case(c.x, c.y, c.yr, c.q, 0.0),
        Case(c.x, c.y, c.yr, c.q, -1.0), Case(c.x, c.y, c.yr, c.q, np.inf), c]  # fmt: skip


@pytest.mark.parametrize("float_build", [False, True], ids=["double", "float"])
@pytest.mark.parametrize("shape", [Shape(4, 1, 0), Shape(4, 1, 1)], ids=["n4r1k0", "n4r1k1"])
def test_sanitized_driver_with_bad_samples_and_bad_p(shape, float_build, requires_cc, tmp_path):
    """ASan + UBSan abort on any report: NaN/inf/1e154 samples, a bad dt and invalid P (b_m
    box [0, hi]; [0, 0], empty, so EBOX comes first; r = 0; theta_min > theta_max) run clean;
    every refused step keeps x (and xc) and holds u; a good sample after them steps normally."""
    code = codes(shape, float_build)
    exe = sanitized_driver(c_files(shape, float_build), name_of(shape, float_build), tmp_path,
                           requires_cc, float_build)  # fmt: skip
    P, cases = inputs(shape)
    ps, ib, chain = shape.param_slices, shape.ib, shape.state_slices["u_chain"]
    bad_bm, bad_zero, bad_r, bad_box = P.copy(), P.copy(), P.copy(), P.copy()
    bad_bm[ps["theta_min"].start + ib] = 0.0
    bad_zero[ps["theta_min"].start + ib] = bad_zero[ps["theta_max"].start + ib] = 0.0
    bad_r[ps["r"]] = 0.0
    bad_box[ps["theta_min"].start], bad_box[ps["theta_max"].start] = (
        P[ps["theta_max"].start], P[ps["theta_min"].start])  # fmt: skip
    for params, want in ((P, "OK"), (bad_bm, "EBM"), (bad_zero, "EBOX"), (bad_r, "EGAIN"),
                         (bad_box, "EBOX")):  # fmt: skip
        batch = _bad_cases(shape, cases[2])
        results = run_cases(exe, shape, params, batch, env=SANITIZE_ENV)
        assert len(results) == len(batch)
        for c, got in zip(batch, results, strict=True):
            assert got["check_params"][0] == code[want]
            x0 = c.x.astype(np.float32 if float_build else float)
            # the plain step refuses exactly what the compensated one refuses
            assert got["step_status"][0] == got["step_compensated_status"][0]
            for step in ("step", "step_compensated", "step_rk4"):
                status = int(got[f"{step}_status"][0])
                assert status in (code["OK"], code["EINPUT"], code["ESTATE"])
                if not (np.isfinite(c.y) and np.all(np.isfinite(c.yr)) and np.isfinite(c.dt)
                        and c.dt > 0):  # fmt: skip
                    assert status == code["EINPUT"], (step, c)
                if status != code["OK"]:
                    np.testing.assert_array_equal(got[f"{step}_x"], x0)
                    assert got[f"{step}_u"][0] == (x0[chain.start] if shape.k else 0.0)
                else:
                    assert np.all(np.isfinite(got[f"{step}_x"]))
            if status != code["OK"]:
                np.testing.assert_array_equal(got["step_compensated_xc"], 0.0)
        if want == "OK":  # the last, good case steps
            assert results[-1]["step_status"][0] == code["OK"]
            assert not np.array_equal(results[-1]["step_x"], cases[2].x)


@pytest.mark.parametrize("shape", SHAPES, ids=IDS)
def test_numpy_step_refuses_per_batch_column_as_c_does(shape, requires_cc):
    """A batch of three columns, the middle one NaN y: the module's step keeps that column's x
    and holds its u (like the C step), and the other columns equal the C step."""
    mod, ctl = module(shape), c_controller(shape, requires_cc)
    P, cases = inputs(shape)
    c = cases[3]
    ys = np.array([c.y, np.nan, -c.y])
    x = np.repeat(c.x[:, None], 3, axis=1)
    yr = np.repeat(c.yr[:, None], 3, axis=1)
    q = np.repeat(c.q[:, None], 3, axis=1)
    x_next, u = mod.step(x, ys, yr, q, P, discretization(shape, P, c.dt))
    x_rk4, u_rk4 = mod.step_rk4(x, ys, yr, q, P, c.dt)
    for b in range(3):
        for method, got_x, got_u in (("exact", x_next, u), ("rk4", x_rk4, u_rk4)):
            want_x, want_u = ctl.step(c.x, ys[b], c.yr, c.q, P, c.dt, method=method)
            np.testing.assert_allclose(got_x[:, b], want_x, rtol=1e-12, atol=1e-14)
            assert got_u[b] == pytest.approx(want_u, rel=1e-12, abs=1e-14)
    np.testing.assert_array_equal(x_next[:, 1], c.x)
    np.testing.assert_array_equal(x_rk4[:, 1], c.x)

"""Tests of darcgen.plant (realizations, units, canonical forms) and the VCM data of
darcgen.study.paper."""

from __future__ import annotations

import control
import numpy as np
import pytest

from darcgen.cases import load
from darcgen.exceptions import CaseError, DarcgenError, ParameterError
from darcgen.plant import (
    canonical_coefficients,
    conjugate_pairs,
    from_zpk,
    modal_sum,
    observer_form,
    scale_input,
    scale_output,
    scale_time,
    theta_true,
)
from darcgen.study.paper import PAPER_PATH, paper_data
from darcgen.study.plants import VCM_CASE, vcm_full_model


def zpk_response(zeros, poles, gain, w):
    """Reference: evaluate gain * prod(s - z) / prod(s - p) directly on s = j w."""
    s = 1j * np.asarray(w, dtype=float)[:, None]
    return gain * np.prod(s - np.asarray(zeros)[None, :], axis=1) / np.prod(
        s - np.asarray(poles)[None, :], axis=1
    )


def ss_response(sys, w):
    a, b, c, d = (np.asarray(x) for x in (sys.A, sys.B, sys.C, sys.D))
    out = []
    for wi in np.atleast_1d(w):
        out.append((c @ np.linalg.solve(1j * wi * np.eye(a.shape[0]) - a, b) + d)[0, 0])
    return np.array(out)


def assert_same_roots(got, want, atol):
    """Each expected root is matched by a distinct computed one (order-free comparison)."""
    got = list(np.asarray(got, dtype=complex))
    for r in np.asarray(want, dtype=complex):
        j = int(np.argmin([abs(g - r) for g in got]))
        assert abs(got.pop(j) - r) <= atol, (r, got)
    assert not got


def one_line(exc: pytest.ExceptionInfo) -> str:
    msg = str(exc.value)
    assert msg and "\n" not in msg
    return msg


# -- conjugate_pairs ---------------------------------------------------------------------------
def test_conjugate_pairs_expands_table_rows():
    r = conjugate_pairs([-1.0, -2.0], [3.0, -4.0], [5.0])
    np.testing.assert_array_equal(r, [-1 + 3j, -1 - 3j, -2 + 4j, -2 - 4j, 5.0])


@pytest.mark.parametrize(
    ("re", "im", "rule"),
    [([-1.0, -2.0], [1.0], "as many"), ([-1.0], [0.0], "nonzero imaginary")],
)
def test_conjugate_pairs_errors(re, im, rule):
    with pytest.raises(ParameterError) as exc:
        conjugate_pairs(re, im)
    assert rule in one_line(exc)


# -- from_zpk ----------------------------------------------------------------------------------
ZPK_CASES = {
    "strictly proper": ([-1.0], [-2.0, -3.0 + 4.0j, -3.0 - 4.0j], 5.0),
    "biproper": ([-1.0 + 1.0j, -1.0 - 1.0j, 7.0], [-2.0, -0.5 + 9.0j, -0.5 - 9.0j], -2.5),
    "no zeros": ([], [-1.0, -10.0, -100.0], 1e3),
    "repeated real poles": ([3.0], [-2.0, -2.0, -2.0], 1.0),
    "repeated complex poles": ([], [-1 + 2j, -1 - 2j, -1 + 2j, -1 - 2j], 4.0),
    "integrators": ([-1.0], [0.0, 0.0, -5.0], 2.0),
    "complex zeros, real poles": ([-1 + 5j, -1 - 5j], [-1.0, -2.0, -3.0], 1.0),
    "real zeros, complex poles": ([-4.0, 6.0], [-1 + 1j, -1 - 1j], -0.3),
    "odd both": ([-0.3, -1 + 1j, -1 - 1j], [-0.1, -2.0, -3 + 3j, -3 - 3j, -50.0], 7.0),
}


@pytest.mark.parametrize("case", sorted(ZPK_CASES))
def test_from_zpk_is_exact(case):
    zeros, poles, gain = ZPK_CASES[case]
    sys = from_zpk(zeros, poles, gain)
    assert sys.nstates == len(poles)
    assert np.isrealobj(sys.A) and np.isrealobj(sys.B) and np.isrealobj(sys.C)
    w = np.logspace(-2, 3, 41)
    ref = zpk_response(zeros, poles, gain, w)
    np.testing.assert_allclose(ss_response(sys, w), ref, rtol=1e-11)
    expect_d = gain if len(zeros) == len(poles) else 0.0
    assert sys.D[0, 0] == pytest.approx(expect_d, rel=1e-14, abs=0.0)
    # the poles are the state matrix's eigenvalues (repeated ones only to sqrt(eps))
    assert_same_roots(np.linalg.eigvals(sys.A), poles, atol=1e-6)


def test_from_zpk_random_wide_spread():
    """Roots over eight decades: a companion form would lose everything, the cascade nothing."""
    rng = np.random.default_rng(7)
    for _ in range(5):
        wp = 10 ** rng.uniform(0, 8, 5)
        poles = np.concatenate([-0.02 * wp + 1j * wp, -0.02 * wp - 1j * wp, [-3.0]])
        wz = 10 ** rng.uniform(0, 8, 4)
        zr = rng.choice([-1, 1], 4) * 0.05 * wz
        zeros = np.concatenate([zr + 1j * wz, zr - 1j * wz, [-7.0]])
        sys = from_zpk(zeros, poles, 3.0)
        w = np.logspace(-1, 9, 300)
        np.testing.assert_allclose(
            ss_response(sys, w), zpk_response(zeros, poles, 3.0, w), rtol=1e-10
        )


def test_from_zpk_cancels_common_roots():
    sys = from_zpk([-2.0, -1.0], [-1.0, -3.0, -4.0], 2.0)
    assert sys.nstates == 2
    w = np.logspace(-1, 2, 7)
    np.testing.assert_allclose(
        ss_response(sys, w), zpk_response([-2.0], [-3.0, -4.0], 2.0, w), rtol=1e-12
    )


@pytest.mark.parametrize(
    ("zeros", "poles", "gain", "rule"),
    [
        ([-1.0, -2.0], [-1.5], 1.0, "improper"),
        ([], [], 1.0, "at least one pole"),
        ([], [-1.0], 0.0, "nonzero"),
        ([], [-1.0], float("inf"), "finite"),
        ([], [-1.0 + 1.0j], 1.0, "no conjugate"),
        ([-1.0 + 1.0j, -1.0 - 2.0j], [-1.0, -2.0], 1.0, "no conjugate"),
        ([-1.0], [-1.0], 1.0, "static gain"),
        ([], [float("nan")], 1.0, "finite"),
    ],
)
def test_from_zpk_errors(zeros, poles, gain, rule):
    with pytest.raises(ParameterError) as exc:
        from_zpk(zeros, poles, gain)
    assert rule in one_line(exc)


# -- the VCM -----------------------------------------------------------------------------------
def test_paper_data_is_packaged_and_parsed():
    assert PAPER_PATH.is_file()
    assert PAPER_PATH.parent.parent.name == "darcgen"
    data = paper_data()
    assert set(data) >= {"seek", "hankel_singular_values", "reduced", "paper_results"}
    data["seek"]["track_pitch_um"] = 0.0  # a fresh dict each call
    assert paper_data()["seek"]["track_pitch_um"] > 0.0


def test_vcm_full_model_matches_table_1():
    """The realization of the case file's [plant] (Table 1) has its roots, gain and response."""
    data = dict(load(VCM_CASE).plant.values)
    sys = vcm_full_model()
    assert (sys.nstates, sys.ninputs, sys.noutputs) == (12, 1, 1)
    assert sys.input_labels == ["u"] and sys.output_labels == ["y"]
    assert sys.D[0, 0] == pytest.approx(data["gain"], rel=1e-14)  # biproper
    assert control.dcgain(sys) == pytest.approx(93.6, abs=0.05)  # um/V, positive
    poles, zeros = np.array(data["poles"]), np.array(data["zeros"])
    assert poles.size == zeros.size == 12
    w = np.logspace(0, 7, 200)
    np.testing.assert_allclose(
        ss_response(sys, w), zpk_response(zeros, poles, data["gain"], w), rtol=1e-11
    )
    assert_same_roots(np.linalg.eigvals(sys.A), poles, atol=1e-10 * np.max(np.abs(poles)))
    # non-minimum phase: the pair 24248 +- 73828j and the real zero 25886
    assert np.sum(np.real(sys.zeros()) > 0) == 3


def test_vcm_full_model_rejects_bad_data(monkeypatch, tmp_path):
    bad = tmp_path / "vcm.toml"
    monkeypatch.setattr("darcgen.study.plants.VCM_CASE", bad)
    with pytest.raises(CaseError) as exc:
        vcm_full_model()
    assert "cannot read" in one_line(exc)
    text = (VCM_CASE).read_text()
    bad.write_text(text.replace("gain = -0.028947", "gain = 0.0"))
    with pytest.raises(CaseError) as exc:
        vcm_full_model()
    assert "[plant].gain: must be nonzero" in one_line(exc)


# -- modal_sum ---------------------------------------------------------------------------------
def test_modal_sum_matches_formula():
    res, om, ze = [3.0, -2e6, 5e8], [0.0, 900.0, 3e4], [0.0, 0.2, 0.01]
    sys = modal_sum(res, om, ze)
    assert sys.nstates == 6 and sys.D[0, 0] == 0.0
    for s in 1j * np.logspace(1, 6, 30):
        ref = sum(a / (s * s + 2 * z * w * s + w * w) for a, w, z in zip(res, om, ze, strict=True))
        assert complex(sys(s)) == pytest.approx(ref, rel=1e-12)
    assert np.sum(np.abs(np.linalg.eigvals(sys.A)) < 1e-12) == 2  # the rigid-body mode


def test_modal_sum_merges_and_drops_modes():
    sys = modal_sum([1.0, 2.0, 0.0], [5.0, 5.0, 7.0], [0.1, 0.1, 0.3])
    assert sys.nstates == 2
    assert control.dcgain(sys) == pytest.approx(3.0 / 25.0, rel=1e-12)


def test_modal_sum_overdamped_mode():
    sys = modal_sum([6.0], [2.0], [1.25])  # s^2 + 5 s + 4 = (s + 1)(s + 4)
    np.testing.assert_allclose(np.sort(np.linalg.eigvals(sys.A).real), [-4.0, -1.0])
    assert control.dcgain(sys) == pytest.approx(1.5, rel=1e-12)


@pytest.mark.parametrize(
    ("args", "rule"),
    [
        (([1.0, 2.0], [1.0], [0.1]), "equally long"),
        (([1.0], [-1.0], [0.1]), ">= 0"),
        (([0.0], [1.0], [0.1]), "every residue is zero"),
        (([1.0], [float("nan")], [0.1]), "finite"),
    ],
)
def test_modal_sum_errors(args, rule):
    with pytest.raises(ParameterError) as exc:
        modal_sum(*args)
    assert rule in one_line(exc)


# -- units -------------------------------------------------------------------------------------
@pytest.mark.parametrize("t_unit", [1e-3, 1e-6, 2.0])
def test_scale_time_is_exact(t_unit):
    sys = vcm_full_model()
    new = scale_time(sys, t_unit)
    np.testing.assert_array_equal(new.C, sys.C)
    np.testing.assert_array_equal(new.D, sys.D)
    np.testing.assert_allclose(new.A, sys.A * t_unit, rtol=1e-15)
    np.testing.assert_allclose(new.B, sys.B * t_unit, rtol=1e-15)
    w = np.logspace(1, 6, 60)  # rad/s
    np.testing.assert_allclose(ss_response(new, w * t_unit), ss_response(sys, w), rtol=1e-12)
    assert new.input_labels == ["u"] and new.output_labels == ["y"]


def test_scale_time_vcm_in_ms_is_well_scaled():
    """method.md section 7: in ms the VCM's poles are O(1)..O(1e2)."""
    poles = np.linalg.eigvals(scale_time(vcm_full_model(), 1e-3).A)
    assert 0.5 < np.min(np.abs(poles)) and np.max(np.abs(poles)) < 100.0


def test_scale_output_and_input_are_exact():
    sys = vcm_full_model()
    w = np.logspace(1, 6, 25)
    g = ss_response(sys, w)
    mm = scale_output(sys, 1e-3)  # um -> mm
    np.testing.assert_allclose(ss_response(mm, w), 1e-3 * g, rtol=1e-13)
    np.testing.assert_array_equal(mm.A, sys.A)
    np.testing.assert_array_equal(mm.B, sys.B)
    mv = scale_input(sys, 1e3)  # V -> mV: 1 mV moves the head 1e-3 as far as 1 V
    np.testing.assert_allclose(ss_response(mv, w), 1e-3 * g, rtol=1e-13)
    np.testing.assert_array_equal(mv.A, sys.A)
    np.testing.assert_array_equal(mv.C, sys.C)
    # composition in the method.md units (ms, um, V) keeps the DC gain
    ms = scale_time(sys, 1e-3)
    assert control.dcgain(ms) == pytest.approx(control.dcgain(sys), rel=1e-12)


def test_scaling_keeps_transfer_function_type():
    g = control.tf([2.0], [1.0, 3.0])
    out = scale_time(g, 0.5)
    assert isinstance(out, control.TransferFunction)
    assert complex(out(1j)) == pytest.approx(complex(g(2j)), rel=1e-13)
    assert complex(scale_output(g, 3.0)(1j)) == pytest.approx(3.0 * complex(g(1j)), rel=1e-13)
    assert complex(scale_input(g, 4.0)(1j)) == pytest.approx(complex(g(1j)) / 4.0, rel=1e-13)


@pytest.mark.parametrize(
    ("call", "rule"),
    [
        (lambda g: scale_time(g, 0.0), "nonzero"),
        (lambda g: scale_time(g, -1e-3), "positive"),
        (lambda g: scale_time(g, float("nan")), "finite"),
        (lambda g: scale_output(g, 0.0), "nonzero"),
        (lambda g: scale_input(g, float("inf")), "finite"),
        (lambda g: scale_time(control.c2d(g, 0.1), 1e-3), "continuous-time"),
        (lambda g: scale_time(np.eye(2), 1e-3), "control.StateSpace"),
    ],
)
def test_scaling_errors(call, rule):
    g = control.ss([[-1.0]], [[1.0]], [[1.0]], [[0.0]])
    with pytest.raises(ParameterError) as exc:
        call(g)
    assert rule in one_line(exc)


# -- observer form, canonical coefficients, theta ----------------------------------------------
def random_coefficients(rng, n, rho):
    a = rng.uniform(-2.0, 2.0, n)
    b = rng.uniform(-2.0, 2.0, n - rho + 1)
    b[0] = rng.choice([-1, 1]) * rng.uniform(0.5, 2.0)
    return a, b


SHAPES = [(1, 1), (2, 1), (2, 2), (3, 2), (4, 1), (5, 3), (6, 6), (8, 2), (10, 1)]


@pytest.mark.parametrize(("n", "rho"), SHAPES)
def test_observer_form_transfer_function(n, rho):
    rng = np.random.default_rng(10 * n + rho)
    a, b = random_coefficients(rng, n, rho)
    am, bm, cm = observer_form(a, b)
    assert am.shape == (n, n) and bm.shape == (n, 1) and cm.shape == (1, n)
    for s in [0.3j, 1.0 + 2.0j, -0.7 + 0.1j, 5j]:
        g = (cm @ np.linalg.solve(s * np.eye(n) - am, bm))[0, 0]
        assert g == pytest.approx(np.polyval(b, s) / np.polyval(np.r_[1.0, a], s), rel=1e-10)


def test_observer_form_layout_is_method_md():
    """Row i of x' is x_{i+1} - a_{n-i} y + b_{n-i} u (i >= rho), y = x_1; n = 3, rho = 2."""
    am, bm, cm = observer_form([3.0, 5.0, 7.0], [11.0, 13.0])
    np.testing.assert_array_equal(am, [[-3.0, 1.0, 0.0], [-5.0, 0.0, 1.0], [-7.0, 0.0, 0.0]])
    np.testing.assert_array_equal(bm, [[0.0], [11.0], [13.0]])
    np.testing.assert_array_equal(cm, [[1.0, 0.0, 0.0]])


@pytest.mark.parametrize(("n", "rho"), SHAPES)
def test_canonical_coefficients_round_trip(n, rho):
    rng = np.random.default_rng(100 + 10 * n + rho)
    a, b = random_coefficients(rng, n, rho)
    am, bm, cm = observer_form(a, b)
    t = rng.standard_normal((n, n)) + 3.0 * np.eye(n)  # a random, well-conditioned basis
    ti = np.linalg.inv(t)
    sys = control.ss(ti @ am @ t, ti @ bm, cm @ t, np.zeros((1, 1)))
    a2, b2 = canonical_coefficients(sys)
    assert a2.shape == (n,) and b2.shape == (n - rho + 1,)
    np.testing.assert_allclose(a2, a, rtol=1e-8, atol=1e-9)
    np.testing.assert_allclose(b2, b, rtol=1e-8, atol=1e-9)


def test_canonical_coefficients_of_transfer_function():
    a, b = canonical_coefficients(control.tf([2.0, 6.0], [1.0, 3.0, 2.0]))
    np.testing.assert_allclose(a, [3.0, 2.0], rtol=1e-12)
    np.testing.assert_allclose(b, [2.0, 6.0], rtol=1e-12)


def test_canonical_coefficients_zero_at_origin():
    a, b = canonical_coefficients(control.tf([1.0, 0.0], [1.0, 2.0, 5.0]))
    np.testing.assert_allclose(b, [1.0, 0.0], atol=1e-12)


@pytest.mark.parametrize(
    ("sys", "rule"),
    [
        (control.ss(np.diag([-1.0, -2.0]), np.eye(2), np.eye(2), np.zeros((2, 2))), "SISO"),
        (control.ss([[-1.0]], [[1.0]], [[1.0]], [[0.5]]), "strictly proper"),
        (control.ss([[-1.0]], [[1.0]], [[0.0]], [[0.0]]), "identically zero"),
        (control.ss([], [], [], [[1.0]]), "n >= 1"),
    ],
)
def test_canonical_coefficients_errors(sys, rule):
    with pytest.raises(ParameterError) as exc:
        canonical_coefficients(sys)
    assert rule in one_line(exc)


def test_theta_true_order():
    th = theta_true([3.0, 2.0, 1.0], [5.0, 4.0], sigma=[0.5])
    np.testing.assert_array_equal(th, [-3.0, -2.0, -1.0, 5.0, 4.0, 0.5])
    assert theta_true([1.0], [2.0]).shape == (2,)


@pytest.mark.parametrize(
    ("a", "b", "rule"),
    [([1.0], [1.0, 2.0], "relative degree"), ([1.0, 2.0], [], "relative degree")],
)
def test_theta_true_errors(a, b, rule):
    with pytest.raises(ParameterError) as exc:
        theta_true(a, b)
    assert rule in one_line(exc)


@pytest.mark.parametrize(
    ("a", "b", "rule"),
    [
        ([1.0, 2.0], [1.0, 2.0, 3.0], "relative degree"),
        ([], [1.0], "n >= 1"),
        ([1.0, 2.0], [0.0, 1.0], "b_m must be nonzero"),
        ([np.inf, 2.0], [1.0], "finite"),
    ],
)
def test_observer_form_errors(a, b, rule):
    with pytest.raises(ParameterError) as exc:
        observer_form(a, b)
    assert rule in one_line(exc)


def test_errors_are_darcgen_errors():
    assert issubclass(ParameterError, DarcgenError) and issubclass(CaseError, DarcgenError)

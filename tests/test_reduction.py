"""Tests of darcgen.reduction against Glover's theory, analytic cases and the seed's VCM tables.

Measured on the VCM (recorded here because Table 3's zeros do not reproduce, as expected):
the order-4 optimal Hankel-norm approximation (stable part, no feedthrough) has

    poles  -253.032 +- 908.249j, -86.583 +- 1477.414j   (Table 3: -254 +- 908j, -86 +- 1481j)
    zeros  -34786.47, -129.868 +- 1485.823j             (Table 3: -51010, -129 +- 9083j)
    DC gain 99.189 um/V (full model 93.598 um/V), ||G - G4||_H = sigma_5 = 3.58305

test_vcm_reduced_zeros_regression pins these numbers and prints them (pytest -s).
"""

from __future__ import annotations

import math

import control
import numpy as np
import pytest
import scipy.linalg

from darcgen.exceptions import ParameterError
from darcgen.plant import canonical_coefficients, scale_time
from darcgen.reduction import (
    balanced_realization,
    balanced_truncation,
    hankel_norm,
    hankel_norm_approx,
    hankel_singular_values,
    hinf_norm,
    reduce,
    without_fast_zeros,
)
from darcgen.study.paper import paper_data
from darcgen.study.plants import vcm_full_model


def rand_stable(rng: np.random.Generator, n: int, p: int = 1, m: int = 1) -> control.StateSpace:
    """Random stable model: modal blocks over two decades, hidden by an orthogonal basis."""
    blocks = []
    i = 0
    while i < n:
        if n - i >= 2 and rng.random() < 0.6:
            sig, w = -(10 ** rng.uniform(-1, 1)), 10 ** rng.uniform(-1, 1.5)
            blocks.append(np.array([[sig, w], [-w, sig]]))
            i += 2
        else:
            blocks.append(np.array([[-(10 ** rng.uniform(-1, 1))]]))
            i += 1
    q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    a = q @ scipy.linalg.block_diag(*blocks) @ q.T
    return control.ss(
        a, rng.standard_normal((n, m)), rng.standard_normal((p, n)), rng.standard_normal((p, m))
    )


def distinct_hsv_system(seed: int, n: int, p: int = 1, m: int = 1) -> control.StateSpace:
    """A random system with well-separated HSVs (no accidental near-multiplicity).

    The dynamic range is capped at sigma_n > 1e-3 sigma_1: the computed approximant's error
    relative to sigma_{k+1} grows like eps (sigma_1 / sigma_{k+1})^2 (see hankel_norm_approx),
    and these tests check Glover's identities to 1e-6, not the limits of double precision.
    """
    rng = np.random.default_rng(seed)
    for _ in range(500):
        sys = rand_stable(rng, n, p, m)
        h = hankel_singular_values(sys)
        if np.all(h[1:] / h[:-1] < 0.97) and h[-1] > 1e-3 * h[0]:
            return sys
    raise AssertionError("no system with distinct HSVs found")  # pragma: no cover


def gramians(sys: control.StateSpace) -> tuple[np.ndarray, np.ndarray]:
    a, b, c = (np.asarray(x) for x in (sys.A, sys.B, sys.C))
    p = scipy.linalg.solve_continuous_lyapunov(a, -b @ b.T)
    q = scipy.linalg.solve_continuous_lyapunov(a.T, -c.T @ c)
    return p, q


def response(sys, w):
    return np.array([np.asarray(sys(1j * wi)) for wi in w])


def one_line(exc: pytest.ExceptionInfo) -> str:
    msg = str(exc.value)
    assert msg and "\n" not in msg
    return msg


RANDOM_CASES = [(1, 6, 1, 1), (2, 8, 1, 1), (3, 9, 1, 1), (4, 7, 2, 2), (5, 6, 2, 1), (6, 5, 1, 3)]


# -- Hankel singular values and balancing ------------------------------------------------------
def test_hsv_analytic():
    # 1 / ((s + 1)(s + 2)): sigma = (sqrt(17) +- 3) / 24
    h = hankel_singular_values(control.tf([1.0], [1.0, 3.0, 2.0]))
    np.testing.assert_allclose(h, [(math.sqrt(17) + 3) / 24, (math.sqrt(17) - 3) / 24], rtol=1e-13)
    # first order b c / (s - a): sigma = |b c| / (2 |a|)
    assert hankel_norm(control.ss([[-4.0]], [[2.0]], [[-3.0]], [[7.0]])) == pytest.approx(0.75)


@pytest.mark.parametrize(("seed", "n", "p", "m"), RANDOM_CASES)
def test_hsv_match_gramian_eigenvalues(seed, n, p, m):
    sys = rand_stable(np.random.default_rng(seed), n, p, m)
    pg, qg = gramians(sys)
    ref = np.sort(np.sqrt(np.abs(np.linalg.eigvals(pg @ qg))))[::-1]
    # eig(P Q) is the less accurate of the two for small HSVs, hence the absolute tolerance
    np.testing.assert_allclose(hankel_singular_values(sys), ref, rtol=1e-9, atol=1e-9 * ref[0])


@pytest.mark.parametrize(("seed", "n", "p", "m"), RANDOM_CASES)
def test_balanced_realization(seed, n, p, m):
    sys = rand_stable(np.random.default_rng(seed), n, p, m)
    bal, hsv = balanced_realization(sys)
    assert bal.nstates == n and np.all(np.diff(hsv) <= 0)
    pg, qg = gramians(bal)
    np.testing.assert_allclose(pg, np.diag(hsv), atol=1e-10 * hsv[0])
    np.testing.assert_allclose(qg, np.diag(hsv), atol=1e-10 * hsv[0])
    w = np.logspace(-2, 2, 9)
    np.testing.assert_allclose(response(bal, w), response(sys, w), rtol=1e-10, atol=1e-12)


def test_balanced_realization_removes_hidden_states():
    # the mode at -5 is uncontrollable
    sys = control.ss(np.diag([-1.0, -2.0, -5.0]), [[1.0], [1.0], [0.0]], [[1.0, -1.0, 1.0]], 0)
    assert hankel_singular_values(sys)[-1] < 1e-14
    bal, hsv = balanced_realization(sys)
    assert bal.nstates == 2 and hsv.size == 2
    np.testing.assert_allclose(hsv, [(math.sqrt(17) + 3) / 24, (math.sqrt(17) - 3) / 24])
    assert hankel_norm_approx(sys, 2).nstates == 2  # already minimal: exact
    assert hankel_norm_approx(sys, 1).nstates == 1


# -- Glover's optimal Hankel-norm approximation ------------------------------------------------
@pytest.mark.parametrize(("seed", "n", "p", "m"), RANDOM_CASES)
def test_hankel_norm_approx_glover_properties(seed, n, p, m):
    sys = distinct_hsv_system(seed, n, p, m)
    h = hankel_singular_values(sys)
    for k in range(1, n):
        gk = hankel_norm_approx(sys, k)  # Glover's D
        assert gk.nstates == k
        assert np.max(np.linalg.eigvals(gk.A).real) < 0
        # optimal: the Hankel norm of the error is exactly sigma_{k+1}
        assert hankel_norm(sys - gk) == pytest.approx(h[k], rel=1e-6)
        # Glover's L-infinity bound for the stable part with D_hat, and the classical 2x tail
        err = hinf_norm(sys - gk)
        assert h[k] * (1 - 1e-6) <= err  # no order-k model does better than sigma_{k+1}
        assert err <= (h[k] + 2 * h[k + 1 :].sum()) * (1 + 1e-6)
        assert err <= 2 * h[k:].sum()


@pytest.mark.parametrize(("seed", "n", "p", "m"), RANDOM_CASES[:3])
def test_hankel_norm_approx_no_feedthrough(seed, n, p, m):
    sys = distinct_hsv_system(seed, n, p, m)
    k = n // 2
    full = hankel_norm_approx(sys, k)
    bare = hankel_norm_approx(sys, k, feedthrough="none")
    np.testing.assert_array_equal(bare.D, np.zeros_like(bare.D))
    w = np.logspace(-2, 2, 9)
    np.testing.assert_allclose(
        response(bare, w) + full.D[0, 0], response(full, w), rtol=1e-9, atol=1e-12
    )


def test_hankel_norm_approx_first_order_analytic():
    # 1 / ((s + 1)(s + 2)) -> order 1: the error is all-pass with gain sigma_2
    sys = control.ss(control.tf([1.0], [1.0, 3.0, 2.0]))
    s2 = (math.sqrt(17) - 3) / 24
    g1 = hankel_norm_approx(sys, 1)
    assert hankel_norm(sys - g1) == pytest.approx(s2, rel=1e-12)
    assert hinf_norm(sys - g1) == pytest.approx(s2, rel=1e-9)  # k = n - 1: exactly all-pass
    w = np.logspace(-3, 3, 25)
    np.testing.assert_allclose(np.abs(response(sys - g1, w)), s2, rtol=1e-9)


def test_hankel_norm_approx_repeated_hsv():
    """diag(G1, G1) has every HSV twice: the sigma block of the dilation has multiplicity 2."""
    g1 = distinct_hsv_system(11, 4)
    h1 = hankel_singular_values(g1)
    sys = control.append(g1, g1)
    h = hankel_singular_values(sys)
    np.testing.assert_allclose(h, np.repeat(h1, 2), rtol=1e-10)
    for k in (2, 4, 6):
        gk = hankel_norm_approx(sys, k)
        assert gk.nstates == k
        assert hankel_norm(sys - gk) == pytest.approx(h[k], rel=1e-6)
        err = hinf_norm(sys - gk)
        assert h[k] * (1 - 1e-6) <= err <= (h[k] + 2 * h[k + 2 :: 2].sum()) * (1 + 1e-6)
    with pytest.raises(ParameterError) as exc:
        hankel_norm_approx(sys, 3)
    assert "use order 2 or 4" in one_line(exc)
    with pytest.raises(ParameterError):
        balanced_truncation(sys, 5)


# -- balanced truncation -----------------------------------------------------------------------
@pytest.mark.parametrize(("seed", "n", "p", "m"), RANDOM_CASES)
def test_balanced_truncation_bound(seed, n, p, m):
    sys = distinct_hsv_system(seed, n, p, m)
    h = hankel_singular_values(sys)
    for k in range(1, n):
        gk = balanced_truncation(sys, k)
        assert gk.nstates == k
        np.testing.assert_array_equal(gk.D, sys.D)
        err = hinf_norm(sys - gk)
        assert h[k] * (1 - 1e-6) <= err <= 2 * h[k:].sum() * (1 + 1e-6)  # "=" for k = n - 1
        # the truncated model stays balanced, with the leading HSVs
        np.testing.assert_allclose(hankel_singular_values(gk), h[:k], rtol=1e-6, atol=1e-6 * h[k])


# -- H-infinity norm ---------------------------------------------------------------------------
@pytest.mark.parametrize("zeta", [0.5, 0.1, 1e-2, 1e-4])
def test_hinf_norm_resonance(zeta):
    w0 = 3.7e4
    sys = control.tf([w0**2], [1.0, 2 * zeta * w0, w0**2])
    assert hinf_norm(sys) == pytest.approx(1 / (2 * zeta * math.sqrt(1 - zeta**2)), rel=1e-9)


def test_hinf_norm_simple_cases():
    assert hinf_norm(control.tf([3.0], [1.0, 1.0])) == pytest.approx(3.0, rel=1e-12)  # w = 0
    assert hinf_norm(control.tf([1.0, 2.0], [1.0, 1.0])) == pytest.approx(2.0, rel=1e-12)
    assert hinf_norm(control.tf([-1.0, 1.0], [1.0, 2.0])) == pytest.approx(1.0, rel=1e-12)  # inf
    mimo = control.append(control.ss(control.tf([2.0], [1.0, 1.0])), control.ss(control.tf(
        [1.0], [1.0, 0.1, 1.0])))
    assert hinf_norm(mimo) == pytest.approx(1 / (0.1 * math.sqrt(1 - 0.0025)), rel=1e-9)
    assert hinf_norm(control.ss([], [], [], [[3.0, 4.0]])) == pytest.approx(5.0)


def test_hamiltonian_crossings():
    """The certificate in hinf_norm: imaginary Hamiltonian eigenvalues where |G(jw)| = gamma."""
    from darcgen.reduction import _imaginary_crossings

    def crossings(tf, gamma):
        ss = control.ss(tf)
        return _imaginary_crossings(*(np.asarray(x) for x in (ss.A, ss.B, ss.C, ss.D)), gamma)

    np.testing.assert_allclose(crossings(control.tf([1.0], [1.0, 1.0]), 0.5), [math.sqrt(3)])
    # (s + 2) / (s + 1): |G|^2 = (w^2 + 4) / (w^2 + 1) = 2.25 at w^2 = 1.4 (D != 0 path)
    np.testing.assert_allclose(crossings(control.tf([1.0, 2.0], [1.0, 1.0]), 1.5), [1.4**0.5])
    assert crossings(control.tf([1.0], [1.0, 1.0]), 1.1).size == 0


@pytest.mark.parametrize("seed", range(5))
def test_hinf_norm_dominates_dense_grid(seed):
    sys = rand_stable(np.random.default_rng(50 + seed), 8, 2, 2)
    w = np.logspace(-3, 3, 20001)
    dense = max(np.linalg.norm(np.asarray(sys(1j * wi)), 2) for wi in w[::10])
    value = hinf_norm(sys)
    assert dense <= value * (1 + 1e-12)
    assert value <= dense * 1.01  # the grid is fine enough to come within 1 %


# -- the VCM (seed paper Tables 2 and 3) -------------------------------------------------------
@pytest.fixture(scope="module")
def vcm():
    return vcm_full_model()


@pytest.fixture(scope="module")
def vcm4(vcm):
    return hankel_norm_approx(vcm, 4, feedthrough="none")


def test_vcm_hsv_table_2(vcm):
    table = np.array(paper_data()["hankel_singular_values"]["values"])
    h = hankel_singular_values(vcm)
    print("VCM HSVs:", np.array2string(h, precision=4), "Table 2:", table)
    np.testing.assert_allclose(h[:6], table[:6], rtol=0.05)
    # modes 7-12 are all below one, as the paper says (values differ by up to 20 %)
    assert np.all(h[6:] < 1.0) and np.all(h[:6] > 1.0)
    # invariant under the change to ms (method.md section 7)
    np.testing.assert_allclose(hankel_singular_values(scale_time(vcm, 1e-3)), h, rtol=1e-10)


def test_vcm_reduced_poles_table_3(vcm4):
    red = paper_data()["reduced"]
    want = np.array(red["poles_re"]) + 1j * np.array(red["poles_im"])
    got = np.linalg.eigvals(vcm4.A)
    got = np.sort_complex(got[got.imag > 0])
    want = want[np.argsort(want.imag)]
    got = got[np.argsort(got.imag)]
    np.testing.assert_allclose(got.real, want.real, rtol=0.01)
    np.testing.assert_allclose(got.imag, want.imag, rtol=0.01)


def test_vcm_reduced_zeros_regression(vcm, vcm4):
    """Table 3's zeros (-51010, -129 +- 9083j) do not reproduce; these are ours."""
    zeros = vcm4.zeros()
    print("VCM order-4 zeros:", np.sort_complex(zeros), "DC gain:", control.dcgain(vcm4))
    want = [-34786.47, -129.8678 + 1485.8226j, -129.8678 - 1485.8226j]
    for z in want:
        assert np.min(np.abs(zeros - z)) <= 1e-5 * abs(z)
    assert np.all(zeros.real < 0)  # minimum phase, unlike the full model
    assert control.dcgain(vcm) == pytest.approx(93.598, abs=1e-3)
    assert control.dcgain(vcm4) == pytest.approx(99.189, abs=1e-3)


def test_vcm_reduced_is_relative_degree_1(vcm4):
    assert vcm4.nstates == 4 and vcm4.D[0, 0] == 0.0
    a, b = canonical_coefficients(scale_time(vcm4, 1e-3))
    assert a.shape == (4,) and b.shape == (4,)  # m = 3, rho = 1
    assert b[0] > 0  # known sign of b_m (method.md section 1)
    assert np.max(np.abs(np.r_[a, b])) < 1e3  # O(1)..O(1e2) in ms, um, V


def test_vcm_hankel_error_and_bounds(vcm):
    h = hankel_singular_values(vcm)
    g4 = hankel_norm_approx(vcm, 4)
    assert hankel_norm(vcm - g4) == pytest.approx(h[4], rel=1e-6)
    err = hinf_norm(vcm - g4)
    assert h[4] <= err <= h[4] + 2 * h[5:].sum()
    bt = balanced_truncation(vcm, 4)
    assert h[4] <= hinf_norm(vcm - bt) <= 2 * h[4:].sum()
    print(f"VCM: sigma_5 = {h[4]:.6g}, ||G - G4||_inf = {err:.6g} (Glover D = {g4.D[0, 0]:.6g})")


# -- dispatcher and errors ---------------------------------------------------------------------
def test_reduce_dispatches():
    sys = distinct_hsv_system(3, 6)
    w = np.logspace(-2, 2, 7)
    for method, direct in (("hankel", hankel_norm_approx), ("balanced", balanced_truncation)):
        np.testing.assert_allclose(
            response(reduce(sys, 3, method=method), w), response(direct(sys, 3), w), rtol=1e-12
        )
    assert reduce(sys, 2, feedthrough="none").D[0, 0] == 0.0
    assert reduce(control.tf([1.0], [1.0, 3.0, 2.0]), 1).nstates == 1  # a TransferFunction


UNSTABLE = control.ss(np.diag([-1.0, 0.5]), [[1.0], [1.0]], [[1.0, 1.0]], 0)
UNSTABLE3 = control.ss(np.diag([-1.0, 0.5, 0.0]), [[1.0], [1.0], [1.0]], [[1.0, 1.0, 1.0]], 0)
MARGINAL = control.ss(control.tf([1.0], [1.0, 1.0, 0.0]))
STABLE3 = control.ss(control.tf([1.0], [1.0, 6.0, 11.0, 6.0]))


@pytest.mark.parametrize(
    ("call", "rule"),
    [
        (lambda: reduce(STABLE3, 3), "order must be in 1..n-1 = 2"),
        (lambda: reduce(STABLE3, 0), "order must be in 1..n-1"),
        (lambda: reduce(STABLE3, 1.5), "order must be an integer"),
        (lambda: reduce(STABLE3, True), "order must be an integer"),
        (lambda: reduce(STABLE3, 1, method="modal"), "unknown method"),
        (lambda: reduce(STABLE3, 1, method="balanced", feedthrough="none"), "no option"),
        (lambda: reduce(STABLE3, 1, tol=1e-3), "no option"),
        (lambda: hankel_norm_approx(STABLE3, 1, feedthrough="zero"), "feedthrough"),
        (lambda: reduce(UNSTABLE3, 1), "below the 2 poles on or right of the imaginary axis"),
        (lambda: hankel_norm_approx(UNSTABLE, 1), "asymptotically stable"),
        (lambda: balanced_truncation(MARGINAL, 1), "asymptotically stable"),
        (lambda: hankel_singular_values(UNSTABLE), "asymptotically stable"),
        (lambda: hinf_norm(MARGINAL), "asymptotically stable"),
        (lambda: reduce(control.c2d(STABLE3, 0.1), 1), "continuous-time"),
        (lambda: reduce("G", 1), "control.StateSpace"),
        (lambda: balanced_realization(control.ss([], [], [], [[1.0]])), "static gain"),
    ],
)
def test_errors(call, rule):
    with pytest.raises(ParameterError) as exc:
        call()
    assert rule in one_line(exc)


@pytest.mark.parametrize("integrators", [0, 1])
def test_without_fast_zeros_keeps_the_low_frequency_response(integrators: int) -> None:
    """Zeros at -100 and -80 +- 60j leave (limit 20), -1 and -2 +- 3j stay: the relative degree
    grows by three, and the response for |s| << 20 is the model's (the DC gain, or with an
    integrator the gain of 1/s) while beyond the dropped zeros the model is the plant over
    them."""
    zeros = [-1.0, -100.0, complex(-2, 3), complex(-2, -3), complex(-80, 60), complex(-80, -60)]
    poles = [-0.5, -3.0, -4.0, -5.0, -6.0, -7.0, -8.0] + [0.0] * integrators
    g = control.ss(control.zpk(zeros, poles, 2.5))
    fast, dropped = without_fast_zeros(g, 20.0)
    np.testing.assert_allclose(np.poly(dropped), np.poly([zeros[1], *zeros[4:]]), rtol=1e-8)
    got = np.sort_complex(np.asarray(control.zeros(fast)))
    np.testing.assert_allclose(got, np.sort_complex(np.array([zeros[0], *zeros[2:4]])), rtol=1e-8)
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(fast.A)),
                               np.sort_complex(np.linalg.eigvals(g.A)), atol=1e-8)  # fmt: skip
    # G' / G = prod (-z) / (s - z) = 1 + s sum 1/z + O(s^2): first order in |s| sum 1/|z|
    first = sum(1.0 / abs(z) for z in zeros[1:2] + zeros[4:])
    for s in (1e-4j, 1e-2j, 1.0j):
        ratio = complex(control.evalfr(fast, s)) / complex(control.evalfr(g, s))
        assert abs(ratio - 1) <= 1.05 * abs(s) * first
    s0 = 1e-6j  # the DC gain, or the integrator's gain
    low = [complex(control.evalfr(m, s0)) * s0**integrators for m in (g, fast)]
    assert abs(low[1] - low[0]) <= 1e-7 * abs(low[0])
    assert without_fast_zeros(g, 1e3)[1].size == 0  # nothing above the limit: unchanged
    for bad in (0.0, -1.0, math.inf, math.nan):
        with pytest.raises(ParameterError, match="positive frequency"):
            without_fast_zeros(g, bad)

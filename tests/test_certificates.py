"""method.md §4 certificates: Kharitonov against brute force, and the gain conditions."""

from __future__ import annotations

import itertools
import re

import numpy as np
import pytest
from closed_loop import params

from darcgen.certificates import certify, kharitonov, max_real_part, validate
from darcgen.exceptions import ParameterError
from darcgen.shape import Shape


def _brute_force_hurwitz(lower, upper, rng, samples=400) -> bool:
    """Every vertex and many random interior points of the box are Hurwitz."""
    for vertex in itertools.product(*zip(lower, upper)):
        if max_real_part(np.array(vertex)) >= 0:
            return False
    for _ in range(samples):
        if max_real_part(rng.uniform(lower, upper)) >= 0:
            return False
    return True


@pytest.mark.parametrize("seed", range(30))
def test_kharitonov_agrees_with_sampling(seed: int) -> None:
    rng = np.random.default_rng(seed)
    degree = int(rng.integers(1, 5))
    centre = np.poly(-rng.uniform(0.3, 2.0, degree))
    width = rng.uniform(0.0, 1.2) * np.abs(centre) * rng.uniform(0.2, 1.0, degree + 1)
    lower, upper = centre - width, centre + width
    lower[0] = max(lower[0], 0.05)
    if rng.random() < 0.5:  # a negative leading coefficient is the same family up to sign
        lower, upper = -upper, -lower
    verdict = max(max_real_part(p) for p in kharitonov(lower, upper)) < 0
    # Kharitonov is exact: stable means every member is; unstable means one of its four
    # polynomials, each a vertex of the box, is a witness that vertex enumeration finds.
    assert verdict == _brute_force_hurwitz(lower, upper, rng)


def test_kharitonov_detects_unstable_member() -> None:
    # s^2 + a s + 1 with a in [-0.1, 1]: a = -0.1 is unstable
    assert max(max_real_part(p) for p in kharitonov([1, -0.1, 1], [1, 1, 1])) >= 0
    assert max(max_real_part(p) for p in kharitonov([1, 0.5, 1], [1, 1, 2])) < 0


def _vcm_like_params(shape: Shape, **over) -> np.ndarray:
    nt, big_n = shape.ntheta, shape.nsteps
    theta = np.array([-0.68, -3.17, -1.26, -1.95, 2.5, 87.5, 28.1, 193.1])[:nt]
    values = {
        "k_obs": np.poly(-np.arange(1.0, shape.n + 1))[1:],
        "theta_min": theta - 0.1 * np.abs(theta), "theta_max": theta + 0.1 * np.abs(theta),
        "gamma": np.ones(nt), "w": np.ones(nt), "delta": 0.1,
        "f": np.ones(big_n), "g": np.full(big_n, 1e-16), "kappa": np.full(big_n, 1e3),
        "d": np.ones(big_n), "r": np.ones(big_n),
    }
    values.update(over)
    return params(shape, values)


def test_paper_gains_violate_lemma_1() -> None:
    shape = Shape(4, 1, 1)
    report = certify(shape, _vcm_like_params(shape))
    lemma = report["Lemma-1 condition"]
    assert not lemma.certified
    assert lemma.values["required"] == pytest.approx(5e-4)  # method.md §4
    assert not report["robust condition"].certified  # W = 1 is far below the box widths
    ok = certify(shape, _vcm_like_params(shape, g=np.full(2, 5e-4), w=np.full(8, 1e3)))
    assert ok["Lemma-1 condition"].certified and ok["robust condition"].certified


def test_robust_condition_prints_four_digits() -> None:
    """The widths' products with sqrt(n_theta) printed as 1.7599999999999998."""
    shape = Shape(4, 1, 1)
    detail = certify(shape, _vcm_like_params(shape))["robust condition"].detail
    assert detail.startswith("W_j too small for j = [1, 3, 4, 5, 6, 7]: need [1.793, 1.103, ")
    assert not re.search(r"\d\.\d{4,}", detail), detail


def test_minimum_phase_and_observer() -> None:
    shape = Shape(4, 1, 1)
    report = certify(shape, _vcm_like_params(shape))
    assert report["minimum phase over box"].certified
    assert report["A0 Hurwitz"].certified
    bad = certify(shape, _vcm_like_params(shape, k_obs=np.array([1.0, -2.0, 3.0, 4.0])))
    assert not bad["A0 Hurwitz"].certified
    # b_2 allowed to go negative makes some member non-minimum phase
    P = _vcm_like_params(shape)
    P[shape.param_slices["theta_min"].start + 5] = -50.0
    assert not certify(shape, P)["minimum phase over box"].certified
    assert "NOT certified" in str(certify(shape, P))


@pytest.mark.parametrize(
    "change, message",
    [
        ({"theta_min": np.full(8, 5.0), "theta_max": np.full(8, 1.0)}, "box is empty"),
        ({"r": np.array([1.0, 0.0])}, "r must be > 0"),
        ({"gamma": np.full(8, -1.0)}, "gamma must be >= 0"),
        ({"delta": np.nan}, "non-finite"),
    ],
)
def test_validate_rejects(change, message) -> None:
    shape = Shape(4, 1, 1)
    with pytest.raises(ParameterError, match=message):
        validate(shape, _vcm_like_params(shape, **change))


def test_validate_rejects_b_m_interval_through_zero() -> None:
    shape = Shape(4, 1, 1)
    P = _vcm_like_params(shape)
    P[shape.param_slices["theta_min"].start + shape.ib] = -1.0
    with pytest.raises(ParameterError, match="contains 0"):
        validate(shape, P)

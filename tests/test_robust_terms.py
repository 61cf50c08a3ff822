"""The law's collected forms equal method.md's terms (method.md §3): sigma_i, the damping gain of
z_i in alpha_i, is c_i + d_i D_i^2 + h_i^2 / (4 r_i) (D_1 := 1), and tau_j is sum_i phi_ij z_i,
with every robust gain nonzero (the z-system identity sets them to zero)."""

from __future__ import annotations

import numpy as np
import pytest
import sympy
from emit_support import design

from darcgen.shape import Shape

SHAPES = [Shape(1, 1, 0), Shape(2, 1, 1), Shape(3, 2, 1), Shape(4, 1, 3), Shape(3, 1, 1, p=1, l=0)]


def _point(shape: Shape, rng: np.random.Generator) -> tuple[np.ndarray, ...]:
    """x, y, yr, q and P with every gain nonzero (b_m's interval away from 0)."""
    P = rng.uniform(0.3, 2.0, shape.np)
    lo, hi = shape.param_slices["theta_min"], shape.param_slices["theta_max"]
    P[lo], P[hi] = -rng.uniform(1.0, 2.0, shape.ntheta), rng.uniform(1.0, 2.0, shape.ntheta)
    P[lo.start + shape.ib], P[hi.start + shape.ib] = 0.5, 3.0
    x = rng.normal(0.0, 0.5, shape.nx)
    x[shape.state_slices["theta_hat"]] = rng.uniform(-0.5, 0.5, shape.ntheta)
    x[shape.state_slices["theta_hat"].start + shape.ib] = 1.3
    yr, q = rng.normal(0.0, 1.0, shape.nsteps + 1), rng.normal(0.0, 1.0, shape.nq)
    return x, rng.normal(), yr, q, P


@pytest.mark.parametrize("shape", SHAPES, ids=lambda s: s.tag)
def test_sigma_and_tau_are_method_md_terms(shape: Shape) -> None:
    d = design(shape)
    P = dict(zip(shape.param_slices, (d.inputs.P[sl] for sl in shape.param_slices.values())))
    one = d.named

    def entry(name: str, j: int = 0) -> sympy.Expr:
        return one[name].entries[j]

    sigma, terms, tau, sums = [], [], [], []
    for i in range(1, shape.nsteps + 1):
        D_i = entry(f"D_{i}") if i >= 2 else 1
        sigma.append(entry(f"sigma_{i}"))
        terms.append(entry(f"c_{i}") + P["d"][i - 1] * D_i * D_i
                     + entry(f"h2_{i}") / (4 * P["r"][i - 1]))  # fmt: skip
    for j in range(shape.ntheta):
        tau.append(entry("tau", j))
        sums.append(sympy.Add(*(entry(f"phi_{i}", j) * entry(f"z_{i}")
                                for i in range(1, shape.nsteps + 1))))  # fmt: skip
    f = d.lambdify({"sigma": sigma, "terms": terms, "tau": tau, "sums": sums})
    rng = np.random.default_rng(shape.nx)
    for _ in range(5):
        out = f(*_point(shape, rng))
        for got, want in (("sigma", "terms"), ("tau", "sums")):
            a, b = np.array(out[got], float), np.array(out[want], float)
            assert np.all(np.abs(b) > 1e-6), (want, b)  # the terms are exercised
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=0)

"""method.md §5.3: the k = 0 law equals an independently written conventional K-filter ARC law.

The reference below is written from method.md with SymPy matrices and sympy.diff on plain trees
(no single-assignment program, no reverse sweep), for (2,1) and (3,2); darcgen's law is
evaluated through its emitted NumPy module.
"""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp
from emit_support import module
from scripts import load_script

from darcgen.shape import Shape


def conventional_arc_law(n: int, rho: int):
    """u = alpha_rho - v_{m,rho+1}, with every symbol returned for numeric substitution."""
    m = n - rho
    nt = n + m + 1
    ib = n
    eta = sp.Matrix(sp.symbols(f"e1:{n + 1}"))
    lam = sp.Matrix(sp.symbols(f"l1:{n + 1}"))
    th = sp.symbols(f"th0:{nt}")
    k = sp.symbols(f"k1:{n + 1}")
    gam, w = sp.symbols(f"gam0:{nt}"), sp.symbols(f"w0:{nt}")
    f, g, kap, d, r = (sp.symbols(f"{s}1:{rho + 1}") for s in ("f", "g", "kap", "d", "r"))
    y, delta, b_low, u = sp.symbols("y delta b_low u")
    yr = sp.symbols(f"yr0:{rho + 2}")
    A0 = sp.zeros(n, n)
    for i in range(n):
        A0[i, 0] = -k[i]
        if i + 1 < n:
            A0[i, i + 1] = 1
    e_n = sp.Matrix([0] * (n - 1) + [1])
    xi = -(A0**n) * eta
    Xi = [(A0 ** (n - i)) * eta for i in range(1, n + 1)]
    v = [(A0**j) * lam for j in range(m + 1)]
    row2 = 1 if n > 1 else None

    def second(vec):
        return vec[row2] if row2 is not None else 0

    omega = [second(Xi[0]) + y] + [second(Xi[i]) for i in range(1, n)]
    omega += [second(v[j]) + (u if rho == 1 and j == m else 0) for j in range(m, -1, -1)]
    omega_bar = list(omega)
    omega_bar[ib] = 0
    mu1 = second(xi) + sum(o * t for o, t in zip(omega_bar, th)) - yr[1]
    phi1 = list(omega_bar)
    phi1[ib] = -mu1 / th[ib]
    c1 = f[0] + g[0] * sum((gm * p) ** 2 for gm, p in zip(gam, phi1))
    h1 = 2 * (sum((wj * p) ** 2 for wj, p in zip(w, phi1)) + delta**2)
    z1 = y - yr[0]
    alpha = {1: -mu1 / th[ib] - (c1 + d[0] + h1 / (4 * r[0])) * z1 / b_low}
    v_m = list(v[m]) + [0]
    if rho == 2:
        a1 = alpha[1]
        D2 = sp.diff(a1, y)
        eta_dot = A0 * eta + e_n * y
        lam_dot = A0 * lam + e_n * u
        beta2 = D2 * (second(xi) + sum(o * t for o, t in zip(omega, th)))
        beta2 += sum(sp.diff(a1, eta[i]) * eta_dot[i] for i in range(n))
        beta2 += sum(sp.diff(a1, lam[i]) * lam_dot[i] for i in range(n))
        beta2 += sum(sp.diff(a1, yr[j]) * yr[j + 1] for j in range(2))
        phi2 = [-D2 * o for o in omega]
        phi2[ib] += z1
        grad = [sp.diff(a1, t) for t in th]
        c2 = f[1] + g[1] * sum((gm * p) ** 2 for gm, p in zip(gam, phi2))
        c2 += kap[1] * sum(gr**2 for gr in grad)
        h2 = 2 * (sum((wj * p) ** 2 for wj, p in zip(w, phi2)) + D2**2 * delta**2)
        z2 = v_m[1] - alpha[1]
        alpha[2] = (-th[ib] * z1 + k[1] * v_m[0] + beta2
                    - (c2 + d[1] * D2**2 + h2 / (4 * r[1])) * z2)
    law = alpha[rho] - v_m[rho]
    assert u not in law.free_symbols  # conventional ARC: u must not appear before step rho
    symbols = dict(eta=eta, lam=lam, th=th, k=k, gam=gam, w=w, f=f, g=g, kap=kap, d=d, r=r,
                   y=y, delta=delta, b_low=b_low, yr=yr)
    return law, symbols


@pytest.mark.parametrize("n,rho", [(2, 1), (3, 2)])
def test_k0_law_equals_conventional_arc(n: int, rho: int) -> None:
    shape = Shape(n, rho, 0)
    law, s = conventional_arc_law(n, rho)
    ev = module(shape)
    rng = np.random.default_rng(n)
    ps = shape.param_slices
    for _ in range(5):
        x = rng.normal(size=shape.nx)
        x[shape.ib + 2 * n] = rng.uniform(0.5, 2.0)  # b_hat_m away from zero
        y = rng.normal()
        yr = rng.normal(size=shape.nyr)
        P = rng.uniform(0.1, 1.0, shape.np)
        P[ps["theta_min"].start + shape.ib] = 0.3  # b_m interval [0.3, 3]: b_low = 0.3
        P[ps["theta_max"].start + shape.ib] = 3.0
        sub = {s["y"]: y, s["delta"]: P[ps["delta"]][0], s["b_low"]: 0.3}
        sl = shape.state_slices
        for key, sl_name in (("eta", "eta"), ("lam", "lambda"), ("th", "theta_hat")):
            sub.update(zip(s[key], x[sl[sl_name]]))
        for key, p_name in (("k", "k_obs"), ("gam", "gamma"), ("w", "w"), ("f", "f"),
                            ("g", "g"), ("kap", "kappa"), ("d", "d"), ("r", "r")):
            sub.update(zip(s[key], P[ps[p_name]]))
        sub.update(zip(s["yr"], yr))
        keys = list(sub)
        expected = float(sp.lambdify(keys, law)(*[sub[key] for key in keys]))
        got = float(ev.law(x, y, yr, np.zeros(0), P))
        assert abs(got - expected) <= 1e-9 * (1 + abs(expected))


def _naive():
    """bench/naive.py: the law derived on expanded SymPy trees (method.md §6's baseline)."""
    return load_script("bench/naive.py")


@pytest.mark.parametrize("dims", [(2, 1, 1), (3, 1, 1)],
                         ids=lambda d: "n{}r{}k{}".format(*d))  # fmt: skip
def test_law_equals_the_naive_tree_law(dims) -> None:
    """k >= 1: the program's u^(k) (reverse sweeps over shared bindings) against sympy.diff on
    plain trees, every step differentiated from scratch, at random points ((3,2,1), N = 3, takes
    the tree derivation 40 s: bench/bench_design.py compares the larger shapes)."""
    shape = Shape(*dims)
    law, symbols, _ = _naive().naive_law(shape)
    keys = [s for name in symbols for s in symbols[name]]
    f = sp.lambdify(keys, law, cse=True)
    mod = module(shape)
    rng = np.random.default_rng(sum(dims))
    sl, ps = shape.state_slices, shape.param_slices
    for _ in range(5):
        x = rng.uniform(-1, 1, shape.nx)
        x[sl["theta_hat"].start + shape.ib] = rng.uniform(0.8, 1.6)
        y, yr = rng.uniform(-1, 1), rng.uniform(-1, 1, shape.nyr)
        P = rng.uniform(0.2, 1.0, shape.np)
        P[ps["theta_min"].start + shape.ib], P[ps["theta_max"].start + shape.ib] = 0.5, 2.0
        values = {"y": [y], "yr": yr, "b_low": [0.5]}
        values.update({name: x[sl[name]] for name in ("eta", "lambda", "theta_hat", "u_chain")})
        values.update({name: P[ps[name]] for name in ps if name in symbols})
        expected = float(f(*[float(v) for name in symbols for v in values[name]]))
        got = float(mod.law(x, y, yr, np.zeros(0), P))
        assert abs(got - expected) <= 1e-10 * max(1.0, abs(expected)), (got, expected)

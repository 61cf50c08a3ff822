"""The baseline of method.md §6: the same law derived the naive way, on SymPy trees.

Each step's alpha_i is expanded and differentiated with sympy.diff; CSE runs once at the end.
This is what darcgen's single-assignment program replaces; the benchmark times both in the same
run and checks that they agree numerically at a random point (tests/test_conventional_arc.py
checks the same on small shapes).
"""

from __future__ import annotations

import time

import sympy as sp

from darcgen.shape import Shape


def naive_law(shape: Shape, *, adaptive_terms: bool = True, expand: bool = False
              ) -> tuple[sp.Expr, dict[str, list[sp.Symbol]], float]:
    """(u^(k) as one expanded SymPy tree, its symbols by group, seconds spent).

    Without ``adaptive_terms`` the g_i ||Gamma phi_i||^2 and kappa_i terms are left out, as in
    method.md §6's measurement. With ``expand`` each alpha_i is expanded before it is
    differentiated (method.md's first row); without, sympy.diff works on the trees.
    """
    expand = sp.expand if expand else (lambda e: e)
    start = time.perf_counter()
    n, m, rho, big_n, nt, ib = shape.n, shape.m, shape.rho, shape.nsteps, shape.ntheta, shape.ib
    eta = sp.symbols(f"eta_1:{n + 1}", real=True)
    lam = sp.symbols(f"lambda_1:{n + 1}", real=True)
    th = sp.symbols(f"theta_hat_0:{nt}", real=True)
    chain = sp.symbols(f"u_0:{shape.k}", real=True) if shape.k else ()
    yr = sp.symbols(f"yr_0:{shape.nyr}", real=True)
    y, delta = sp.symbols("y delta", real=True)
    k = sp.symbols(f"k_obs_1:{n + 1}", real=True)
    gam, w = sp.symbols(f"gamma_0:{nt}", real=True), sp.symbols(f"w_0:{nt}", real=True)
    f, g, kap, d, r = (sp.symbols(f"{s}_1:{big_n + 1}", real=True)
                       for s in ("f", "g", "kappa", "d", "r"))
    b_low = sp.Symbol("b_low", real=True)

    def a0(v):
        return [-k[i] * v[0] + (v[i + 1] if i + 1 < n else 0) for i in range(n)]

    eta_pow = [list(eta)]
    for _ in range(n):
        eta_pow.append(a0(eta_pow[-1]))
    v = [list(lam)]
    for _ in range(m):
        v.append(a0(v[-1]))
    xi2 = -eta_pow[n][1]
    v_m = v[m] + [0]
    u_now = chain[0] if shape.k else 0
    omega = [eta_pow[n - 1][1] + y] + [eta_pow[n - i][1] for i in range(2, n + 1)]
    omega += [v[j][1] for j in range(m, -1, -1)]
    omega[ib] += u_now if rho == 1 else 0
    omega_bar = list(omega)
    omega_bar[ib] = 0
    rate = {y: xi2 + sum(o * t for o, t in zip(omega, th))}
    e_n = [0] * (n - 1) + [1]
    rate.update({s: a + b * y for s, a, b in zip(eta, a0(list(eta)), e_n)})
    rate.update({s: a + b * u_now for s, a, b in zip(lam, a0(list(lam)), e_n)})
    rate.update({chain[j]: chain[j + 1] for j in range(shape.k - 1)})
    rate.update({yr[j]: yr[j + 1] for j in range(shape.nyr - 1)})

    z = {1: y - yr[0]}
    mu1 = xi2 + sum(o * t for o, t in zip(omega_bar, th)) - yr[1]
    phi = list(omega_bar)
    phi[ib] = -mu1 / th[ib]
    on = 1 if adaptive_terms else 0
    c = f[0] + on * g[0] * sum((gm * p) ** 2 for gm, p in zip(gam, phi))
    h2 = 2 * (sum((wj * p) ** 2 for wj, p in zip(w, phi)) + delta**2)
    alpha = {1: expand(-mu1 / th[ib] - (c + d[0] + h2 / (4 * r[0])) * z[1] / b_low)}
    for i in range(2, big_n + 1):
        prev = alpha[i - 1]
        nu = v_m[i - 1] + (chain[i - 1 - rho] if i - 1 >= rho else 0)
        z[i] = nu - prev
        D = sp.diff(prev, y)
        beta = sum(sp.diff(prev, s) * ds for s, ds in rate.items())
        grad = [sp.diff(prev, t) for t in th] if adaptive_terms else []
        phi = [-D * o for o in omega]
        if i == 2:
            phi[ib] += z[1]
        c = f[i - 1] + on * (g[i - 1] * sum((gm * p) ** 2 for gm, p in zip(gam, phi))
                             + kap[i - 1] * sum(gr**2 for gr in grad))
        h2 = 2 * (sum((wj * p) ** 2 for wj, p in zip(w, phi)) + D**2 * delta**2)
        back = -th[ib] * z[1] if i == 2 else -z[i - 1]
        alpha[i] = expand(back + k[i - 1] * v_m[0] + beta
                             - (c + d[i - 1] * D**2 + h2 / (4 * r[i - 1])) * z[i])
    law = alpha[big_n] - v_m[big_n]
    symbols = {"eta": list(eta), "lambda": list(lam), "theta_hat": list(th), "u_chain": list(chain),
               "yr": list(yr), "y": [y], "delta": [delta], "k_obs": list(k), "gamma": list(gam),
               "w": list(w), "f": list(f), "g": list(g), "kappa": list(kap), "d": list(d),
               "r": list(r), "b_low": [b_low]}
    return law, symbols, time.perf_counter() - start


def cse_op_count(expr: sp.Expr) -> tuple[int, float]:
    """Operations after SymPy's CSE, and the seconds CSE took."""
    start = time.perf_counter()
    replacements, reduced = sp.cse(expr)
    ops = sum(sp.count_ops(e) for _, e in replacements) + sp.count_ops(reduced[0])
    return int(ops), time.perf_counter() - start

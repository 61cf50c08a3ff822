"""Derivation benchmark (issue: symbolic core): time and op counts, against the naive baseline.

The derivation is a single-assignment SymPy program (darcgen.symbolic: chain rule by reverse
sweeps, cse once per emitted function). Figures of method.md §6 for a graph with sharing (CasADi
SX) are the op-count references.
"""

from __future__ import annotations

import multiprocessing
import time

import numpy as np
import sympy as sp
from naive import cse_op_count, naive_law

from darcgen.design import Design, derive
from darcgen.emit import render
from darcgen.shape import Shape

SHAPES = [(2, 1, 1), (4, 1, 1), (4, 1, 3), (6, 2, 4)]
#: Law operations of the hash-consed graph this program replaced (its own count), and the bound.
GRAPH_LAW_OPS = {(2, 1, 1): 177, (4, 1, 1): 366, (4, 1, 3): 2404, (6, 2, 4): 22_751}
GRAPH_RATIO_BOUND = 1.2
CASADI_LAW_OPS = {(4, 1, 1): 433, (4, 1, 2): 1529, (4, 1, 3): 6586, (6, 2, 4): 226_696}
TIME_TARGET_S = {(4, 1, 3): 5.0, (6, 2, 4): 60.0}
NAIVE_SHAPES = [(4, 1, 1), (4, 1, 2)]
BASELINE_CAP_S = 90.0


def _whole_process(shape: Shape) -> tuple[float, float, Design]:
    """(derivation seconds, derivation + emission seconds, design)."""
    start = time.perf_counter()
    design = derive(shape)
    derived = time.perf_counter() - start
    render(design, "bench", langs=("numpy", "c", "md"))
    return derived, time.perf_counter() - start, design


def _agree(shape: Shape, law: sp.Expr, symbols: dict, design) -> float:
    """Relative difference of the naive and the program's laws at a random, well-scaled point."""
    rng = np.random.default_rng(0)
    x = rng.uniform(-1, 1, shape.nx)
    sl, ps = shape.state_slices, shape.param_slices
    x[sl["theta_hat"].start + shape.ib] = 1.3
    yr, y = rng.uniform(-1, 1, shape.nyr), 0.4
    P = rng.uniform(0.2, 1.0, shape.np)
    P[ps["theta_min"].start + shape.ib], P[ps["theta_max"].start + shape.ib] = 0.5, 2.0
    values = {"y": [y], "yr": yr, "b_low": [0.5]}
    values.update({name: x[sl[name]] for name in ("eta", "lambda", "theta_hat", "u_chain")})
    values.update({name: P[ps[name]] for name in ps if name in symbols})
    keys = [s for name in symbols for s in symbols[name]]
    vals = [float(v) for name in symbols for v in values[name]]
    expected = float(sp.lambdify(keys, law)(*vals))
    got = float(design.lambdify(design.outputs["law"])(x, y, yr, np.zeros(0), P)["u_k"][0])
    return abs(got - expected) / max(1.0, abs(expected))


def run() -> None:
    print("== derivation: darcgen program (SymPy single assignment, reverse sweeps, cse) ==")
    print(f"{'(n,rho,k)':>10} {'derive s':>9} {'+emit s':>9} {'law ops':>9} {'rhs ops':>9} "
          f"{'graph law':>10} {'/graph':>7} {'CasADi law':>11} {'ratio':>6} {'target s':>9}")
    for dims in SHAPES:
        derived, whole, design = _whole_process(Shape(*dims))
        law, rhs = design.op_count("law"), design.op_count("rhs")
        ref = CASADI_LAW_OPS.get(dims)
        ratio = f"{law / ref:.2f}" if ref else "-"
        target = TIME_TARGET_S.get(dims)
        graph = GRAPH_LAW_OPS[dims]
        print(f"{str(dims):>10} {derived:9.3f} {whole:9.3f} {law:9d} {rhs:9d} {graph:10d} "
              f"{law / graph:7.2f} {ref or '-':>11} {ratio:>6} {target or '-':>9}")
    print()
    print("== baseline: the law on SymPy trees, CSE once (method.md §6), same formulas ==")
    print(f"{'(n,rho,k)':>10} {'variant':>8} {'naive s':>9} {'cse s':>8} {'naive ops':>10} "
          f"{'darcgen s':>9} {'ops':>10} {'speed-up':>9} {'agree':>9}")
    for dims in NAIVE_SHAPES:
        shape = Shape(*dims)
        start = time.perf_counter()
        design = derive(shape)
        prog_s = time.perf_counter() - start
        ops = design.op_count("law")
        for variant in ("diff", "expand"):
            head = f"{str(dims):>10} {variant:>8}"
            result = _capped(_baseline, (dims, variant == "expand"), BASELINE_CAP_S)
            if result is None:
                print(f"{head} {'> ' + str(BASELINE_CAP_S):>9} {'-':>8} {'-':>10} "
                      f"{prog_s:9.4f} {ops:10d} {'> ' + str(int(BASELINE_CAP_S / prog_s)):>8}x")
                continue
            naive_s, cse_s, naive_ops, diff = result
            print(f"{head} {naive_s:9.2f} {cse_s:8.2f} {naive_ops:10d} {prog_s:9.4f} "
                  f"{ops:10d} {(naive_s + cse_s) / prog_s:8.0f}x {diff:9.1e}")


def _baseline(dims: tuple[int, int, int], expand: bool) -> tuple[float, float, int, float]:
    shape = Shape(*dims)
    law, symbols, naive_s = naive_law(shape, expand=expand)
    naive_ops, cse_s = cse_op_count(law)
    return naive_s, cse_s, naive_ops, _agree(shape, law, symbols, derive(shape))


def _capped(fn, args: tuple, seconds: float):
    """fn(*args) in a child process, or None if it takes longer than ``seconds``."""
    with multiprocessing.get_context("spawn").Pool(1) as pool:
        try:
            return pool.apply_async(fn, args).get(timeout=seconds)
        except multiprocessing.TimeoutError:
            pool.terminate()
            return None


if __name__ == "__main__":
    run()

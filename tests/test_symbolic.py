"""Single-assignment SymPy programs on their own: the reverse sweep equals sympy.diff of the
expanded tree (also through sqrt, tanh, exp), substitution, pruning, cse, the op count, and
the C and NumPy printers on a program with math functions."""

from __future__ import annotations

import ctypes
import random
import shutil
import subprocess
import types

import numpy as np
import pytest
import sympy

from darcgen.emit.c99_backend import CPrinter
from darcgen.emit.numpy_backend import ModulePrinter
from darcgen.symbolic import Program, count_ops

FUNCTIONS = (sympy.sqrt, sympy.tanh, sympy.exp)


def _random_pair(rng: random.Random, depth: int, prog: Program, leaves, functions=()):
    """The same random expression as a program (every intermediate bound) and as one tree."""
    if depth == 0 or rng.random() < 0.2:
        if rng.random() < 0.2:
            c = sympy.Integer(rng.choice([-2, -1, 1, 2, 3]))
            return c, c
        leaf = rng.choice(leaves)
        return leaf, leaf
    a, a_tree = _random_pair(rng, depth - 1, prog, leaves, functions)
    b, b_tree = _random_pair(rng, depth - 1, prog, leaves, functions)
    op = rng.choice("+-*/n" + "f" * bool(functions))
    if op == "+":
        pair = a + b, a_tree + b_tree
    elif op == "-":
        pair = a - b, a_tree - b_tree
    elif op == "*":
        pair = a * b, a_tree * b_tree
    elif op == "/":  # keep denominators away from zero
        pair = a / (b * b + 1), a_tree / (b_tree * b_tree + 1)
    elif op == "n":
        pair = -a, -a_tree
    else:  # sqrt of something positive, tanh, exp of something bounded
        f = rng.choice(functions)
        arg, arg_tree = (a * a + 1, a_tree * a_tree + 1) if f is sympy.sqrt else (
            sympy.tanh(a), sympy.tanh(a_tree))
        pair = f(arg), f(arg_tree)
    return prog.bind(pair[0]), pair[1]


def _program(names: str) -> tuple[Program, list[sympy.Symbol]]:
    prog = Program()
    return prog, [prog.leaf(s) for s in names.split()]


def _value(prog: Program, expr: sympy.Expr, point: dict) -> float:
    line = prog.straight_line([expr])
    values = dict(point)
    for s, e in line.assignments:
        values[s] = float(e.xreplace(values))
    return float(line.outputs[0].xreplace(values))


@pytest.mark.parametrize("functions", [(), FUNCTIONS], ids=["arithmetic", "sqrt_tanh_exp"])
def test_gradient_equals_sympy_diff(functions) -> None:
    rng = random.Random(1)
    for _ in range(30):
        prog, leaves = _program("a b c d")
        expr, tree = _random_pair(rng, 5, prog, leaves, functions)
        grad = prog.gradient(expr, leaves)
        point = {s: rng.uniform(-1.5, 1.5) for s in leaves}
        for leaf, d in zip(leaves, grad, strict=True):
            expected = float(sympy.diff(tree, leaf).subs(point))
            got = _value(prog, d, point)
            assert abs(got - expected) <= 1e-9 * (1 + abs(expected))


def test_second_derivatives_through_adjoints() -> None:
    """Later sweeps differentiate through earlier adjoints: d/db (d f / d a)."""
    rng = random.Random(2)
    for _ in range(20):
        prog, leaves = _program("a b c")
        expr, tree = _random_pair(rng, 4, prog, leaves, FUNCTIONS)
        a, b, _ = leaves
        (dfa,) = prog.gradient(expr, [a])
        (dfab,) = prog.gradient(dfa, [b])
        point = {s: rng.uniform(-1.5, 1.5) for s in leaves}
        expected = float(sympy.diff(tree, a, b).subs(point))
        assert abs(_value(prog, dfab, point) - expected) <= 1e-9 * (1 + abs(expected))


def test_sweep_skips_what_does_not_depend_on_the_inputs() -> None:
    prog, (x, p) = _program("x p")
    heavy = prog.bind(p * p + sympy.exp(p))  # a parameter-only binding: never differentiated
    f = prog.bind(heavy * x)
    before = len(prog.assignments)
    (df,) = prog.gradient(f, [x])
    assert df == heavy and len(prog.assignments) == before  # d(heavy*x)/dx is heavy itself
    assert prog.gradient(heavy, [x]) == [0]


def test_bind_aliases_names_and_order() -> None:
    prog, (x, y) = _program("x y")
    assert prog.bind(x) is x and prog.bind(sympy.Integer(3)) == 3  # no binding for atoms
    t = prog.bind(x * y)
    assert not prog.is_named(t) and prog.bind(t) is t
    named = prog.bind(t, "z_1")  # naming an intermediate: an alias binding, folded on output
    assert prog.is_named(named) and named != t
    line = prog.straight_line([named + y])
    assert [s.name for s, _ in line.assignments] == ["z_1"]
    assert line.outputs == [named + y]
    with pytest.raises(ValueError, match="declared twice"):
        prog.bind(x + 1, "z_1")
    with pytest.raises(ValueError, match="not declared"):
        prog.bind(sympy.Symbol("stranger") + x)
    assert prog.sort({y, t, x}) == (x, y, t)


def test_substitute_rebuilds_only_the_dependent_bindings() -> None:
    prog, (x, y, w) = _program("x y w")
    shared = prog.bind(w * w + w)
    f = prog.bind((x * y + x) / (y * y + shared))
    before = dict(prog.assignments)
    (h,) = prog.substitute([f], {y: x + 2})
    new = {s: e for s, e in prog.assignments if s not in before}
    assert len(new) == 1 and shared not in new  # only f is rebuilt, the w-part is shared
    expected = (x * (x + 2) + x) / ((x + 2) ** 2 + w * w + w)
    assert sympy.simplify(prog.inline(h) - expected) == 0


def test_straight_line_prunes_and_cse_shares() -> None:
    prog, (x, y) = _program("x y")
    unused = prog.bind(sympy.exp(x) + y)
    a = prog.bind((x + y) ** 3 * sympy.sin(x + y))
    b = prog.bind((x + y) * sympy.sin(x + y) + a)
    line = prog.straight_line([b, a * 2])
    symbols = [s for s, _ in line.assignments]
    assert unused not in symbols and a in symbols and b in symbols
    temps = [(s, e) for s, e in line.assignments if s.name.startswith("s")]
    assert {e for _, e in temps} >= {x + y}  # x + y once, however often it is used
    assert symbols.index(temps[0][0]) < symbols.index(a)  # placed before its first use
    assert line.op_count == count_ops([e for _, e in line.assignments] + line.outputs)


def test_count_ops_counts_as_printed() -> None:
    x, y, z = sympy.symbols("x y z", real=True)
    cases = {x + y: 1, x - y: 1, -x - y: 2, x * y * z: 2, x / y: 1, -x / y: 2, 1 / x: 1,
             x**2: 1, x / y**2: 2, sympy.exp(x) + 1: 2, sympy.tanh(x * y): 2,
             sympy.Piecewise((x, x > 0), (y, True)): 2}  # fmt: skip
    for expr, ops in cases.items():
        assert count_ops([expr]) == ops, expr
        if not expr.has(sympy.Piecewise):
            assert sympy.count_ops(expr) == ops, expr


def _function_program():
    """A small program with sqrt, tanh and exp, its gradient, and their expanded trees."""
    prog, leaves = _program("x0 x1 x2")
    x0, x1, x2 = leaves
    r = prog.bind(sympy.sqrt(x0 * x0 + x1 * x1 + 1))
    s = prog.bind(sympy.tanh(r * x2) + sympy.exp(-x0 * r))
    f = prog.bind(s * s / r + x1**3)
    tree = prog.inline(f)
    grad = prog.gradient(f, leaves)
    return prog, leaves, [f, *grad], [tree, *(sympy.diff(tree, v) for v in leaves)]


def test_functions_end_to_end_numpy_and_c(tmp_path) -> None:
    """sqrt, tanh, exp: derived by the sweep, printed as NumPy and C, imported and compiled;
    the three agree with sympy.diff of the expanded tree."""
    prog, leaves, outs, trees = _function_program()
    line = prog.straight_line(outs)
    access = {v: f"x[{j}]" for j, v in enumerate(leaves)}
    npr, cpr = ModulePrinter(access), CPrinter(access, float_build=False)
    body = [f"    {s.name} = {npr.doprint(e)}" for s, e in line.assignments]
    ret = ", ".join(npr.doprint(e) for e in line.outputs)
    mod = types.ModuleType("fn")
    exec("import numpy\n\ndef f(x):\n" + "\n".join(body) + f"\n    return [{ret}]\n",
         mod.__dict__)  # fmt: skip
    c_body = "".join(f"    const double {s.name} = {cpr.doprint(e)};\n"
                     for s, e in line.assignments)  # fmt: skip
    c_out = "".join(f"    out[{j}] = {cpr.doprint(e)};\n" for j, e in enumerate(line.outputs))
    source = ("#include <math.h>\nvoid f(const double *x, double *out);\n"
              "void f(const double *x, double *out)\n{\n" + c_body + c_out + "}\n")  # fmt: skip
    cc = shutil.which("gcc") or shutil.which("cc")
    if cc is None:
        pytest.skip("no C compiler")
    (tmp_path / "f.c").write_text(source)
    lib = tmp_path / "libf.so"
    subprocess.run([cc, "-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Werror", "-O2",
                    "-shared", "-fPIC", "-o", str(lib), str(tmp_path / "f.c"), "-lm"],
                   check=True)  # fmt: skip
    c_f = ctypes.CDLL(str(lib)).f
    rng = np.random.default_rng(4)
    for _ in range(20):
        x = rng.uniform(-1.5, 1.5, 3)
        point = dict(zip(leaves, x, strict=True))
        want = np.array([float(t.subs(point)) for t in trees])
        got_np = np.array(mod.f(x), dtype=float)
        out = np.zeros(len(outs))
        c_f(x.ctypes.data_as(ctypes.c_void_p), out.ctypes.data_as(ctypes.c_void_p))
        scale = np.max(np.abs(want))
        assert np.max(np.abs(got_np - want)) <= 1e-12 * scale
        assert np.max(np.abs(out - want)) <= 1e-12 * scale
    assert "tanh(" in source and "exp(" in source and "sqrt(" in source

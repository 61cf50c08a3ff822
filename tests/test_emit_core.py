"""The emission core: straight-line programs, names, temporaries, op counts, the printers."""

from __future__ import annotations

import re
from collections import Counter

import pytest
import sympy
from emit_support import DISTURBED, IDS, SHAPES, design
from sympy.printing.codeprinter import PrintMethodNotImplementedError

from darcgen import __version__
from darcgen.design import derive
from darcgen.emit import EmitError, build_program, parse_langs, render
from darcgen.emit.c99_backend import CPrinter
from darcgen.emit.core import FUNCTIONS, check_name, cli_command, leaf_table, preamble
from darcgen.emit.numpy_backend import ModulePrinter
from darcgen.shape import Shape
from darcgen.symbolic import count_ops


def _symbol_uses(exprs) -> Counter:
    uses: Counter = Counter()
    for expr in exprs:
        for node in sympy.preorder_traversal(expr):
            if isinstance(node, sympy.Symbol):
                uses[node.name] += 1
    return uses


@pytest.mark.parametrize("shape", [*SHAPES, DISTURBED], ids=[*IDS, DISTURBED.tag])
@pytest.mark.parametrize("fn", FUNCTIONS)
def test_emitted_op_count_is_the_designs(shape, fn):
    program = build_program(design(shape), fn)
    exprs = [a.expr for a in program.assignments] + [
        e for group in program.outputs.values() for e in group
    ]
    assert program.op_count == design(shape).op_count(fn) == count_ops(exprs)
    assert program.op_count > 0 or (fn == "init_chain" and shape.k == 0)  # k = 0: a copy
    # without the Piecewise choices (SymPy counts logic differently), SymPy's own count
    smooth = [e for e in exprs if not e.has(sympy.Piecewise)]
    # but for a number over one power, 1/(4*r), which it counts as a product and a division
    # and which prints as one division, 0.25/r
    over = sum(1 for e in smooth for node in sympy.preorder_traversal(e)
               if node.is_Mul and len(node.args) == 2 and node.args[0].is_Number
               and node.args[1].is_Pow and node.args[1].exp == -1)  # fmt: skip
    sympy_count = sum(sympy.count_ops(e) for e in smooth) - over
    assert abs(sympy_count - count_ops(smooth)) <= 0.01 * program.op_count


def test_named_quantities_become_assignments_in_method_md_names():
    shape = Shape(4, 1, 3)
    program = build_program(design(shape), "rhs")
    named = [a.symbol.name for a in program.assignments if a.kind == "named"]
    assert len(named) == len(set(named))
    for i in range(1, shape.nsteps + 1):
        assert {f"z_{i}", f"alpha_{i}", f"sigma_{i}"} <= set(named)
        if i >= 2:
            assert {f"D_{i}", f"beta_{i}"} <= set(named)
    assert "mu_1" in named and "xi_2" in named
    assert any(re.fullmatch(r"phi_2_\d+", n) for n in named)  # vector entries: <name>_<j>
    # z is output by name
    assert [str(e) for e in program.outputs["z"]] == [f"z_{i}" for i in range(1, 5)]


@pytest.mark.parametrize("fn", FUNCTIONS)
def test_temporaries_are_unique_deterministic_and_cse_ones_shared(fn):
    program = build_program(design(Shape(4, 1, 1)), fn)
    temps = [a.symbol.name for a in program.assignments if a.kind == "temp"]
    assert all(re.fullmatch(r"[ts]\d+", t) for t in temps) and len(set(temps)) == len(temps)
    exprs = [a.expr for a in program.assignments] + [
        e for group in program.outputs.values() for e in group
    ]
    uses = _symbol_uses(exprs)
    shared = [t for t in temps if t.startswith("s")]
    assert shared and all(uses[t] >= 2 for t in shared), {t: uses[t] for t in shared}
    assert all(uses[t] >= 1 for t in temps)  # pruned: nothing unused
    again = build_program(derive(Shape(4, 1, 1)), fn)  # a fresh derivation: the same program
    assert again.assignments == program.assignments and again.outputs == program.outputs


def test_projection_and_selection_print_symbols_only():
    """A projection repeats its rate and theta_hat in the Piecewise: they must be symbols."""
    program = build_program(design(Shape(3, 2, 1)), "rhs")
    exprs = [a.expr for a in program.assignments] + program.outputs["xdot"]
    pieces = [p for e in exprs for p in sympy.preorder_traversal(e)
              if isinstance(p, sympy.Piecewise)]  # fmt: skip
    assert len(pieces) == Shape(3, 2, 1).ntheta + 1  # one projection per theta_hat, one b_low
    for piece in pieces:
        for rel in piece.atoms(sympy.core.relational.Relational):
            assert all(isinstance(s, sympy.Symbol | sympy.Number) for s in rel.args), rel


def test_leaves_are_the_contract_inputs():
    shape = Shape(3, 1, 1, p=1, l=1)
    table = leaf_table(design(shape))
    groups = Counter(leaf.group for leaf in table.values())
    assert groups == {"x": shape.nx, "y": 1, "yr": shape.nyr, "q": shape.nq, "P": shape.np}
    by_name = {leaf.name: leaf for leaf in table.values()}
    assert (by_name["k_obs_1"].field, by_name["k_obs_1"].offset) == ("k_obs", 0)
    assert by_name["theta_max_2"].index == shape.param_slices["theta_max"].start + 2
    assert by_name["d_lambda_0"].field == "d_lambda"
    assert by_name["u_0"].index == shape.state_slices["u_chain"].start


@pytest.mark.parametrize("float_build", [False, True], ids=["double", "float"])
def test_c_printer_literals_powers_and_choices(float_build):
    a, b = sympy.symbols("a b", real=True)
    printer = CPrinter({a: "x[0]"}, float_build=float_build)
    f = "F" if float_build else ""
    assert printer.doprint(a**2 * b) in ("b*(x[0]*x[0])", "(x[0]*x[0])*b")
    assert printer.doprint(b / a**3) == "b/(x[0]*x[0]*x[0])"
    assert printer.doprint(1 / a) == f"(1.0{f}/x[0])"
    assert printer.doprint(sympy.Rational(1, 4)) == f"0.25{f}"
    assert printer.doprint(sympy.sqrt(a)) == ("sqrtf(x[0])" if float_build else "sqrt(x[0])")
    # every integer power is a product (N = 5 steps take 1/b_hat_m^5): no libm for firmware
    assert printer.doprint(a**7) == "(" + "*".join(["x[0]"] * 7) + ")"
    assert printer.doprint(a**-5) == f"(1.0{f}/(" + "*".join(["x[0]"] * 5) + "))"
    assert printer.doprint(a**sympy.Rational(3, 2)) == ("powf(x[0], 1.5F)" if float_build
                                                        else "pow(x[0], 1.5)")
    choice = sympy.Piecewise((a, a > 0), (b, True))
    assert printer.doprint(choice) == "(x[0] > 0 ? x[0] : b)"


def test_numpy_printer_where_and_elementwise_logic():
    a, b = sympy.symbols("a b", real=True)
    printer = ModulePrinter({a: "x[0]"})
    text = printer.doprint(sympy.Piecewise((0, sympy.And(a > 0, b < 0) | (a < -1)), (b, True)))
    assert text.startswith("numpy.where((") and " & " in text and " | " in text
    assert printer.doprint(a**2 / b) == "(x[0]*x[0])/b"


@pytest.mark.parametrize("printer", [ModulePrinter({}), CPrinter({}, float_build=False)])
def test_unprintable_is_refused_by_the_strict_printers(printer):
    with pytest.raises(PrintMethodNotImplementedError):
        printer.doprint(sympy.Function("unknown_f")(sympy.Symbol("b")))


def test_unknown_function_and_bad_names_and_languages():
    with pytest.raises(EmitError, match="unknown function 'step'"):
        build_program(design(Shape(2, 1, 1)), "step")
    for bad in ("1abc", "a-b", "", "a b", "é"):
        with pytest.raises(EmitError, match="must be a C identifier"):
            check_name(bad)
    assert check_name("vcm_k1") == "vcm_k1"
    assert parse_langs("c,numpy,c") == ["c", "numpy"]
    with pytest.raises(EmitError, match="unknown language 'rust'"):
        parse_langs("numpy,rust")
    with pytest.raises(EmitError, match="no language"):
        parse_langs("")
    with pytest.raises(EmitError, match="must be a C identifier"):
        render(design(Shape(2, 1, 1)), "not valid")


def test_preamble_names_version_and_command_without_timestamps():
    shape = Shape(3, 1, 1, p=1, l=1)
    command = cli_command(shape, "x", ["c"], float_build=True, out="gen/x")
    assert command == ("darcgen --order 3 --rel-degree 1 --dynamic-order 1 --disturbance-basis 1 "
                       "--disturbance-degree 1 --float --lang c --name x --out gen/x")  # fmt: skip
    text = "\n".join(preamble(design(shape), "x", command))
    assert __version__ in text and command in text and "do not edit" in text
    assert not re.search(r"\d{4}-\d{2}-\d{2}|\d{2}:\d{2}:\d{2}", text)


def test_sharing_survives_every_step():
    """Without sharing between the steps' derivatives the law of (4,1,3) has 10^5+ operations
    (bench/naive.py); the program keeps it within 1.2x of the hash-consed graph it replaced
    (2,404 operations)."""
    assert design(Shape(4, 1, 3)).op_count("law") <= 1.2 * 2404

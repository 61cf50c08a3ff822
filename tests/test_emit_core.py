"""The emission core: straight-line programs, names, temporaries, op counts, the encoding."""

from __future__ import annotations

import re
from collections import Counter

import pytest
import sympy
from emit_support import DISTURBED, IDS, SHAPES, design

from darcgen import __version__
from darcgen.emit import EmitError, build_program, parse_langs, render
from darcgen.emit.c99_backend import CPrinter
from darcgen.emit.core import (
    FUNCTIONS,
    MAX_DEPTH,
    check_name,
    classify,
    cli_command,
    count_ops,
    leaf_table,
    preamble,
)
from darcgen.emit.numpy_backend import ModulePrinter
from darcgen.shape import Shape


def _symbol_uses(exprs) -> Counter:
    uses: Counter = Counter()
    for expr in exprs:
        for node in sympy.preorder_traversal(expr):
            if isinstance(node, sympy.Symbol):
                uses[node.name] += 1
    return uses


@pytest.mark.parametrize("shape", [*SHAPES, DISTURBED], ids=[*IDS, DISTURBED.tag])
@pytest.mark.parametrize("fn", FUNCTIONS)
def test_emitted_op_count_matches_the_shared_graph(shape, fn):
    program = build_program(design(shape), fn)
    assert program.op_count <= program.design_op_count == design(shape).op_count(fn)
    # every operation is printed exactly once: inlining never duplicates work
    assert program.op_count == program.design_op_count


def test_named_quantities_become_assignments_in_method_md_names():
    shape = Shape(4, 1, 3)
    program = build_program(design(shape), "rhs")
    named = [a.symbol.name for a in program.assignments if a.kind == "named"]
    assert len(named) == len(set(named))
    for i in range(1, shape.nsteps + 1):
        assert {f"z_{i}", f"alpha_{i}", f"c_{i}", f"h2_{i}"} <= set(named)
        if i >= 2:
            assert {f"D_{i}", f"beta_{i}"} <= set(named)
    assert "mu_1" in named and "xi_2" in named
    assert any(re.fullmatch(r"phi_2_\d+", n) for n in named)  # vector entries: <name>_<j>
    # z is output by name
    assert [str(e) for e in program.outputs["z"]] == [f"z_{i}" for i in range(1, 5)]


@pytest.mark.parametrize("fn", FUNCTIONS)
def test_temporaries_are_numbered_in_order_and_used_more_than_once(fn):
    program = build_program(design(Shape(4, 1, 1)), fn)
    temps = [a.symbol.name for a in program.assignments if a.kind == "temp"]
    assert temps == [f"t{j}" for j in range(len(temps))]
    exprs = [a.expr for a in program.assignments] + [
        e for group in program.outputs.values() for e in group
    ]
    uses = _symbol_uses(exprs)
    assert all(uses[t] >= 2 for t in temps), {t: uses[t] for t in temps if uses[t] < 2}
    assert build_program(design(Shape(4, 1, 1)), fn) == program  # deterministic


def test_projection_and_selection_print_symbols_only():
    """A PROJ repeats its rate and theta_hat in the Piecewise: they must not be expressions."""
    program = build_program(design(Shape(3, 2, 1)), "rhs")
    exprs = [a.expr for a in program.assignments] + program.outputs["xdot"]
    pieces = [p for e in exprs for p in sympy.preorder_traversal(e)
              if isinstance(p, sympy.Piecewise)]  # fmt: skip
    assert len(pieces) == Shape(3, 2, 1).ntheta + 1  # one PROJ per theta_hat, one SELECT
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


def test_classify_reads_the_to_sympy_encoding():
    a, b = sympy.symbols("a b")
    minus_one = sympy.Integer(-1)
    recip = sympy.Pow(b, -1, evaluate=False)
    neg_b = sympy.Mul(minus_one, b, evaluate=False)
    cases = {
        "add": sympy.Add(a, b, evaluate=False),
        "sub": sympy.Add(a, neg_b, evaluate=False),
        "mul": sympy.Mul(a, b, evaluate=False),
        "div": sympy.Mul(a, recip, evaluate=False),
        "neg": neg_b,
    }
    for kind, expr in cases.items():
        assert classify(expr)[0] == kind
    # -1 / b is a DIV, and a + (-1 / b) an ADD of it: a bare Pow is never a node
    div_minus_one = sympy.Mul(minus_one, recip, evaluate=False)
    assert classify(div_minus_one) == ("div", (minus_one, b))
    assert classify(sympy.Add(a, div_minus_one, evaluate=False)) == ("add", (a, div_minus_one))
    for foreign in (sympy.sin(a), sympy.Add(a, b, 1)):
        with pytest.raises(EmitError, match="not an expression of Graph.to_sympy"):
            classify(foreign)
    assert count_ops([sympy.Add(a, neg_b, evaluate=False), div_minus_one]) == 2


@pytest.mark.parametrize("printer", [ModulePrinter({}), CPrinter({}, float_build=False)])
def test_bare_power_is_refused_by_the_printers(printer):
    with pytest.raises(EmitError, match="bare power"):
        printer.doprint(sympy.Pow(sympy.Symbol("b"), -1, evaluate=False))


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


def test_deep_sums_are_split_into_temporaries():
    """(6,2,4) nests single-use sums 158 deep; the printers see at most MAX_DEPTH."""
    program = build_program(design(Shape(6, 2, 4)), "law")

    def depth(expr) -> int:
        kind, operands = classify(expr)
        return 1 + max(map(depth, operands)) if operands else 0

    assert max(depth(a.expr) for a in program.assignments) <= MAX_DEPTH
    assert program.op_count == program.design_op_count

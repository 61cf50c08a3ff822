"""The DAG bookkeeping on its own: chain-rule derivatives equal sympy.diff of the expanded tree."""

from __future__ import annotations

import random

import sympy

from darcgen.graph import Graph, Node


def _random_pair(rng: random.Random, depth: int, g: Graph, leaves: list[tuple[Node, sympy.Symbol]]):
    """The same random expression as a graph node and as a SymPy tree."""
    if depth == 0 or rng.random() < 0.2:
        if rng.random() < 0.25:
            c = rng.choice([-2, -1, 1, 2, 3])
            return Node(g, g.const(c)), sympy.Integer(c)
        return rng.choice(leaves)
    a_node, a_expr = _random_pair(rng, depth - 1, g, leaves)
    b_node, b_expr = _random_pair(rng, depth - 1, g, leaves)
    op = rng.choice("+-*/n")
    if op == "+":
        return a_node + b_node, a_expr + b_expr
    if op == "-":
        return a_node - b_node, a_expr - b_expr
    if op == "*":
        return a_node * b_node, a_expr * b_expr
    if op == "/":  # keep denominators away from zero
        return a_node / (b_node * b_node + 1), a_expr / (b_expr * b_expr + 1)
    return -a_node, -a_expr


def _leaves(g: Graph, names: str):
    return [(Node(g, g.symbol(s)), sympy.Symbol(s, real=True)) for s in names.split()]


def test_gradient_equals_sympy_diff() -> None:
    rng = random.Random(1)
    for _ in range(40):
        g = Graph()
        leaves = _leaves(g, "a b c d")
        node, expr = _random_pair(rng, 5, g, leaves)
        grad = g.gradient(node.i, [leaf.i for leaf, _ in leaves])
        point = {sym: rng.uniform(-1.5, 1.5) for _, sym in leaves}
        syms = {leaf.i: sym for leaf, sym in leaves}
        for (_, sym), dnode in zip(leaves, grad, strict=True):
            expected = float(sympy.diff(expr, sym).subs(point))
            got = float(g.to_sympy(dnode, syms).subs(point))
            assert abs(got - expected) <= 1e-9 * (1 + abs(expected))


def test_second_derivatives_through_adjoints() -> None:
    """Later steps differentiate through earlier adjoints: d/db (d f / d a)."""
    rng = random.Random(2)
    for _ in range(20):
        g = Graph()
        leaves = _leaves(g, "a b c")
        node, expr = _random_pair(rng, 4, g, leaves)
        (a, sa), (b, sb), _ = leaves
        (dfa,) = g.gradient(node.i, [a.i])
        (dfab,) = g.gradient(dfa, [b.i])
        point = {sym: rng.uniform(-1.5, 1.5) for _, sym in leaves}
        expected = float(sympy.diff(expr, sa, sb).subs(point))
        got = float(g.to_sympy(dfab, {leaf.i: s for leaf, s in leaves}).subs(point))
        assert abs(got - expected) <= 1e-9 * (1 + abs(expected))


def test_hash_consing_shares_and_counts() -> None:
    g = Graph()
    (x, _), (y, _) = _leaves(g, "x y")
    e1 = x * y + y * x  # commutative: one product, shared
    assert g.count_ops([e1.i]) == 2
    assert (x * y).i == (y * x).i
    assert (x - x).is_zero and (x * 0).is_zero
    minus_x = -x
    assert (-minus_x).i == x.i and (x * 1).i == x.i


def test_substitute_rebuilds_with_sharing() -> None:
    g = Graph()
    (x, sx), (y, sy) = _leaves(g, "x y")
    f = (x * y + x) / (y * y + 1)
    (h,) = g.substitute([f.i], {y.i: (x + 2).i})
    got = g.to_sympy(h, {x.i: sx})
    expected = ((sx * (sx + 2) + sx) / ((sx + 2) ** 2 + 1))
    assert sympy.simplify(got - expected) == 0

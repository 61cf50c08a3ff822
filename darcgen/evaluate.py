"""A numeric evaluator of a design's graph, independent of the emitters (for tests and checks).

It compiles the shared program of a contract function into Python source with plain operators
(so it broadcasts over NumPy arrays) and ``exec``s it. The emitted NumPy module is a separate
path on purpose: tests compare the two.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from .design import Design
from .graph import ADD, CONST, DIV, MUL, NEG, PROJ, SELECT, SUB, SYM, Graph, Node

_BINARY = {ADD: "+", SUB: "-", MUL: "*", DIV: "/"}


def _source(g: Graph, leaves: dict[int, str], outputs: dict[str, list[int]]) -> str:
    lines = ["def f(x, y, yr, q, P):"]
    names: dict[int, str] = dict(leaves)
    flat = [a for group in outputs.values() for a in group]
    for a in g.reachable(flat):
        if a in names:
            continue
        o = g.op[a]
        if o == CONST:
            names[a] = repr(float(g.value[a]))
            continue
        if o == SYM:
            raise KeyError(f"symbol {g.value[a]!r} is not an input of this function")
        args = [names[b] for b in g.args[a]]
        if o in _BINARY:
            expr = f"{args[0]} {_BINARY[o]} {args[1]}"
        elif o == NEG:
            expr = f"-{args[0]}"
        elif o == PROJ:
            th, lo, hi, rate = args
            out = f"(({th} >= {hi}) & ({rate} > 0)) | (({th} <= {lo}) & ({rate} < 0))"
            expr = f"_where({out}, 0.0, {rate})"
        elif o == SELECT:
            expr = f"_where({args[0]} > 0, {args[0]}, {args[1]})"
        else:  # pragma: no cover - the graph has no other ops
            raise ValueError(f"unknown op {o}")
        names[a] = f"t{a}"
        lines.append(f"    t{a} = {expr}")
    body = ", ".join(
        f"{key!r}: [{', '.join(names[a] for a in group)}]" for key, group in outputs.items()
    )
    lines.append(f"    return {{{body}}}")
    return "\n".join(lines)


def compile_function(design: Design, function: str) -> Callable[..., dict[str, list[Any]]]:
    """A Python callable ``f(x, y, yr, q, P) -> {output name: list of values}``."""
    return compile_nodes(design, design.outputs[function])


def compile_nodes(design: Design, outputs: dict[str, list[Node]]
                  ) -> Callable[..., dict[str, list[Any]]]:
    """Like :func:`compile_function` for any named groups of nodes (e.g. a step's phi_i)."""
    leaves: dict[int, str] = {}
    for group, nodes in design.inputs.groups().items():
        for j, node in enumerate(nodes):
            leaves[node.i] = "y" if group == "y" else f"{group}[{j}]"
    outputs = {key: [n.i for n in group] for key, group in outputs.items()}
    namespace: dict[str, Any] = {"_where": np.where}
    exec(_source(design.graph, leaves, outputs), namespace)  # noqa: S102 - our own program
    return namespace["f"]


class Evaluator:
    """The three contract functions of a design as NumPy-returning callables."""

    def __init__(self, design: Design) -> None:
        self.design = design
        self._rhs = compile_function(design, "rhs")
        self._law = compile_function(design, "law")
        self._init = compile_function(design, "init_chain")

    def rhs(self, x, y, yr, q, P) -> tuple[np.ndarray, Any, np.ndarray]:
        out = self._rhs(x, y, yr, q, P)
        return _stack(out["xdot"]), out["u"][0], _stack(out["z"])

    def law(self, x, y, yr, q, P) -> Any:
        return self._law(x, y, yr, q, P)["u_k"][0]

    def init_chain(self, x, y, yr, q, P) -> np.ndarray:
        return _stack(self._init(x, y, yr, q, P)["x_out"])


def _stack(values: list[Any]) -> np.ndarray:
    if not values:
        return np.zeros(0)
    return np.stack(np.broadcast_arrays(*[np.asarray(v, dtype=float) for v in values]))

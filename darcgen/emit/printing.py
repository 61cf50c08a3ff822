"""What the code printers of all backends share: graph-order arithmetic and printed programs.

SymPy's printers reorder the arguments of Add and Mul and flatten nested ones, which changes the
floating-point evaluation order; the generated C and NumPy would then round differently from
each other and from the graph. :class:`GraphOrderMixin` prints each operation of
:func:`darcgen.emit.core.classify` as exactly one binary (or unary) operator with the operands
in graph order, parenthesised so that C and Python parse them back the same way.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from fractions import Fraction

import sympy

from .core import ADD, DIV, MUL, NEG, NUMBER, SUB, EmitError, Leaf, Program, classify

_PRECEDENCE = {ADD: 1, SUB: 1, MUL: 2, DIV: 2, NEG: 3}
_OPERATOR = {ADD: " + ", SUB: " - ", MUL: "*", DIV: "/"}
_ATOM = 4


class GraphOrderMixin:
    """Mixin for a SymPy code printer: arithmetic in graph order, leaves as array accesses.

    The printer class provides :meth:`literal` (how an exact constant is written) and receives
    the leaf spellings as ``leaf_access`` (symbol -> text, e.g. ``x[3]`` or ``P->k_obs[0]``).
    """

    def __init__(self, leaf_access: dict[sympy.Symbol, str]) -> None:
        super().__init__({"strict": True})
        self.leaf_access = leaf_access

    def literal(self, value: Fraction) -> str:  # pragma: no cover - every printer overrides it
        raise NotImplementedError

    def _print_Symbol(self, expr: sympy.Symbol) -> str:
        return self.leaf_access.get(expr, expr.name)

    def _print_Rational(self, expr: sympy.Rational) -> str:
        return self.literal(Fraction(int(expr.p), int(expr.q)))

    _print_Integer = _print_Zero = _print_One = _print_NegativeOne = _print_Half = _print_Rational

    def _print_Add(self, expr: sympy.Expr) -> str:
        kind, operands = classify(expr)
        if kind == NEG:
            return "-" + self._operand(operands[0], _PRECEDENCE[NEG], right=True)
        left, right = operands
        prec = _PRECEDENCE[kind]
        return (self._operand(left, prec, right=False) + _OPERATOR[kind]
                + self._operand(right, prec, right=True))  # fmt: skip

    _print_Mul = _print_Add

    def _print_Pow(self, expr: sympy.Expr) -> str:
        raise EmitError(f"cannot emit the bare power {expr!r}: the graph has no such node")

    def _operand(self, expr: sympy.Basic, prec: int, right: bool) -> str:
        """An operand, parenthesised when C or Python would otherwise regroup it. A right
        operand of equal precedence keeps its parentheses: a - (b - c), a*(b*c)."""
        text = self._print(expr)
        kind, _ = classify(expr)
        if kind == NUMBER:  # a negative literal is a unary minus: "a - (-2.0)", "-2.0*a"
            return f"({text})" if expr < 0 and right else text
        inner = _PRECEDENCE.get(kind, _ATOM)
        return f"({text})" if inner < prec or (right and inner == prec) else text


@dataclass(frozen=True)
class PrintedProgram:
    """A :class:`~darcgen.emit.core.Program` as text: what the templates loop over."""

    assignments: list[tuple[str, str]]  # (name, code)
    outputs: dict[str, list[str]]
    groups_used: set[str]
    op_count: int


def print_program(program: Program, printer: GraphOrderMixin) -> PrintedProgram:
    """Print every assignment and output of ``program`` with ``printer``."""
    return PrintedProgram(
        assignments=[(a.symbol.name, printer.doprint(a.expr)) for a in program.assignments],
        outputs={key: [printer.doprint(e) for e in exprs]
                 for key, exprs in program.outputs.items()},  # fmt: skip
        groups_used=program.groups_used,
        op_count=program.op_count,
    )


def leaf_access(
    programs: dict[str, Program], spell: Callable[[Leaf], str]
) -> dict[sympy.Symbol, str]:
    """Symbol -> text (``spell(leaf)``, e.g. ``x[3]`` or ``P->k_obs[0]``) for every leaf that
    one of ``programs`` reads."""
    return {
        symbol: spell(leaf)
        for program in programs.values()
        for symbol, leaf in program.leaves.items()
    }


def choice_parts(expr: sympy.Piecewise) -> tuple[sympy.Basic, sympy.Basic, sympy.Basic]:
    """(condition, value if true, value otherwise) of a two-piece Piecewise (PROJ, SELECT)."""
    if len(expr.args) != 2 or expr.args[1].cond is not sympy.true:
        raise EmitError(f"cannot emit {expr!r}: expected a two-piece Piecewise")
    (value, cond), (other, _) = expr.args
    return cond, value, other

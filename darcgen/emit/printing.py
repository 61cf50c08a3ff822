"""What the code printers of all backends share: leaves as array accesses, literals of the
build's type, integer powers as products, and printed programs.

The printers are SymPy's own (``C99CodePrinter``, ``NumPyPrinter``, strict); this mixin
overrides only what every target needs the same way.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from fractions import Fraction
from typing import TYPE_CHECKING

import sympy
from sympy.printing.precedence import PRECEDENCE

from .core import Leaf, Program


def is_product_power(expr: sympy.Pow) -> bool:
    """Whether ``expr`` is printed as a product (x*x*x, 1.0/(x*x*x*x*x)): every integer power
    is, so that the law stays pure arithmetic for firmware without a math library (N = 5
    steps take 1/b_hat_m^5, which pow() would have called libm for)."""
    return bool(expr.exp.is_Integer) and int(expr.exp) != 0


if TYPE_CHECKING:  # the mixin is always combined with a SymPy code printer
    from sympy.printing.codeprinter import CodePrinter as _PrinterBase
else:
    _PrinterBase = object


class ProgramPrinterMixin(_PrinterBase):
    """Mixin for a SymPy code printer: leaves as array accesses, exact constants via
    :meth:`literal`, integer powers as products.

    The printer class provides :meth:`literal` (how an exact constant is written) and receives
    the leaf spellings as ``leaf_access`` (symbol -> text, e.g. ``x[3]`` or ``P->k_obs[0]``).
    """

    def __init__(self, leaf_access: dict[sympy.Symbol, str],
                 settings: dict[str, object] | None = None) -> None:
        # order "none": the arguments in SymPy's canonical order (hash-independent); sorting
        # them again for display costs more than the rest of printing
        super().__init__({"strict": True, "order": "none", **(settings or {})})
        self.leaf_access = leaf_access

    def literal(self, value: Fraction) -> str:  # pragma: no cover - every printer overrides it
        raise NotImplementedError

    def _print_Symbol(self, expr: sympy.Symbol) -> str:
        return self.leaf_access.get(expr, expr.name)

    def _print_Rational(self, expr: sympy.Rational) -> str:
        return self.literal(Fraction(int(expr.p), int(expr.q)))

    def parenthesize(self, item: sympy.Basic, level: int, strict: bool = False) -> str:
        """A positive literal (0.25) needs no parentheses, whatever SymPy's precedence of a
        fraction says."""
        if isinstance(item, sympy.Rational) and item > 0:
            return self._print(item)
        return super().parenthesize(item, level, strict)

    def _print_Pow(self, expr: sympy.Pow, **kwargs: object) -> str:
        """x**2 as (x*x), 1/x**2 as (1.0/(x*x)): parenthesised, because the stock Mul printer
        would not wrap a Pow as a factor or denominator."""
        exp = expr.exp
        if is_product_power(expr):
            base = self.parenthesize(expr.base, PRECEDENCE["Mul"], strict=True)
            product = "*".join([base] * abs(int(exp)))
            if exp < 0:
                product = f"{self.literal(Fraction(1))}/" + (
                    product if exp == -1 else f"({product})")
            return f"({product})"
        return super()._print_Pow(expr, **kwargs)


@dataclass(frozen=True)
class PrintedProgram:
    """A :class:`~darcgen.emit.core.Program` as text: what the templates loop over."""

    assignments: list[tuple[str, str]]  # (name, code)
    outputs: dict[str, list[str]]
    groups_used: set[str]
    op_count: int


def print_program(program: Program, printer: ProgramPrinterMixin) -> PrintedProgram:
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


def choices(expr: sympy.Piecewise) -> tuple[list[tuple[sympy.Basic, sympy.Basic]], sympy.Basic]:
    """The (condition, value) pairs of a Piecewise and the value of its final ``True`` piece
    (a Piecewise without one is refused: the emitted code must define every case)."""
    *pairs, (other, last) = expr.args
    if last is not sympy.true:
        raise sympy.printing.codeprinter.PrintMethodNotImplementedError(
            f"cannot emit {expr!r}: its last condition must be True")
    return [(c, v) for v, c in pairs], other

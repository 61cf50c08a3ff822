"""The fused per-sample program of ``<name>_step`` and the constants it leaves to ``_prepare``.

The exact step (method.md §11) needs three things of the controller at x: the plant input u,
theta_hat's projected rates and, for k >= 1, u^(k) (the u-chain's drive); the linear states
follow from D. :func:`step_program` is the rhs program pruned to those outputs, so the step is
the same derivation and the same cse as ``_rhs``, without the K-filter derivatives and z.

Part of that program depends on P alone (gamma_j^2, 2 w_j^2, 0.25/r_i, b_low and 1/b_low, ...):
the same values every sample, live across the whole program, so a firmware build recomputes
them and spills them. :func:`hoist` moves them out: every assignment over P only, and every
P-only subexpression of the others (a P-only factor group of a product, a P-only term group
of a sum, 1/r), becomes a constant the step reads from D's block ``c``, which
``<name>_prepare`` fills once per (P, T).
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy

from ..symbolic import count_ops
from .core import Assignment, Leaf, Program
from .printing import choices

#: Leaf group of the prepared constants (spelled ``D->c[j]`` in C).
CONSTANTS = "c"

#: Leaf groups that are the same every sample.
FIXED = ("P", "ts")

#: The sample period, D's ``ts``: a leaf of the step program (group "ts"), fixed like P.
TS = sympy.Symbol("ts", positive=True)


@dataclass
class Hoisted:
    """A program split into what depends on P alone and the rest.

    Attributes
    ----------
    step
        The program without its P-only work: it reads constant j as a leaf of group "c".
    prepare
        The P-only work, its outputs ``{"c": [constant 0, constant 1, ...]}``.
    """

    step: Program
    prepare: Program


def step_program(rhs: Program, theta: slice, chain: slice) -> Program:
    """The rhs program pruned to what one exact sample needs: outputs ``u`` (the plant input
    now), ``dtheta`` (theta_hat's Euler increments T Gamma_j tau_j, unprojected) and, when the
    u-chain is not empty, ``u_k`` (its drive, the last entry of xdot).

    The projection is left out because the step clamps theta_hat into its box right after
    the increment: where the projection zeroes a rate (theta_hat_j >= theta_max_j pushed up,
    or <= theta_min_j pushed down), the unprojected increment moves theta_hat_j further out
    and the clamp puts it on the same end, so the clamped result is the same value in every
    case (NaN and infinite rates included: they reach the centre, or the same end, either
    way). T Gamma_j is then one constant of P and T.
    """
    xdot = rhs.outputs["xdot"]
    bound = {a.symbol: a.expr for a in rhs.assignments}
    increments = []
    for rate in xdot[theta]:
        if isinstance(rate, sympy.Piecewise):
            rate = choices(rate)[1]
        increments.append(TS * bound.get(rate, rate))
    outputs = {"u": rhs.outputs["u"], "dtheta": increments}
    if chain.stop > chain.start:
        outputs["u_k"] = [xdot[chain.stop - 1]]
    program = prune(rhs, "step", outputs)
    program.leaves[TS] = Leaf("ts", 0, TS.name)
    return program


def prune(program: Program, function: str, outputs: dict[str, list[sympy.Expr]]) -> Program:
    """``program`` reduced to the assignments that ``outputs`` reach (order kept)."""
    need = set().union(*(e.free_symbols for group in outputs.values() for e in group))
    kept: list[Assignment] = []
    for a in reversed(program.assignments):
        if a.symbol in need:
            kept.append(a)
            need |= a.expr.free_symbols
    kept.reverse()
    leaves = {s: leaf for s, leaf in program.leaves.items() if s in need}
    exprs = [a.expr for a in kept] + [e for group in outputs.values() for e in group]
    return Program(function, kept, outputs, leaves, count_ops(exprs))


def hoist(program: Program) -> Hoisted:
    """Split ``program`` into its P-only part (``prepare``) and the rest (``step``); see the
    module docstring. Constants are numbered in the order the step first reads them."""
    fixed = {s for s, leaf in program.leaves.items() if leaf.group in FIXED}
    prepared: list[Assignment] = []
    rest: list[Assignment] = []
    for a in program.assignments:
        if a.expr.free_symbols <= fixed:
            fixed.add(a.symbol)
            prepared.append(a)
        else:
            rest.append(a)
    lifter = _Lifter(fixed, program.leaves)
    step_assignments = [Assignment(a.symbol, lifter.lift(a.expr), a.kind) for a in rest]
    outputs = {key: [lifter.lift(e) for e in group] for key, group in program.outputs.items()}
    step_exprs = [a.expr for a in step_assignments] + [e for g in outputs.values() for e in g]
    read = set().union(*(e.free_symbols for e in step_exprs))
    step_leaves = {s: leaf for s, leaf in {**program.leaves, **lifter.leaves}.items() if s in read}
    step = Program(program.function, step_assignments, outputs, step_leaves,
                   count_ops(step_exprs))  # fmt: skip
    values = lifter.values
    prepare = prune(Program("prepare", prepared, {}, program.leaves, 0), "prepare",
                    {CONSTANTS: values})  # fmt: skip
    return Hoisted(step, prepare)


class _Lifter:
    """Replaces the P-only subexpressions of expressions by constant leaves, one per value."""

    def __init__(self, fixed: set[sympy.Symbol], leaves: dict[sympy.Symbol, Leaf]) -> None:
        self.fixed = fixed  # P leaves and the symbols of P-only assignments
        self.params = {s for s, leaf in leaves.items() if leaf.group in FIXED}
        self.constant: dict[sympy.Expr, sympy.Symbol] = {}
        self.values: list[sympy.Expr] = []
        self.leaves: dict[sympy.Symbol, Leaf] = {}

    def is_fixed(self, e: sympy.Basic) -> bool:
        return not e.is_Number and e.free_symbols <= self.fixed

    def lift(self, e: sympy.Basic) -> sympy.Basic:
        if e.is_Atom:
            return self._leaf(e) if e in self.fixed and e not in self.params else e
        if self.is_fixed(e) and not isinstance(e, sympy.logic.boolalg.Boolean):
            return self._leaf(e)
        if e.is_Add or e.is_Mul:
            fixed = [a for a in e.args if self.is_fixed(a) or (a.is_Number and a != -1)]
            if sum(not a.is_Number for a in fixed) and len(fixed) > 1:
                others = [self.lift(a) for a in e.args if a not in fixed]
                return e.func(self._leaf(e.func(*fixed)), *others)
        return e.func(*(self.lift(a) for a in e.args))

    def _leaf(self, value: sympy.Expr) -> sympy.Symbol:
        """The constant leaf holding ``value`` (a new one the first time)."""
        if value not in self.constant:
            j = len(self.values)
            symbol = sympy.Symbol(f"pc_{j}", real=True)
            self.constant[value] = symbol
            self.values.append(value)
            self.leaves[symbol] = Leaf(CONSTANTS, j, symbol.name)
        return self.constant[value]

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
``<name>_prepare`` fills once per (P, T). Before that, :func:`share_reciprocals` leaves one
division per divisor and :func:`combine` merges the constant coefficients of the program's
linear combinations, so that fewer, combined constants remain, and :func:`factor_sums` takes
the common factors out of the program's sums (method.md §11).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import numpy as np
import sympy
from numpy.typing import ArrayLike

from ..design import Design
from ..shape import Shape
from ..symbolic import count_ops
from .core import Assignment, Leaf, Program, build_program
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


#: The step is fused when rhs has at most this many operations: the firmware shapes, up to
#: (4,1,3) (1,888); ``_step_compensated`` is then fused too. A bigger design's steps evaluate
#: rhs, so that its file holds one copy of the law: a second one would add about 40 % to what
#: the compilers must digest for (6,2,4), whose compile time issue 12 bounds.
FUSED_OPS = 4000


def fused(rhs: Program, shape: Shape) -> Hoisted | None:
    """The fused step of a design from its rhs program (None above :data:`FUSED_OPS`): pruned
    (:func:`step_program`), one division per divisor, coefficients combined, common factors
    taken out of its sums, its P-only part split off (last, so that a sum of constants a
    factor left behind is one constant too). The one pipeline behind ``<name>_step`` and
    ``<name>_prepare`` in C and :func:`prepared_constants`."""
    if rhs.op_count > FUSED_OPS:
        return None
    sl = shape.state_slices
    step = step_program(rhs, sl["theta_hat"], sl["u_chain"])
    return hoist(factor_sums(combine(share_reciprocals(step))))


def prepared_constants(design: Design, P: ArrayLike, ts: float) -> np.ndarray:
    """D's block ``c`` for parameters P and sample period ts, as ``<name>_prepare`` computes
    it (in double; empty when the step is not fused): for a parameter header, whose D firmware
    then uses as it is.

    Parameters
    ----------
    design : Design
        The design whose emitted step reads the constants.
    P : array_like
        The flat parameter vector (NP,).
    ts : float
        The sample period D is for.
    """
    hoisted = fused(build_program(design, "rhs"), design.shape)
    if hoisted is None:
        return np.zeros(0)
    prepare = hoisted.prepare
    line = [(a.symbol, a.expr) for a in prepare.assignments]
    values = prepare.outputs[CONSTANTS]
    f = sympy.lambdify([design.inputs.P, TS], values, modules="numpy",
                       cse=lambda _: (line, values))  # fmt: skip
    return np.array(f(np.asarray(P, dtype=float), float(ts)), dtype=float)


def step_program(rhs: Program, theta: slice, chain: slice) -> Program:
    """The rhs program pruned to what one exact sample needs: outputs ``u`` (the plant input
    now), ``dtheta`` (theta_hat's Euler increments T Gamma_j tau_j, unprojected) and, when the
    u-chain is not empty, ``u_k`` (its drive, the last entry of xdot).

    The projection is left out because the step clamps theta_hat into its box right after
    the increment: where the projection zeroes a rate (theta_hat_j >= theta_max_j pushed up,
    or <= theta_min_j pushed down), the unprojected increment moves theta_hat_j further out
    and the clamp puts it on the same end, so the clamped result is the same value in every
    case (NaN and infinite rates included: they reach theta_max, or the same end, either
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


# -- constant coefficients combined -----------------------------------------------------------

#: A linear form: monomial (a product of non-constant factors, 1 for the constant term) ->
#: its coefficient, an expression over constants only.
Form = dict


def combine(program: Program) -> Program:
    """``program`` with the constant coefficients of its linear combinations merged.

    Much of the law is linear combinations with coefficients of P: k_i = c_i + d_i +
    h2_i / (4 r_i) with c_i and h2_i sums of the same squares weighted by g_i Gamma_j^2 and
    2 W_j^2, and the adjoints of those sums scale one z_i by products of such weights. Read as
    linear forms over the non-constant values, with every temporary that is a constant
    multiple of one value (``t = c z``) and every single-use combination substituted where
    that costs no more operations, each monomial keeps one coefficient: one constant of P, which
    :func:`hoist` then moves to ``_prepare``. Exact algebra; only the rounding changes.
    """
    fixed = {s for s, leaf in program.leaves.items() if leaf.group in FIXED}
    for a in program.assignments:
        if a.expr.free_symbols <= fixed:
            fixed.add(a.symbol)
    exprs = [a.expr for a in program.assignments]
    exprs += [e for group in program.outputs.values() for e in group]
    uses: dict[sympy.Symbol, int] = {}
    for e in exprs:
        for s in _symbol_uses(e):
            uses[s] = uses.get(s, 0) + 1
    forms = _Forms(fixed, uses)
    assignments = []
    for a in program.assignments:
        if a.symbol in fixed:
            assignments.append(a)
            continue
        expr = forms.rewrite(a.expr)
        forms.record(a.symbol, expr)
        assignments.append(Assignment(a.symbol, expr, a.kind))
    outputs = {key: [forms.rewrite(e) for e in group] for key, group in program.outputs.items()}
    combined = Program(program.function, assignments, outputs, program.leaves, 0)
    return prune(combined, program.function, outputs)


def _symbol_uses(e: sympy.Basic) -> list[sympy.Symbol]:
    """Every occurrence of a symbol in ``e`` (with repeats)."""
    return [node for node in sympy.preorder_traversal(e) if isinstance(node, sympy.Symbol)]


class _Forms:
    """Linear forms of the program's values, and expressions rebuilt from them."""

    def __init__(self, fixed: set[sympy.Symbol], uses: dict[sympy.Symbol, int]) -> None:
        self.fixed = fixed
        self.uses = uses
        self.scaled: dict[sympy.Symbol, tuple[sympy.Expr, sympy.Expr]] = {}  # t -> (c, m)
        self.single: dict[sympy.Symbol, Form] = {}  # used once: its form
        self.done: dict[sympy.Expr, sympy.Expr] = {}  # rewrite's results

    def is_fixed(self, e: sympy.Basic) -> bool:
        return e.free_symbols <= self.fixed

    def record(self, symbol: sympy.Symbol, expr: sympy.Expr) -> None:
        """Remember ``symbol = expr`` as a scaled copy or a single-use combination."""
        form = self.form(expr, inline=False)
        if len(form) == 1:
            ((mono, coef),) = form.items()
            if isinstance(mono, sympy.Symbol) and coef != 1:
                self.scaled[symbol] = (coef, mono)
                return
        if self.uses.get(symbol, 0) == 1 and len(form) > 1:
            self.single[symbol] = form

    def rewrite(self, expr: sympy.Expr) -> sympy.Expr:
        """``expr`` rebuilt from its form, substitutions included, when that costs no more."""
        if not (expr.is_Add or expr.is_Mul or expr in self.scaled or expr in self.single):
            return expr
        if expr not in self.done:
            saved = sum(self.cost(f) for s, f in self.single.items() if s in expr.free_symbols)
            plain = self.form(expr, inline=False)
            inlined = self.form(expr, inline=True)
            cost, best = min((self.cost(inlined), 0, inlined),
                             (self.cost(plain) + saved, 1, plain), key=lambda c: c[:2])[::2]
            self.done[expr] = _build(best) if cost < self.ops(expr) + saved else expr
        return self.done[expr]

    def cost(self, form: Form) -> int:
        """Operations of the form as built: one addition per extra term, one product for a
        coefficient other than +-1, and the monomials' own (:meth:`ops`)."""
        total = max(len(form) - 1, 0)
        for mono, coef in form.items():
            if mono != 1:
                total += self.ops(mono) + (coef not in (1, -1))
        return total

    def ops(self, e: sympy.Basic) -> int:
        """Operations of ``e`` once its constant parts are constants: a constant subexpression
        costs nothing, the constant factors of a product one product together."""
        if e.is_Atom or self.is_fixed(e):
            return 0
        if e.is_Add:
            return len(e.args) - 1 + sum(self.ops(a) for a in e.args)
        if e.is_Mul:
            rest = [a for a in e.args if not self.is_fixed(a)]
            scale = any(self.is_fixed(a) and a != -1 for a in e.args)
            return len(rest) - 1 + scale + sum(self.ops(a) for a in rest)
        dummies = [sympy.Dummy() for _ in e.args]
        own = count_ops([e.func(*dummies)]) if e.is_Pow else count_ops([e]) - sum(
            count_ops([a]) for a in e.args)
        return own + sum(self.ops(a) for a in e.args)

    def form(self, e: sympy.Expr, inline: bool, scaled: bool = True) -> Form:
        if self.is_fixed(e):
            return {sympy.Integer(1): e}
        if isinstance(e, sympy.Symbol):
            if scaled and e in self.scaled:
                coef, mono = self.scaled[e]
                return {mono: coef}
            if inline and e in self.single:
                return dict(self.single[e])
            return {e: sympy.Integer(1)}
        if e.is_Add:
            out: Form = {}
            for a in e.args:
                _add(out, self.form(a, inline, scaled))
            return out
        if e.is_Mul:
            coef = sympy.Mul(*[a for a in e.args if self.is_fixed(a)])
            rest = [a for a in e.args if not self.is_fixed(a)]
            if len(rest) == 1:
                inner = self.form(rest[0], inline, scaled)
                if coef in (1, -1) or all(c not in (1, -1) for c in inner.values()):
                    return {m: coef * c for m, c in inner.items()}
                return {self.rewrite(rest[0]): coef}  # distributing would cost products
            monos = []
            for a in rest:
                if scaled and a in self.scaled:
                    c, m = self.scaled[a]
                    coef, a = coef * c, m
                monos.append(self.rewrite(a) if a.is_Add else a)
            return {sympy.Mul(*monos): coef}
        return {e: sympy.Integer(1)}


def _add(out: Form, form: Form) -> None:
    for mono, coef in form.items():
        out[mono] = out.get(mono, sympy.Integer(0)) + coef


def _build(form: Form) -> sympy.Expr:
    return sympy.Add(*(coef * mono for mono, coef in form.items()))


# -- common factors out of sums ----------------------------------------------------------------


def factor_sums(program: Program) -> Program:
    """``program`` with each sum's common symbol factors taken out: ``f a + f b + c`` ->
    ``f (a + b) + c``, the factor shared by most terms first, then again inside and among the
    rest.

    The chain rule leaves many such sums (an adjoint times each of several forward values, a
    constant of P times several products). Each factor taken out saves a multiplication per
    extra term and, on a register-starved FPU, the reads that kept the factor live: (4,1,3)'s
    step went from 4,418 to 4,078 Cortex-M4F cycles (method.md §11). Exact algebra; only the
    rounding changes. Ties go to the factor met first in SymPy's canonical
    argument order, so the program is the same in every process.
    """
    assignments = [Assignment(a.symbol, _factored(a.expr), a.kind) for a in program.assignments]
    outputs = {key: [_factored(e) for e in group] for key, group in program.outputs.items()}
    exprs = [a.expr for a in assignments] + [e for group in outputs.values() for e in group]
    return Program(program.function, assignments, outputs, program.leaves, count_ops(exprs))


def _factored(e: sympy.Basic) -> sympy.Basic:
    if e.is_Atom:
        return e
    args = [_factored(a) for a in e.args]
    if not e.is_Add:
        return e.func(*args)
    rest, out = args, []
    while True:
        factors = [_symbol_factors(t) for t in rest]
        counts = Counter(f for fs in factors for f in dict.fromkeys(fs))
        best = counts.most_common(1)
        if not best or best[0][1] < 2:
            break
        f = best[0][0]
        shared = [t for t, fs in zip(rest, factors, strict=True) if f in fs]
        rest = [t for t, fs in zip(rest, factors, strict=True) if f not in fs]
        inner = _factored(sympy.Add(*(_cofactor(t, f) for t in shared), evaluate=False))
        out.append(sympy.Mul(f, inner, evaluate=False))
    terms = out + rest
    return sympy.Add(*terms, evaluate=False) if len(terms) > 1 else terms[0]


def _symbol_factors(term: sympy.Basic) -> list[sympy.Basic]:
    """The symbols a term is a product of (the term itself when it is one)."""
    if term.is_Symbol:
        return [term]
    return [a for a in term.args if a.is_Symbol] if term.is_Mul else []


def _cofactor(term: sympy.Basic, factor: sympy.Basic) -> sympy.Basic:
    """``term / factor`` for a factor of :func:`_symbol_factors`, unevaluated (an evaluated
    product would distribute a number over a sum)."""
    if term == factor:
        return sympy.Integer(1)
    args = list(term.args)
    args.remove(factor)
    return sympy.Mul(*args, evaluate=False) if len(args) > 1 else args[0]


def share_reciprocals(program: Program) -> Program:
    """``program`` with every 1/b^n (n >= 2) after an assignment ``r = 1/b`` written r^n:
    one division per divisor, the others products (a VDIV costs 14 cycles on a Cortex-M4F,
    a product 1)."""
    inverse: dict[sympy.Expr, sympy.Symbol] = {}

    def swap(e: sympy.Expr) -> sympy.Expr:
        return e.replace(
            lambda p: p.is_Pow and p.exp.is_Integer and p.exp < -1 and p.base in inverse,
            lambda p: inverse[p.base] ** -p.exp)  # fmt: skip

    assignments = []
    for a in program.assignments:
        expr = swap(a.expr)
        assignments.append(Assignment(a.symbol, expr, a.kind))
        if expr.is_Pow and expr.exp == -1:
            inverse.setdefault(expr.base, a.symbol)
    outputs = {key: [swap(e) for e in group] for key, group in program.outputs.items()}
    exprs = [a.expr for a in assignments] + [e for group in outputs.values() for e in group]
    return Program(program.function, assignments, outputs, program.leaves, count_ops(exprs))

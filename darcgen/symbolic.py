"""Single-assignment programs over SymPy, with reverse-mode derivatives (method.md §6).

Why not plain SymPy trees: backstepping differentiates each step's result again in the next
step, and expanded trees lose the sharing between those derivatives (SymPy alone needs 77 s for
(4,1,2) and never finishes (4,1,3)). Here every intermediate is a :class:`sympy.Symbol` bound
once to a *shallow* expression over earlier symbols and the inputs, and nothing is ever expanded:
a derivative is one reverse sweep of the chain rule over the bindings (``sympy.diff`` of each
shallow expression), and every adjoint is bound to a new symbol, so later steps differentiate
through earlier derivatives and the sharing survives every step. Any SymPy function (sqrt,
tanh, exp, ...) works: the sweep only ever calls ``sympy.diff`` on one binding.

Before a program is printed it is pruned to what its outputs reach and ``sympy.cse`` runs once
on the result (:meth:`Program.straight_line`). Sets of symbols are always sorted by binding
order, so every result is independent of Python's hash seed.
"""

from __future__ import annotations

import functools
import itertools
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

import sympy


@dataclass(frozen=True)
class StraightLine:
    """A pruned program after common-subexpression elimination, ready to print.

    Attributes
    ----------
    assignments
        ``(symbol, expression)`` in dependency order: bindings of the program (named or not)
        and the temporaries that ``sympy.cse`` introduced.
    outputs
        One expression per requested output, over the assigned symbols and the inputs.
    """

    assignments: list[tuple[sympy.Symbol, sympy.Expr]]
    outputs: list[sympy.Expr]

    @functools.cached_property
    def op_count(self) -> int:
        """Operations of the program (:func:`count_ops`)."""
        return count_ops([e for _, e in self.assignments] + self.outputs)


def count_ops(exprs: Iterable[sympy.Basic]) -> int:
    """Operations in ``exprs``: one per arithmetic operation, comparison, logical connective,
    choice or function call; n - 1 for an n-ary sum or product, a - b and a / b one each.
    Without a Piecewise this is ``sympy.count_ops``, in linear time (SymPy's own rewrites
    every product as a fraction first)."""
    total = 0
    # (expression, where it stands: "term" of a sum, "factor" of a product, "" elsewhere)
    stack: list[tuple[sympy.Basic, str]] = [(e, "") for e in exprs]
    while stack:
        e, where = stack.pop()
        if e.is_Atom:
            continue
        args, inner = e.args, ""
        if e.is_Add:  # a - x: the -x is the subtraction; -x - y: one negation
            total += len(args) - 1 + all(a.is_Mul and a.args[0] == -1 for a in args)
            stack.extend((a, "term") for a in args)
            continue
        if e.is_Mul:
            total += len(args) - 1 - (args[0] == -1 and where == "term")
            inner = "factor"
        elif e.is_Pow:  # b**-2 is 1.0/(b*b); in a product the division is the product's
            total += (e.exp != -1) + (bool(e.exp.is_negative) and where != "factor")
        elif isinstance(e, sympy.And | sympy.Or):
            total += len(args) - 1
        elif isinstance(e, sympy.Piecewise):
            total += len(args) - 1  # one choice per extra piece
            args = tuple(x for pair in args for x in pair)
        else:
            total += 1
        stack.extend((a, inner) for a in args)
    return total


class Program:
    """Ordered bindings ``Symbol -> shallow Expr`` over declared input symbols.

    Inputs (:meth:`leaf`) and bound symbols share one order: declaration order, which is a
    topological order because a binding may only use symbols that exist before it.
    """

    def __init__(self) -> None:
        self._expr: dict[sympy.Symbol, sympy.Expr] = {}
        self._deps: dict[sympy.Symbol, tuple[sympy.Symbol, ...]] = {}
        self._order: dict[sympy.Symbol, int] = {}
        self._named: set[sympy.Symbol] = set()
        self._fresh = itertools.count()

    # -- construction ----------------------------------------------------------------------------
    def leaf(self, name: str) -> sympy.Symbol:
        """Declare an input symbol (real)."""
        symbol = sympy.Symbol(name, real=True)
        self._register(symbol)
        return symbol

    def bind(self, expr: sympy.Expr | int, name: str | None = None) -> sympy.Expr:
        """Bind ``expr`` to a new symbol and return the symbol.

        Parameters
        ----------
        expr : sympy.Expr
            Over earlier symbols of this program only.
        name : str, optional
            A name of method.md (the symbol is then *named*); default a fresh internal name.

        Returns
        -------
        sympy.Expr
            The new symbol, or ``expr`` itself when it is a number, an input or a named symbol
            already (a binding would only be an alias; the first name wins). An unnamed
            symbol given a name gets an alias binding, which :meth:`straight_line` folds away.
        """
        expr = sympy.sympify(expr)
        if expr.is_Atom and (name is None or not self.is_bound(expr) or self.is_named(expr)):
            return expr
        deps = self.sort(expr.free_symbols)
        symbol = sympy.Symbol(name if name is not None else f"t{next(self._fresh)}", real=True)
        self._register(symbol)
        self._expr[symbol] = expr
        self._deps[symbol] = deps
        if name is not None:
            self._named.add(symbol)
        return symbol

    def _register(self, symbol: sympy.Symbol) -> None:
        if symbol in self._order:
            raise ValueError(f"symbol {symbol.name!r} declared twice")
        self._order[symbol] = len(self._order)

    # -- queries ---------------------------------------------------------------------------------
    def sort(self, symbols: Iterable[sympy.Symbol]) -> tuple[sympy.Symbol, ...]:
        """``symbols`` in declaration order (every one must belong to this program)."""
        order = self._order
        try:
            return tuple(sorted(symbols, key=order.__getitem__))
        except KeyError as exc:
            raise ValueError(f"symbol {exc.args[0]} is not declared in this program") from None

    def is_bound(self, symbol: sympy.Basic) -> bool:
        """A symbol of a binding (not an input, not a number)."""
        return symbol in self._expr

    def is_named(self, symbol: sympy.Basic) -> bool:
        """Bound under a name of method.md (not an internal intermediate or adjoint)."""
        return symbol in self._named

    def definition(self, symbol: sympy.Symbol) -> sympy.Expr:
        """The shallow expression ``symbol`` is bound to."""
        return self._expr[symbol]

    @property
    def assignments(self) -> list[tuple[sympy.Symbol, sympy.Expr]]:
        """Every binding, in order."""
        return list(self._expr.items())

    def reachable(self, outputs: Iterable[sympy.Expr]) -> list[sympy.Symbol]:
        """Bound symbols the outputs depend on, in binding order (pruning)."""
        seen: set[sympy.Symbol] = set()
        stack = [s for e in outputs for s in sympy.sympify(e).free_symbols]
        deps = self._deps
        while stack:
            s = stack.pop()
            if s in seen or s not in deps:
                continue
            seen.add(s)
            stack.extend(deps[s])
        return list(self.sort(seen))

    def leaves_of(self, outputs: Iterable[sympy.Expr]) -> tuple[sympy.Symbol, ...]:
        """The input symbols the outputs depend on, in declaration order."""
        outputs = [sympy.sympify(e) for e in outputs]
        found = {s for e in outputs for s in e.free_symbols if s not in self._expr}
        for s in self.reachable(outputs):
            found.update(d for d in self._deps[s] if d not in self._expr)
        return self.sort(found)

    def depends_on(self, expr: sympy.Expr, symbols: Iterable[sympy.Symbol]) -> bool:
        """Whether ``expr`` reads any of the input ``symbols``, through any binding."""
        return not set(symbols).isdisjoint(self.leaves_of([expr]))

    def inline(self, expr: sympy.Expr, keep: Iterable[sympy.Symbol] = ()) -> sympy.Expr:
        """``expr`` with every bound symbol replaced by its definition, recursively, except the
        named ones not in ``keep`` (for reading: a quantity in terms of named ones).

        Parameters
        ----------
        expr : sympy.Expr
        keep : iterable of Symbol
            Named symbols that are opened all the same (e.g. the quantity itself).
        """
        opened = set(keep)
        memo: dict[sympy.Symbol, sympy.Expr] = {}

        def open_(e: sympy.Expr) -> sympy.Expr:
            mapping = {}
            for s in self.sort(e.free_symbols):
                if s in self._expr and (s not in self._named or s in opened):
                    if s not in memo:
                        memo[s] = open_(self._expr[s])
                    mapping[s] = memo[s]
            return e.xreplace(mapping) if mapping else e

        return open_(sympy.sympify(expr))

    # -- derivatives -----------------------------------------------------------------------------
    def gradient(self, out: sympy.Expr, wrt: Sequence[sympy.Symbol]) -> list[sympy.Expr]:
        """Partial derivatives d out / d w for each input w in ``wrt``, by one reverse sweep.

        Only bindings that depend on some ``w`` receive adjoints, so parameters cost nothing.
        Each adjoint is bound to a new symbol: later sweeps differentiate through it.

        Parameters
        ----------
        out : sympy.Expr
            A symbol or an expression over symbols of this program.
        wrt : sequence of Symbol
            Inputs (unbound symbols).

        Returns
        -------
        list of sympy.Expr
            One per ``wrt`` entry: a symbol, a number, or 0 where ``out`` does not depend on it.
        """
        out = sympy.sympify(out)
        wanted = set(wrt)
        nodes = self.reachable([out])
        live = set(wanted)
        for s in nodes:
            if any(d in live for d in self._deps[s]):
                live.add(s)
        adjoint: dict[sympy.Symbol, list[sympy.Expr]] = {}
        self._propagate(out, sympy.Integer(1), self.sort(out.free_symbols & live), adjoint)
        for s in reversed(nodes):
            terms = adjoint.pop(s, None)
            if terms is None or s in wanted:
                continue
            w = self.bind(sympy.Add(*terms))
            self._propagate(self._expr[s], w, [d for d in self._deps[s] if d in live], adjoint)
        return [self.bind(sympy.Add(*adjoint[w])) if w in adjoint else sympy.Integer(0)
                for w in wrt]  # fmt: skip

    @staticmethod
    def _propagate(expr: sympy.Expr, w: sympy.Expr, targets: Iterable[sympy.Symbol],
                   adjoint: dict[sympy.Symbol, list[sympy.Expr]]) -> None:
        """Add w * d expr / d v to the adjoint of every v in ``targets`` (zeros pruned)."""
        if w == 0:
            return
        free = functools.cache(lambda e: e.free_symbols)  # SymPy recomputes them on each call
        for v in targets:
            partial = _partial(expr, v, free)
            if partial != 0:
                adjoint.setdefault(v, []).append(partial if w == 1 else w * partial)

    # -- substitution and emission ---------------------------------------------------------------
    def substitute(self, outputs: Sequence[sympy.Expr],
                   mapping: dict[sympy.Symbol, sympy.Expr]) -> list[sympy.Expr]:
        """``outputs`` with inputs replaced; only the bindings that depend on them are rebuilt
        (as new, unnamed bindings), everything else stays shared."""
        new: dict[sympy.Symbol, sympy.Expr] = {k: sympy.sympify(v) for k, v in mapping.items()}
        for s in self.reachable(outputs):
            hit = {d: new[d] for d in self._deps[s] if d in new}
            if hit:
                new[s] = self.bind(self._expr[s].xreplace(hit))
        result = []
        for e in outputs:
            e = sympy.sympify(e)
            hit = {d: new[d] for d in e.free_symbols if d in new}
            result.append(e.xreplace(hit) if hit else e)
        return result

    def straight_line(self, outputs: Sequence[sympy.Expr]) -> StraightLine:
        """The program the outputs need: pruned, then ``sympy.cse`` once over all of it.

        The cse temporaries (``s0``, ``s1``, ... in the order cse found them) are placed just
        before their first use, so the assignments stay in dependency order.
        """
        outputs = [sympy.sympify(e) for e in outputs]
        nodes = self.reachable(outputs)
        exprs = [self._expr[s] for s in nodes] + outputs
        temps = sympy.numbered_symbols("s", real=True)
        replacements, reduced = sympy.cse(exprs, symbols=temps, order="canonical")
        pending = dict(replacements)
        assignments: list[tuple[sympy.Symbol, sympy.Expr]] = []

        def place(e: sympy.Expr) -> None:
            for t in sorted(e.free_symbols & pending.keys(), key=lambda s: int(s.name[1:])):
                if t in pending:
                    value = pending.pop(t)
                    place(value)
                    assignments.append((t, value))

        for s, e in zip(nodes, reduced[: len(nodes)], strict=True):
            place(e)
            assignments.append((s, e))
        outs = list(reduced[len(nodes):])
        for e in outs:
            place(e)
        return self._fold_aliases(assignments, outs)

    def _fold_aliases(self, assignments: list[tuple[sympy.Symbol, sympy.Expr]],
                      outputs: list[sympy.Expr]) -> StraightLine:
        """``name = t`` for an unnamed t (an adjoint, a cse temporary) becomes ``name = <t's
        expression>`` at t's place, and t is called ``name`` everywhere (the first name wins)."""
        position = {s: j for j, (s, _) in enumerate(assignments)}
        rename: dict[sympy.Symbol, sympy.Symbol] = {}
        for s, e in assignments:
            if (s in self._named and e in position and e not in self._named
                    and e not in rename):  # fmt: skip
                rename[e] = s
        if not rename:
            return StraightLine(assignments, outputs)
        aliases = set(rename.values())

        def renamed(e: sympy.Expr) -> sympy.Expr:
            hit = {t: rename[t] for t in e.free_symbols if t in rename}
            return e.xreplace(hit) if hit else e

        folded = [(rename.get(s, s), renamed(e)) for s, e in assignments
                  if not (s in aliases and e in rename and rename[e] == s)]  # fmt: skip
        return StraightLine(folded, [renamed(e) for e in outputs])


def _partial(expr: sympy.Expr, v: sympy.Symbol,
             free: Callable[[sympy.Expr], set[sympy.Basic]]) -> sympy.Expr:
    """d expr / d v: the sum, product and power rules on the top levels of a shallow
    expression, ``sympy.diff`` below (functions, Piecewise, ...). The same result as
    ``sympy.diff(expr, v)``, without building a Derivative per subexpression, which is where
    SymPy spends its time on sums of hundreds of terms such as beta_i. ``free`` gives (cached)
    free symbols."""
    if expr is v:
        return sympy.Integer(1)
    if v not in free(expr):
        return sympy.Integer(0)
    if expr.is_Add:
        return sympy.Add(*(_partial(t, v, free) for t in expr.args if v in free(t)))
    if expr.is_Mul:
        args = expr.args
        return sympy.Add(*(
            sympy.Mul(*args[:j], _partial(f, v, free), *args[j + 1:])
            for j, f in enumerate(args) if v in free(f)
        ))  # fmt: skip
    if expr.is_Pow and v not in free(expr.exp):
        base, exp = expr.args
        return exp * base ** (exp - 1) * _partial(base, v, free)
    return sympy.diff(expr, v)

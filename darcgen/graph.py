"""A small hash-consed expression DAG with reverse-mode derivatives (method.md §6).

Why not SymPy trees: backstepping differentiates each step's result again in the next step, and a
tree loses the sharing between those derivatives (SymPy needs 77 s for (4,1,2) and never finishes
(4,1,3)). Here every node is created once (hash-consing = common-subexpression elimination as
we go), derivatives are new nodes of the same graph built by the chain rule, so the straight-line
program that is finally emitted shares everything the derivation shared. SymPy stays the front
end: :meth:`Graph.to_sympy` turns any part of the graph into SymPy for printing and LaTeX.

Nodes are integers into parallel lists; :class:`Node` wraps one with Python operators so the
control-law code reads like method.md. Constants are exact (``fractions.Fraction``).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from fractions import Fraction

import sympy

# operation codes
CONST, SYM, ADD, SUB, MUL, DIV, NEG, PROJ, SELECT = range(9)
#: ops that are evaluated but never differentiated (projection, parameter selection)
NONSMOOTH = (PROJ, SELECT)

Number = int | Fraction


class Graph:
    """The DAG. Node ``i`` has ``op[i]``, argument nodes ``args[i]`` and, for leaves, ``value[i]``
    (a Fraction for constants, a name for symbols). Arguments always precede their users, so
    increasing index is a topological order."""

    def __init__(self) -> None:
        self.op: list[int] = []
        self.args: list[tuple[int, ...]] = []
        self.value: list[object] = []
        self._memo: dict[tuple, int] = {}
        self._symbols: dict[str, int] = {}
        self.zero = self._new(CONST, (), Fraction(0))
        self.one = self._new(CONST, (), Fraction(1))

    # -- construction ----------------------------------------------------------------------------
    def _new(self, op: int, args: tuple[int, ...], value: object = None) -> int:
        key = (op, args, value)
        found = self._memo.get(key)
        if found is not None:
            return found
        index = len(self.op)
        self.op.append(op)
        self.args.append(args)
        self.value.append(value)
        self._memo[key] = index
        return index

    def const(self, value: Number) -> int:
        return self._new(CONST, (), Fraction(value))

    def symbol(self, name: str) -> int:
        if name in self._symbols:
            raise ValueError(f"symbol {name!r} declared twice")
        index = self._new(SYM, (), name)
        self._symbols[name] = index
        return index

    def add(self, a: int, b: int) -> int:
        op, value = self.op, self.value
        if op[a] == CONST and op[b] == CONST:
            return self.const(value[a] + value[b])
        if a == self.zero:
            return b
        if b == self.zero:
            return a
        if op[b] == NEG:
            return self.sub(a, self.args[b][0])
        if op[a] == NEG:
            return self.sub(b, self.args[a][0])
        return self._new(ADD, (a, b) if a < b else (b, a))

    def sub(self, a: int, b: int) -> int:
        op, value = self.op, self.value
        if op[a] == CONST and op[b] == CONST:
            return self.const(value[a] - value[b])
        if b == self.zero:
            return a
        if a == self.zero:
            return self.neg(b)
        if a == b:
            return self.zero
        if op[b] == NEG:
            return self.add(a, self.args[b][0])
        return self._new(SUB, (a, b))

    def mul(self, a: int, b: int) -> int:
        op, value = self.op, self.value
        if op[b] == CONST:
            a, b = b, a
        if op[a] == CONST:
            if op[b] == CONST:
                return self.const(value[a] * value[b])
            c = value[a]
            if c == 0:
                return self.zero
            if c == 1:
                return b
            if c == -1:
                return self.neg(b)
            if op[b] == MUL and op[self.args[b][0]] == CONST:  # c1 * (c2 * x) = (c1 c2) * x
                c2, x = self.args[b]
                return self.mul(self.const(c * value[c2]), x)
            return self._new(MUL, (a, b))
        if op[a] == NEG:
            return self.neg(self.mul(self.args[a][0], b))
        if op[b] == NEG:
            return self.neg(self.mul(a, self.args[b][0]))
        return self._new(MUL, (a, b) if a < b else (b, a))

    def div(self, a: int, b: int) -> int:
        op, value = self.op, self.value
        if op[b] == CONST:
            if value[b] == 0:
                raise ZeroDivisionError("division by the constant 0 in a derivation")
            return self.mul(self.const(1 / value[b]), a)
        if a == self.zero:
            return self.zero
        if op[a] == NEG:
            return self.neg(self.div(self.args[a][0], b))
        return self._new(DIV, (a, b))

    def neg(self, a: int) -> int:
        op = self.op[a]
        if op == CONST:
            return self.const(-self.value[a])
        if op == NEG:
            return self.args[a][0]
        if op == SUB:
            x, y = self.args[a]
            return self._new(SUB, (y, x))
        if op == MUL and self.op[self.args[a][0]] == CONST:
            c, x = self.args[a]
            return self.mul(self.const(-self.value[c]), x)
        return self._new(NEG, (a,))

    def project(self, theta: int, lo: int, hi: int, rate: int) -> int:
        """Discontinuous projection of one rate (method.md §3): 0 when pushing out of the box."""
        if rate == self.zero:
            return rate
        return self._new(PROJ, (theta, lo, hi, rate))

    def select_nearest_zero(self, lo: int, hi: int) -> int:
        """The end of [lo, hi] nearest 0 (b_low); valid when the interval excludes 0."""
        return self._new(SELECT, (lo, hi))

    def total(self, terms: Iterable[int]) -> int:
        out = self.zero
        for t in terms:
            out = self.add(out, t)
        return out

    # -- analysis --------------------------------------------------------------------------------
    def reachable(self, outputs: Iterable[int]) -> list[int]:
        """Nodes the outputs depend on, in increasing (topological) order."""
        seen: set[int] = set()
        stack = list(outputs)
        args = self.args
        while stack:
            a = stack.pop()
            if a in seen:
                continue
            seen.add(a)
            stack.extend(args[a])
        return sorted(seen)

    def count_ops(self, outputs: Iterable[int]) -> int:
        """Operations (arithmetic and function nodes) of the shared program for these outputs."""
        op = self.op
        return sum(1 for a in self.reachable(outputs) if op[a] not in (CONST, SYM))

    def depends_on(self, node: int, symbols: Iterable[int]) -> bool:
        wanted = set(symbols)
        return any(a in wanted for a in self.reachable([node]))

    # -- derivatives -----------------------------------------------------------------------------
    def gradient(self, out: int, wrt: Sequence[int]) -> list[int]:
        """Partial derivatives d out / d w for each leaf w in ``wrt``, by one reverse sweep.

        Only nodes that depend on some ``w`` receive adjoints, so parameters and other leaves
        cost nothing. The adjoints are ordinary nodes: later steps differentiate through them.
        """
        op, args = self.op, self.args
        wanted = set(wrt)
        nodes = self.reachable([out])
        live: set[int] = set()
        for a in nodes:  # increasing order: arguments first
            if a in wanted or any(b in live for b in args[a]):
                live.add(a)
        adjoint: dict[int, int] = {out: self.one} if out in live else {}
        for a in reversed(nodes):
            w = adjoint.get(a)
            if w is None or a in wanted or op[a] in (CONST, SYM):
                continue
            o = op[a]
            if o in NONSMOOTH:
                raise ValueError("cannot differentiate through projection or selection")
            if o == NEG:
                self._accumulate(adjoint, live, args[a][0], self.neg(w))
                continue
            x, y = args[a]
            if o == ADD:
                self._accumulate(adjoint, live, x, w)
                self._accumulate(adjoint, live, y, w)
            elif o == SUB:
                self._accumulate(adjoint, live, x, w)
                self._accumulate(adjoint, live, y, self.neg(w))
            elif o == MUL:
                if x == y:
                    self._accumulate(adjoint, live, x, self.mul(self.const(2), self.mul(w, x)))
                else:
                    self._accumulate(adjoint, live, x, self.mul(w, y))
                    self._accumulate(adjoint, live, y, self.mul(w, x))
            else:  # DIV: d(x/y) = dx / y - (x/y) dy / y
                w_over_y = self.div(w, y)
                self._accumulate(adjoint, live, x, w_over_y)
                self._accumulate(adjoint, live, y, self.neg(self.mul(w_over_y, a)))
        return [adjoint.get(v, self.zero) for v in wrt]

    def _accumulate(self, adjoint: dict[int, int], live: set[int], a: int, w: int) -> None:
        if a not in live:
            return
        prev = adjoint.get(a)
        adjoint[a] = w if prev is None else self.add(prev, w)

    def substitute(self, outputs: Sequence[int], mapping: dict[int, int]) -> list[int]:
        """Rebuild ``outputs`` with leaves replaced by other nodes (shared, memoised)."""
        op, args = self.op, self.args
        new: dict[int, int] = dict(mapping)
        builders = {ADD: self.add, SUB: self.sub, MUL: self.mul, DIV: self.div}
        for a in self.reachable(outputs):
            if a in new:
                continue
            o = op[a]
            if o in (CONST, SYM):
                new[a] = a
            elif o == NEG:
                new[a] = self.neg(new[args[a][0]])
            elif o == PROJ:
                new[a] = self.project(*(new[b] for b in args[a]))
            elif o == SELECT:
                new[a] = self.select_nearest_zero(*(new[b] for b in args[a]))
            else:
                x, y = args[a]
                new[a] = builders[o](new[x], new[y])
        return [new[a] for a in outputs]

    # -- export ----------------------------------------------------------------------------------
    def to_sympy(self, node: int, leaves: dict[int, sympy.Expr]) -> sympy.Expr:
        """SymPy expression of ``node``, stopping at the nodes in ``leaves`` (unevaluated, so the
        structure and op count are exactly the graph's)."""
        memo: dict[int, sympy.Expr] = dict(leaves)
        for a in self.reachable_until([node], leaves):
            if a not in memo:
                memo[a] = self._sympy_node(a, memo)
        return memo[node]

    def reachable_until(self, outputs: Iterable[int], stop: dict[int, object]) -> list[int]:
        """Like :meth:`reachable` but does not descend below the nodes in ``stop``."""
        seen: set[int] = set()
        stack = list(outputs)
        while stack:
            a = stack.pop()
            if a in seen:
                continue
            seen.add(a)
            if a not in stop:
                stack.extend(self.args[a])
        return sorted(seen)

    def _sympy_node(self, a: int, memo: dict[int, sympy.Expr]) -> sympy.Expr:
        o = self.op[a]
        if o == CONST:
            v = self.value[a]
            return sympy.Rational(v.numerator, v.denominator)
        if o == SYM:
            return sympy.Symbol(self.value[a], real=True)
        xs = [memo[b] for b in self.args[a]]
        if o == ADD:
            return sympy.Add(*xs, evaluate=False)
        if o == SUB:
            return sympy.Add(xs[0], sympy.Mul(-1, xs[1], evaluate=False), evaluate=False)
        if o == MUL:
            return sympy.Mul(*xs, evaluate=False)
        if o == DIV:
            return sympy.Mul(xs[0], sympy.Pow(xs[1], -1, evaluate=False), evaluate=False)
        if o == NEG:
            return sympy.Mul(-1, xs[0], evaluate=False)
        if o == PROJ:
            theta, lo, hi, rate = xs
            pushing_out = sympy.Or(
                sympy.And(theta >= hi, rate > 0), sympy.And(theta <= lo, rate < 0)
            )
            return sympy.Piecewise((sympy.Integer(0), pushing_out), (rate, True))
        lo, hi = xs  # SELECT
        return sympy.Piecewise((lo, lo > 0), (hi, True))


class Node:
    """A graph node with arithmetic operators, so formulas read like method.md."""

    __slots__ = ("g", "i")

    def __init__(self, g: Graph, i: int) -> None:
        self.g = g
        self.i = i

    def _lift(self, other: object) -> int:
        if isinstance(other, Node):
            return other.i
        if isinstance(other, int | Fraction):
            return self.g.const(other)
        return NotImplemented  # type: ignore[return-value]

    def _wrap(self, i: int) -> Node:
        return Node(self.g, i)

    def __add__(self, other: object) -> Node:
        return self._wrap(self.g.add(self.i, self._lift(other)))

    def __radd__(self, other: object) -> Node:
        return self._wrap(self.g.add(self._lift(other), self.i))

    def __sub__(self, other: object) -> Node:
        return self._wrap(self.g.sub(self.i, self._lift(other)))

    def __rsub__(self, other: object) -> Node:
        return self._wrap(self.g.sub(self._lift(other), self.i))

    def __mul__(self, other: object) -> Node:
        return self._wrap(self.g.mul(self.i, self._lift(other)))

    def __rmul__(self, other: object) -> Node:
        return self._wrap(self.g.mul(self._lift(other), self.i))

    def __truediv__(self, other: object) -> Node:
        return self._wrap(self.g.div(self.i, self._lift(other)))

    def __rtruediv__(self, other: object) -> Node:
        return self._wrap(self.g.div(self._lift(other), self.i))

    def __neg__(self) -> Node:
        return self._wrap(self.g.neg(self.i))

    def __pos__(self) -> Node:
        return self

    @property
    def is_zero(self) -> bool:
        return self.i == self.g.zero

    def __repr__(self) -> str:
        return f"Node({self.i})"


def dot(a: Sequence[Node], b: Sequence[Node]) -> Node:
    """Inner product, skipping structural zeros."""
    g = a[0].g
    return Node(g, g.total(g.mul(x.i, y.i) for x, y in zip(a, b, strict=True)))


def squared_norm(a: Sequence[Node]) -> Node:
    return dot(a, a)

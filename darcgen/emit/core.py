"""The emission core: a contract function of a Design as a straight-line program.

Hash-consing in :mod:`darcgen.graph` already did the common-subexpression elimination, so the
core only decides how each node of a function's shared program appears in text:

* a node that is a named quantity of method.md (``design.named``; the first name wins; entry j
  of a vector quantity is ``<name>_<j>``) becomes an assignment to that name, so generated code
  reads z_1, alpha_1, D_2, beta_2 ... like method.md;
* any other node that is printed more than once becomes a temporary ``t<N>``, numbered in the
  order of the program (so the numbering is deterministic);
* a node printed once is inlined into its single consumer, unless its expression would nest
  deeper than :data:`MAX_DEPTH` operations (long sums of large designs): then it is a
  temporary too, which keeps lines readable and the printers' recursion bounded;
* a leaf (an input of the contract) stays a symbol that each backend prints as an array access.

The expressions are unevaluated SymPy built by :meth:`Graph.to_sympy`, so they keep the graph's
binary structure and evaluation order; :func:`classify` reads that encoding back, for the
printers (:mod:`darcgen.emit.printing`) and for the emitted operation count.
"""

from __future__ import annotations

import functools
import re
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import jinja2
import sympy

from .._version import __version__
from ..design import Design, Quantity
from ..exceptions import DarcgenError
from ..graph import CONST, PROJ, SELECT, SYM, Graph
from ..shape import Shape

#: The contract's functions, in the order every backend emits them.
FUNCTIONS = ("rhs", "law", "init_chain")

#: What each part of the parameter vector P is (contract.md), for comments and tables.
PARAM_DOCS = {
    "k_obs": "observer gain k_1 .. k_n (det(sI - A0) Hurwitz)",
    "theta_min": "lower end of the box of theta",
    "theta_max": "upper end of the box of theta",
    "gamma": "adaptation gain, diagonal of Gamma",
    "w": "robust weights W",
    "delta": "bound of the lumped disturbance in the y' channel",
    "f": "f_1 .. f_N",
    "g": "g_1 .. g_N",
    "kappa": "kappa_1 .. kappa_N",
    "d": "d_1 .. d_N",
    "r": "r_1 .. r_N",
    "d_lambda": "d_l .. d_0 of D(s)",
}

#: Kinds returned by :func:`classify`.
LEAF, NUMBER, ADD, SUB, MUL, DIV, NEG, CHOICE = (
    "leaf", "number", "add", "sub", "mul", "div", "neg", "choice",
)  # fmt: skip

#: How often a PROJ or SELECT prints each argument (Graph.to_sympy's Piecewise): an argument
#: printed more than once must be a symbol, or its whole expression would be repeated.
_PRINT_USES = {PROJ: (2, 1, 1, 3), SELECT: (2, 1)}

#: Deepest expression an assignment may have before a subexpression becomes a temporary. The
#: VCM shapes stay below it (at most 35 for (4,1,3)); (8,2,6) would reach 794.
MAX_DEPTH = 40

_C_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


class EmitError(DarcgenError, ValueError):
    """A request the emitters cannot honour (a bad name, an unknown language, ...)."""


@dataclass(frozen=True)
class Leaf:
    """An input of the contract: ``group`` ("x", "y", "yr", "q", "P") and the index in it.

    For P, ``field`` and ``offset`` locate the entry in the params struct (``P->k_obs[0]``).
    """

    group: str
    index: int
    name: str
    field: str = ""
    offset: int = 0


@dataclass(frozen=True)
class Assignment:
    """``symbol = expr``; ``kind`` is "named" (a method.md quantity) or "temp"."""

    symbol: sympy.Symbol
    expr: sympy.Expr
    kind: str


@dataclass
class Program:
    """One contract function as a straight-line program (backend independent).

    Attributes
    ----------
    function
        "rhs", "law" or "init_chain".
    assignments
        In dependency order.
    outputs
        Output name -> one expression per entry (a symbol of an assignment, a leaf, a number
        or an inlined expression), in contract order.
    leaves
        The input leaves the program reads, by symbol.
    op_count
        Operations in the emitted text, counted from the expressions (see :func:`count_ops`).
    design_op_count
        ``design.op_count(function)``: the shared graph's count, an upper bound of op_count.
    """

    function: str
    assignments: list[Assignment]
    outputs: dict[str, list[sympy.Expr]]
    leaves: dict[sympy.Symbol, Leaf]
    op_count: int
    design_op_count: int

    @property
    def groups_used(self) -> set[str]:
        """Input groups the program reads (the C backend voids the others)."""
        return {leaf.group for leaf in self.leaves.values()}


@dataclass(frozen=True)
class Backend:
    """A target language: its ``--lang`` name, a one-line summary for ``--help``, its renderer
    and the file names it writes for a design name (so an output directory can be checked)."""

    lang: str
    summary: str
    render: Callable[[EmitContext], dict[str, str]]
    files: Callable[[str], list[str]]


@dataclass
class EmitContext:
    """What every backend renders from: the design, its programs and the preamble."""

    design: Design
    name: str
    programs: dict[str, Program]
    preamble: list[str]
    float_build: bool = False

    @property
    def shape(self) -> Shape:
        return self.design.shape


# -- names and leaves ---------------------------------------------------------------------------


def check_name(name: str) -> str:
    """Return ``name`` if it can prefix C identifiers and name a Python module, else raise."""
    if not _C_IDENTIFIER.fullmatch(name):
        raise EmitError(
            f"name {name!r} must be a C identifier "
            "(letters, digits and '_', not starting with a digit)"
        )
    return name


def quantity_names(design: Design) -> dict[int, str]:
    """Graph node -> name, for every operation node that is (an entry of) a named quantity.

    The first name wins. Leaves and constants keep their own spelling: an entry of omega that
    is the input lambda_2 stays lambda_2 everywhere.
    """
    g = design.graph
    names: dict[int, str] = {}
    for quantity in design.named.values():
        for j, node in enumerate(quantity.nodes):
            if g.op[node.i] not in (CONST, SYM):
                names.setdefault(node.i, entry_name(quantity, j))
    return names


def entry_name(quantity: Quantity, j: int) -> str:
    """``<name>_<j>`` for entry j of a vector quantity, the name itself for a scalar."""
    return f"{quantity.name}_{j}" if quantity.is_vector else quantity.name


def leaf_table(design: Design) -> dict[int, Leaf]:
    """Graph node -> Leaf, for every input of the contract (x, y, yr, q, P)."""
    fields = {}
    for fname, sl in design.shape.param_slices.items():
        for j in range(sl.start, sl.stop):
            fields[j] = (fname, j - sl.start)
    table: dict[int, Leaf] = {}
    for group, nodes in design.inputs.groups().items():
        for j, node in enumerate(nodes):
            fname, offset = fields[j] if group == "P" else ("", 0)
            table[node.i] = Leaf(group, j, str(design.graph.value[node.i]), fname, offset)
    return table


# -- the program ----------------------------------------------------------------------------------


def build_program(design: Design, function: str) -> Program:
    """The straight-line program of one contract function (see the module docstring).

    Parameters
    ----------
    design : Design
        A derived design.
    function : str
        One of :data:`FUNCTIONS`.

    Returns
    -------
    Program

    Raises
    ------
    EmitError
        Unknown function, or the graph reaches a symbol that is not a contract input.
    """
    if function not in design.outputs:
        raise EmitError(f"unknown function {function!r}; expected one of {', '.join(FUNCTIONS)}")
    g = design.graph
    out_nodes = {key: [n.i for n in group] for key, group in design.outputs[function].items()}
    flat = [a for group in out_nodes.values() for a in group]
    nodes = g.reachable(flat)
    uses = _print_uses(g, nodes, flat)
    leaves, names = leaf_table(design), quantity_names(design)
    symbol_of: dict[int, sympy.Symbol] = {}
    used_leaves: dict[sympy.Symbol, Leaf] = {}
    assignments: list[Assignment] = []
    depth: dict[int, int] = {}  # of the expression that prints node a (0 for a symbol)
    temps = 0
    for a in nodes:
        op = g.op[a]
        if op == SYM:
            if a not in leaves:
                raise EmitError(f"{function} depends on {g.value[a]!r}, not a contract input")
            symbol = sympy.Symbol(leaves[a].name)
            symbol_of[a], used_leaves[symbol] = symbol, leaves[a]
            continue
        depth[a] = 1 + max((depth.get(b, 0) for b in g.args[a]), default=-1)
        if op != CONST and (a in names or uses[a] > 1 or depth[a] >= MAX_DEPTH):
            depth[a] = 0
            if a in names:
                kind, name = "named", names[a]
            else:
                kind, name, temps = "temp", f"t{temps}", temps + 1
            expr = _expression(g, a, symbol_of)
            symbol_of[a] = sympy.Symbol(name)
            assignments.append(Assignment(symbol_of[a], expr, kind))
    _check_unique(assignments, used_leaves)
    outputs = {
        key: [symbol_of[a] if a in symbol_of else _expression(g, a, symbol_of) for a in group]
        for key, group in out_nodes.items()
    }
    emitted = [x.expr for x in assignments] + [e for group in outputs.values() for e in group]
    program = Program(
        function=function,
        assignments=assignments,
        outputs=outputs,
        leaves=used_leaves,
        op_count=count_ops(emitted),
        design_op_count=design.op_count(function),
    )
    if program.op_count > program.design_op_count:  # inlining duplicated work: a bug here
        raise AssertionError(f"{function}: {program.op_count} operations emitted, "
                             f"{program.design_op_count} in the graph")  # fmt: skip
    return program


def build_programs(design: Design) -> dict[str, Program]:
    """:func:`build_program` for every contract function, in :data:`FUNCTIONS` order."""
    return {fn: build_program(design, fn) for fn in FUNCTIONS}


def _print_uses(g: Graph, nodes: Sequence[int], outputs: Sequence[int]) -> dict[int, int]:
    uses = dict.fromkeys(nodes, 0)
    for a in nodes:
        weights = _PRINT_USES.get(g.op[a], (1,) * len(g.args[a]))
        for b, w in zip(g.args[a], weights, strict=True):
            uses[b] += w
    for a in outputs:
        uses[a] += 1
    return uses


def _expression(g: Graph, a: int, symbol_of: dict[int, sympy.Symbol]) -> sympy.Expr:
    """SymPy of node ``a`` with every already assigned node or leaf as a symbol.

    Only the boundary of ``a``'s inlined subtree is passed to to_sympy, so building all the
    expressions of a program costs time linear in its size.
    """
    boundary: dict[int, sympy.Expr] = {}
    stack = list(g.args[a])
    while stack:
        b = stack.pop()
        if b in symbol_of:
            boundary[b] = symbol_of[b]
        else:
            stack.extend(g.args[b])
    return g.to_sympy(a, boundary)


def _check_unique(assignments: list[Assignment], leaves: dict[sympy.Symbol, Leaf]) -> None:
    seen = {leaf.name for leaf in leaves.values()}
    for x in assignments:
        if x.symbol.name in seen:
            raise EmitError(f"name {x.symbol.name!r} is assigned twice or shadows an input")
        seen.add(x.symbol.name)


# -- reading the encoding back ------------------------------------------------------------------


def classify(expr: sympy.Basic) -> tuple[str, tuple[sympy.Basic, ...]]:
    """The graph operation an expression of :meth:`Graph.to_sympy` stands for, and its operands.

    to_sympy writes SUB as ``Add(a, Mul(-1, b))``, NEG as ``Mul(-1, a)`` and DIV as
    ``Mul(a, Pow(b, -1))``. A bare ``Pow(b, -1)`` is never a node of its own, which makes the
    encoding unambiguous: ``Mul(-1, Pow(b, -1))`` is the DIV ``-1 / b``, never a NEG.

    Returns
    -------
    (kind, operands)
        kind is one of LEAF, NUMBER, ADD, SUB, MUL, DIV, NEG, CHOICE (a PROJ or SELECT, whose
        arguments are symbols by construction).

    Raises
    ------
    EmitError
        The expression is not of that form (it was built some other way).
    """
    if isinstance(expr, sympy.Symbol):
        return LEAF, ()
    if isinstance(expr, sympy.Rational):
        return NUMBER, ()
    if isinstance(expr, sympy.Piecewise):
        return CHOICE, ()
    args = expr.args
    if len(args) == 2:
        a, b = args
        if isinstance(expr, sympy.Mul):
            if _is_reciprocal(b):
                return DIV, (a, b.base)
            if a == -1:
                return NEG, (b,)
            return MUL, (a, b)
        if isinstance(expr, sympy.Add):
            if isinstance(b, sympy.Mul) and len(b.args) == 2 and b.args[0] == -1 and not (
                _is_reciprocal(b.args[1])
            ):
                return SUB, (a, b.args[1])
            return ADD, (a, b)
    raise EmitError(f"cannot emit {expr!r}: not an expression of Graph.to_sympy")


def _is_reciprocal(expr: sympy.Basic) -> bool:
    return isinstance(expr, sympy.Pow) and expr.exp == -1


def count_ops(exprs: Iterable[sympy.Basic]) -> int:
    """Operations as printed: one per ADD, SUB, MUL, DIV, NEG, PROJ or SELECT."""
    total = 0
    stack = list(exprs)
    while stack:
        kind, operands = classify(stack.pop())
        if kind not in (LEAF, NUMBER):
            total += 1
            stack.extend(operands)
    return total


# -- the preamble -------------------------------------------------------------------------------


def cli_command(
    shape: Shape,
    name: str,
    langs: Sequence[str],
    *,
    float_build: bool = False,
    out: str | None = None,
) -> str:
    """The ``darcgen`` command line that regenerates these files (recorded in their headers)."""
    words = ["darcgen", "--order", str(shape.n), "--rel-degree", str(shape.rho),
             "--dynamic-order", str(shape.k)]  # fmt: skip
    if shape.p:
        words += ["--disturbance-basis", str(shape.p), "--disturbance-degree", str(shape.l)]
    if float_build:
        words.append("--float")
    words += ["--lang", ",".join(langs), "--name", name]
    if out is not None:
        words += ["--out", out]
    return " ".join(words)


def preamble(design: Design, name: str, command: str) -> list[str]:
    """The "generated by darcgen ... do not edit" lines every file starts with (no timestamp,
    so that regenerating an unchanged design reproduces its files byte for byte)."""
    s = design.shape
    dims = ", ".join(str(v) for v in s.as_dict().values())
    return [
        f"{name}: D-ARC controller of shape (n, rho, k, p, l) = ({dims}); "
        f"backstepping steps N = {s.nsteps}.",
        f"Generated by darcgen {__version__}; do not edit. Regenerate with:",
        f"    {command}",
    ]


# -- templates ----------------------------------------------------------------------------------


def templates_dir() -> Path:
    """``darcgen/templates`` of an installed wheel (force-included), else the source tree's
    top-level ``templates/`` (an editable install)."""
    package = Path(__file__).resolve().parent.parent
    for candidate in (package / "templates", package.parent / "templates"):
        if candidate.is_dir():
            return candidate
    raise EmitError(f"darcgen's templates are missing next to {package} (broken installation)")


@functools.cache
def _environment() -> jinja2.Environment:
    return jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(templates_dir())),
        undefined=jinja2.StrictUndefined,
        trim_blocks=True,
        lstrip_blocks=True,
        keep_trailing_newline=True,
        autoescape=False,
    )


def render_template(template: str, **context: object) -> str:
    """Render ``templates/<template>`` in the strict environment (an undefined name raises)."""
    return _environment().get_template(template).render(**context)

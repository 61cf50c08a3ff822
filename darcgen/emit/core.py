"""The emission core: a contract function of a Design as a straight-line program.

:meth:`Design.straight_line` already pruned the function's program to what its outputs reach
and ran ``sympy.cse`` once over it; the core only decides how each assignment appears in text:

* a binding under a name of method.md (z_1, alpha_1, D_2, beta_2, ...; entry j of a vector
  quantity is ``<name>_<j>``) keeps that name, so generated code reads like method.md;
* every other assignment is a temporary: ``t<N>`` an intermediate or adjoint of the derivation
  (numbered in binding order), ``s<N>`` a subexpression that cse found (numbered by cse, which
  orders canonically), so the names are deterministic;
* an input of the contract stays a symbol that each backend prints as an array access.

The printers (:mod:`darcgen.emit.printing`) are SymPy's own, so anything SymPy can print
(sqrt, tanh, exp, ...) can be emitted.
"""

from __future__ import annotations

import functools
import keyword
import re
import shlex
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import jinja2
import sympy

from .._version import __version__
from ..design import FUNCTION_OUTPUTS, Design
from ..exceptions import EmitError
from ..shape import Shape

#: The contract's functions, in the order every backend emits them.
FUNCTIONS = tuple(FUNCTION_OUTPUTS)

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

_C_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")

#: Keywords of C99/C11 (and C23's, so a newer compiler still takes the code) and the C
#: standard headers' stems: ``<name>.h`` next to the code would shadow ``<math.h>`` under -I.
_C_RESERVED = frozenset("""
    auto break case char const continue default do double else enum extern float for goto if
    inline int long register restrict return short signed sizeof static struct switch typedef
    union unsigned void volatile while _Alignas _Alignof _Atomic _Bool _Complex _Generic
    _Imaginary _Noreturn _Static_assert _Thread_local alignas alignof bool constexpr false
    nullptr static_assert thread_local true typeof typeof_unqual
    assert complex ctype errno fenv float inttypes iso646 limits locale math setjmp signal
    stdalign stdarg stdatomic stdbool stddef stdint stdio stdlib stdnoreturn string tgmath
    threads time uchar wchar wctype
""".split())

#: Names the generated files already use, and what for (case-folded, as ``<NAME>_`` macros are).
_TAKEN = {
    "numpy": "the module the generated Python imports (NAME.py would import itself)",
    "dg": "the prefix of the C harness and driver (dg_real, DG_OK)",
}

#: A backslash, a control character or one outside ASCII: unsafe in every language.
_ALWAYS_UNSAFE = r"[^\x20-\x5b\x5d-\x7e]"

#: Per target language, the characters of user text that :func:`escape` writes as ``\xNN``:
#: besides those always unsafe, in a C comment the second character of ``/*``, ``*/`` and
#: ``??`` (a trigraph), in a Python docstring a double quote, in a Markdown HTML comment the
#: characters of tags, entities and code spans.
_UNSAFE = {lang: re.compile(f"{_ALWAYS_UNSAFE}|{extra}") for lang, extra in (
    ("c", r"(?<=/)\*|(?<=\*)/|(?<=\?)\?"), ("python", '"'), ("markdown", "[<>&`]"))}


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
        or an expression), in contract order.
    leaves
        The input leaves the program reads, by symbol.
    op_count
        Operations in the emitted expressions (``sympy.count_ops``), equal to
        ``design.op_count(function)``.
    """

    function: str
    assignments: list[Assignment]
    outputs: dict[str, list[sympy.Expr]]
    leaves: dict[sympy.Symbol, Leaf]
    op_count: int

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
    """Return ``name`` if it can prefix C identifiers and name a Python module, else raise.

    A leading ``_`` makes reserved C identifiers (``_rhs`` at file scope, ``_X_H``), a ``__``
    reserved C++ ones (the header is C++-includable) and so does a trailing ``_`` (``a__rhs``).
    """
    if not _C_IDENTIFIER.fullmatch(name):
        raise EmitError(
            f"name {name!r} must be a C identifier "
            "(letters, digits and '_', not starting with a digit)"
        )
    if name.startswith("_") or name.endswith("_") or "__" in name:
        raise EmitError(f"name {name!r} makes reserved C identifiers: start and end it with a "
                        "letter or digit and use no '__'")  # fmt: skip
    if name in _C_RESERVED or keyword.iskeyword(name):
        raise EmitError(f"name {name!r} is a C or Python keyword or a C standard header; "
                        f"choose another (for example darc_{name})")  # fmt: skip
    if name.lower() in _TAKEN:
        raise EmitError(f"name {name!r} is taken by {_TAKEN[name.lower()]}; "
                        f"choose another (for example darc_{name})")  # fmt: skip
    return name


def leaf_table(design: Design) -> dict[sympy.Symbol, Leaf]:
    """Input symbol -> Leaf, for every input of the contract (x, y, yr, q, P)."""
    fields = {}
    for fname, sl in design.shape.param_slices.items():
        for j in range(sl.start, sl.stop):
            fields[j] = (fname, j - sl.start)
    table: dict[sympy.Symbol, Leaf] = {}
    for group, symbols in design.inputs.groups().items():
        for j, symbol in enumerate(symbols):
            fname, offset = fields[j] if group == "P" else ("", 0)
            table[symbol] = Leaf(group, j, symbol.name, fname, offset)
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
        Unknown function, or the program reads a symbol that is not a contract input.
    """
    if function not in design.outputs:
        raise EmitError(f"unknown function {function!r}; expected one of {', '.join(FUNCTIONS)}")
    line = design.straight_line(function)
    assignments = [
        Assignment(symbol, expr, "named" if design.program.is_named(symbol) else "temp")
        for symbol, expr in line.assignments
    ]
    flat = iter(line.outputs)
    outputs = {key: [next(flat) for _ in group] for key, group in design.outputs[function].items()}
    exprs = [a.expr for a in assignments] + [e for group in outputs.values() for e in group]
    used = _check_symbols(function, assignments, exprs, leaf_table(design))
    return Program(
        function=function,
        assignments=assignments,
        outputs=outputs,
        leaves=used,
        op_count=line.op_count,
    )


def build_programs(design: Design) -> dict[str, Program]:
    """:func:`build_program` for every contract function, in :data:`FUNCTIONS` order."""
    return {fn: build_program(design, fn) for fn in FUNCTIONS}


def _check_symbols(function: str, assignments: list[Assignment], exprs: list[sympy.Expr],
                   leaves: dict[sympy.Symbol, Leaf]) -> dict[sympy.Symbol, Leaf]:
    """The leaves the program reads; every assigned name once, never an input's name, and
    every other symbol an input of the contract."""
    seen = {leaf.name for leaf in leaves.values()}
    assigned = set()
    for x in assignments:
        if x.symbol.name in seen:
            raise EmitError(f"name {x.symbol.name!r} is assigned twice or shadows an input")
        seen.add(x.symbol.name)
        assigned.add(x.symbol)
    used: dict[sympy.Symbol, Leaf] = {}
    for symbol in sorted({s for e in exprs for s in e.free_symbols} - assigned, key=str):
        if symbol not in leaves:
            raise EmitError(f"{function} depends on {symbol.name!r}, not a contract input")
        used[symbol] = leaves[symbol]
    return used


# -- the preamble -------------------------------------------------------------------------------


def cli_command(
    shape: Shape,
    name: str,
    langs: Sequence[str],
    *,
    float_build: bool = False,
    out: str | None = None,
    zero: Sequence[str] = (),
) -> str:
    """The ``darcgen`` command line that regenerates these files (recorded in their headers)."""
    words = ["darcgen", "--order", str(shape.n), "--rel-degree", str(shape.rho),
             "--dynamic-order", str(shape.k)]  # fmt: skip
    if shape.p:
        words += ["--disturbance-basis", str(shape.p), "--disturbance-degree", str(shape.l)]
    if zero:
        words += ["--zero", ",".join(zero)]
    if float_build:
        words.append("--float")
    words += ["--lang", ",".join(langs), "--name", name]
    if out is not None:
        words += ["--out", out]
    return shlex.join(words)


def escape(text: str, lang: str) -> str:
    """``text`` as printable ASCII that cannot end or alter the comment or docstring of
    ``lang`` ("c", "python", "markdown") it is written into.

    Each unsafe character becomes ``\\xNN`` (``\\uNNNN``, ``\\UNNNNNNNN`` beyond Latin-1),
    the escape of Python and C, so the text still reads as what it was; in Python the
    docstring's value is ``text`` itself, except for what Python 3.13's compiler would refuse
    or change there: a lone surrogate (what an undecodable byte of a path becomes,
    U+DC80..U+DCFF; the module would not import) and a tab (expanded to spaces). Those are
    spelled ``\\x5cuNNNN`` and ``\\x5cx09``, so the docstring holds the characters of their
    escape, on every Python. No backslash is left bare, so none ends a line.
    """
    return _UNSAFE[lang].sub(lambda m: _escaped(m.group(), lang), text)


def _escaped(char: str, lang: str) -> str:
    code = ord(char)
    spelled = "\\x5c" if lang == "python" and (code == 0x09 or 0xD800 <= code <= 0xDFFF) \
        else "\\"  # fmt: skip
    if code < 0x100:
        return f"{spelled}x{code:02x}"
    return f"{spelled}u{code:04x}" if code < 0x10000 else f"\\U{code:08x}"


def preamble(design: Design, name: str, command: str) -> list[str]:
    """The "generated by darcgen ... do not edit" lines every file starts with (no timestamp,
    so that regenerating an unchanged design reproduces its files byte for byte)."""
    s = design.shape
    dims = ", ".join(str(v) for v in s.as_dict().values())
    fixed = ([f"Gains fixed at 0 in the law: {', '.join(design.zero)} (check_params refuses a P "
              "with such an entry nonzero)."] if design.zero else [])  # fmt: skip
    return [
        f"{name}: D-ARC controller of shape (n, rho, k, p, l) = ({dims}); "
        f"backstepping steps N = {s.nsteps}.",
        *fixed,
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
    """The templates' environment; a user string reaches generated text only through the
    filters ``c_comment``, ``py_docstring`` and ``md_comment`` (:func:`escape`)."""
    env = jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(templates_dir())),
        undefined=jinja2.StrictUndefined,
        trim_blocks=True,
        lstrip_blocks=True,
        keep_trailing_newline=True,
        autoescape=False,
    )
    for filter_name, lang in (("c_comment", "c"), ("py_docstring", "python"),
                              ("md_comment", "markdown")):  # fmt: skip
        env.filters[filter_name] = functools.partial(escape, lang=lang)
    return env


def render_template(template: str, **context: object) -> str:
    """Render ``templates/<template>`` in the strict environment (an undefined name raises)."""
    return _environment().get_template(template).render(**context)

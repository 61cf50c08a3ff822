"""C99 backend: the design as ``<name>.h`` and ``<name>.c`` (contract.md, "C").

Firmware code: no heap, no globals, no recursion, no VLAs. The D-ARC law is pure arithmetic, so
it needs no library call; <math.h> is included only when a program calls a math function. The
real type is ``double``, or ``float`` for a float build, where every literal carries an ``F``
suffix and every math function its ``f`` form, so that nothing is promoted to double.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from fractions import Fraction

import numpy as np
import sympy
from sympy.codegen.ast import float32, real
from sympy.printing.c import C99CodePrinter

from ..discretization import DISCRETE_DOCS, discrete_slices, nd
from ..shape import Shape
from ..symbolic import count_ops
from .core import PARAM_DOCS, Backend, EmitContext, Leaf, Program, render_template
from .printing import (
    PrintedProgram,
    ProgramPrinterMixin,
    choices,
    is_product_power,
    leaf_access,
    print_program,
)
from .step import CONSTANTS, FUSED_OPS, fused

#: Where each output of a contract function goes; None: the function returns it.
TARGETS: dict[str, dict[str, str | None]] = {
    "rhs": {"xdot": "xdot[{j}]", "u": "*u", "z": "z[{j}]"},
    "law": {"u_k": None},
    "init_chain": {"x_out": "x_out[{j}]"},
    "prepare": {CONSTANTS: "D->c[{j}]"},
    "step": {"u": "const {T} out_u", "dtheta": "const {T} out_dtheta_{j}",
             "u_k": "const {T} out_v"},
}

#: Output arguments of each function, after the common (P, x, y, yr, q).
OUT_ARGS = {"rhs": ["{T} *xdot", "{T} *u", "{T} *z"], "law": [], "init_chain": ["{T} *x_out"]}

#: The arguments each group of leaves arrives in (the prepared constants: in D).
GROUP_ARGS = {"P": "P", "x": "x", "y": "y", "yr": "yr", "q": "q", CONSTANTS: "D", "ts": "D"}

DOCS = {
    "rhs": "xdot: controller state derivative (theta_hat projected, last u-chain entry u^(k));\n"
           " * *u: the plant input now; z: z_1 .. z_N.",
    "law": "u^(k), the highest input derivative, as the law gives it (no projection).",
    "init_chain": "x_out: a copy of x with the u-chain set so that z_{rho+1} .. z_N = 0.",
    "prepare": "D->c: the constants of P (and D->ts) that _step reads instead of computing\n"
            " * them every sample. Call it once after filling the rest of D (and again whenever P\n"
            " * or D changes); a D it has not prepared makes _step's result meaningless.",
    "prepare_none": "Nothing: this design's steps evaluate rhs and read D's matrices only\n"
            " * (D has no block c); kept so that every design has the same API.",
    "discrete_size": "{NAME}_ND, the reals of D: for a caller that holds the compiled code but\n"
            " * not this header (a loader sizing the D it passes to _prepare).",
    "step": "One sample: *u = the plant input for the coming interval (at the current x, y); then\n"
            " * x advances by D's sample period: the law evaluated once at x (as one straight-\n"
            " * line program of its own when the design has at most {fused} operations, else by\n"
            " * rhs), the linear states (eta, lambda, Psi, u-chain) by D's\n"
            " * exact update for y, q and the law held, theta_hat by Euler with T Gamma tau, then\n"
            " * clamped into [theta_min, theta_max] (a NaN entry to theta_max), which gives\n"
            " * what the projected rate would. D must have been through {name}_prepare. The\n"
            " * firmware's sampling-interrupt entry point. Returns {NAME}_OK, or {NAME}_EINPUT\n"
            " * (a non-finite y, yr or q, or a D->ts that is non-finite or <= 0) or\n"
            " * {NAME}_ESTATE (the update would make x or u\n"
            " * non-finite): then x is left as it was and *u holds the plant input x's u-chain\n"
            " * says (0 when k = 0 or it is not finite), and the next good sample continues\n"
            " * from there. P is not checked here: call {name}_check_params once before the\n"
            " * first step.",
    "step_rk4": "_step's guards and clamp around the former update: x advances by dt, one\n"
            " * classical RK4 step of rhs (four evaluations) with y, yr, q held; for comparison.",
    "step_rk4_compensated": "_step_rk4 with _step_compensated's summation of the update.",
    "check_params": "{NAME}_OK if the step functions can run with P, else the code of the first\n"
            " * rule it breaks, in this order: a non-finite entry (the code of its field), an\n"
            " * empty box, a b_m interval through 0, a gain of the wrong sign.",
    "step_compensated": "_step with compensated (Kahan) summation of the state update, computed\n"
            " * as _step computes it (the same program, D through {name}_prepare): xc holds\n"
            " * the low-order part x has lost (NX reals, zero before the first sample, owned by\n"
            " * the caller). Rounding of x's small update is biased when x moves\n"
            " * slowly, so in float it accumulates like a disturbance; with xc it does not. Build\n"
            " * without -ffast-math (it would optimise the compensation away; the .c refuses it).",
}  # fmt: skip

#: What D's block of prepared constants holds.
CONSTANTS_DOC = ("the step's constants of P (and T): filled by _prepare, not by "
                 "darcgen.discretization")

#: Status codes of ``_check_params`` and the step functions (contract.md, "Status codes"):
#: (suffix, value, meaning), the header's documentation of each.
STATUS = [
    ("OK", 0, "valid P; a step taken"),
    ("EBOX", 1, "theta_min_j < theta_max_j fails, or a box end is non-finite"),
    ("EBM", 2, "the b_m interval [theta_min, theta_max] contains 0 (b_hat_m, b_low divide)"),
    ("EGAIN", 3, "f or r not > 0, gamma, w, delta, g, kappa or d negative (or nonzero where the"
                 " law fixed it at 0), or a design constant non-finite"),
    ("EOBS", 4, "an observer gain k_obs is non-finite"),
    ("EINPUT", 5, "step: y, yr or q non-finite, or dt non-finite or <= 0; x unchanged"),
    ("ESTATE", 6, "step: the update gives a non-finite x or u; x unchanged"),
]  # fmt: skip

#: The rule code a non-finite entry of each P field breaks (other fields: EGAIN).
FINITE_CODES = {"k_obs": "EOBS", "theta_min": "EBOX", "theta_max": "EBOX"}

#: Gains that must be > 0 and those that must be >= 0 (certificates.validate).
POSITIVE, NONNEGATIVE = ("f", "r"), ("gamma", "w", "delta", "g", "kappa", "d")

#: Line length the signatures are wrapped to.
WIDTH = 100

#: A program of more operations than this is split into parts of :data:`PART_OPS` run one
#: after the other (0: none is; bench/bench_emit.py sets 0 to measure the unsplit file): gcc -O2
#: takes time superlinear in a function's size. 4,000 keeps the firmware shapes up to (4,1,3)
#: (1,888 operations) one function each, without the loads and stores of a scratch array.
CHUNK_OPS = 4000

#: Operations per part of a split program at most (one assignment bigger than this stays
#: whole). With each value stored and loaded where it is computed and used (:class:`Part`),
#: gcc -O2 on the (6,2,4) file takes 31 s CPU in parts of 4,000, 24 s of 2,000, 19 s of 1,000
#: and 18 s of 500, clang 24, 21 and 15 s (4,000, 1,000, 500; method.md §11 "Cost").
PART_OPS = 500

#: The inputs every function receives, in signature order.
INPUTS = ("P", "x", "y", "yr", "q")


class CPrinter(ProgramPrinterMixin, C99CodePrinter):
    """C99 printer: literals and math functions of the build's real type, a Piecewise (the
    projection, b_low) as one-line ternaries."""

    def __init__(self, leaf_access: dict[sympy.Symbol, str], float_build: bool) -> None:
        settings: dict[str, object] = {"type_aliases": {real: float32}} if float_build else {}
        super().__init__(leaf_access, settings)
        self.float_build = float_build

    def literal(self, value: Fraction) -> str:
        if self.float_build:
            return f"{np.float32(float(value))}F"
        return repr(float(value))

    def _print_Piecewise(self, expr: sympy.Piecewise) -> str:
        pairs, other = choices(expr)
        text = self._print(other)
        for cond, value in reversed(pairs):
            text = f"({self._print(cond)} ? {self._print(value)} : {text})"
        return text

    def _print_And(self, expr: sympy.Basic) -> str:
        """Parenthesised: gcc's -Wparentheses (an error with -Werror) wants && inside ||."""
        return "(" + " && ".join(self._print(a) for a in expr.args) + ")"


def uses_math(programs: dict[str, Program]) -> bool:
    """Whether any program calls a function of <math.h> (sqrt, tanh, pow, ...)."""
    exprs = [a.expr for p in programs.values() for a in p.assignments]
    exprs += [e for p in programs.values() for group in p.outputs.values() for e in group]
    return any(_calls_math(node) for e in exprs for node in sympy.preorder_traversal(e))


def _calls_math(node: sympy.Basic) -> bool:
    if isinstance(node, sympy.Piecewise):
        return False
    if isinstance(node, sympy.Pow):
        return not is_product_power(node)
    return isinstance(node, sympy.Function)


@dataclass(frozen=True)
class Part:
    """A run of consecutive assignments of a program, emitted as one function: the values that
    later parts read leave it through the scratch array ``w`` (owned by the contract function's
    stack frame), the values of earlier parts enter it from there.

    Each value is loaded from ``w`` just before its first use and stored right after it is
    computed, so that no value stays live across the part for a load or store at its ends:
    register allocation, which dominates gcc's time on big straight-line functions, then sees
    short live ranges.
    """

    lines: list[tuple[str, str, int | None]]  # (local, code, slot it is stored to or None)
    unused: list[str]  # inputs (of the function's) the part does not read
    op_count: int


def split(program: Program, printed: PrintedProgram, limit: int,
          inputs: tuple[str, ...] = INPUTS, after: int = 0) -> tuple[list[Part], int]:
    """``program`` as parts of at most ``limit`` operations each (0: one part), the last of them
    also computing the outputs and leaving room for ``after`` operations of the function's
    own that follow the program, and the number of scratch slots they share; ``inputs`` are
    the arguments every part receives (of :data:`GROUP_ARGS`' values).

    A slot is reused from the part after the last one that loads its value (a part loads a
    value where it first needs it, possibly after its own stores).
    """
    exprs = [a.expr for a in program.assignments]
    outputs = [e for group in program.outputs.values() for e in group]
    bounds = (_bounds([count_ops([e]) for e in exprs], count_ops(outputs) + after, limit)
              if limit > 0 else [(0, len(exprs))])  # one part: no sizes to count
    defined = {a.symbol: c for c, (start, stop) in enumerate(bounds)
               for a in program.assignments[start:stop]}  # fmt: skip
    reads, groups = [], []
    for c, (start, stop) in enumerate(bounds):
        free = set().union(*(e.free_symbols for e in exprs[start:stop]),
                           *(e.free_symbols for e in outputs if c == len(bounds) - 1))
        reads.append({s for s in free if defined.get(s, c) < c})
        groups.append({GROUP_ARGS[program.leaves[s].group] for s in free if s in program.leaves})
    last_read = {s: c for c, symbols in enumerate(reads) for s in symbols}
    slot: dict[sympy.Symbol, int] = {}
    free_slots: list[int] = []
    nslots = 0
    parts = []
    for c, (start, stop) in enumerate(bounds):
        lines: list[tuple[str, str, int | None]] = []
        pending = set(reads[c])
        last = c == len(bounds) - 1
        needs = [e.free_symbols for e in exprs[start:stop]]
        needs.append(set().union(*(e.free_symbols for e in outputs)) if last else set())
        for j, need in enumerate(needs):
            for s in sorted(need & pending, key=str):
                lines.append((s.name, f"w[{slot[s]}]", None))
            pending -= need
            if j == len(needs) - 1:
                break
            a = program.assignments[start + j]
            stored = None
            if a.symbol in last_read:
                if not free_slots:
                    free_slots.append(nslots)
                    nslots += 1
                stored = slot[a.symbol] = free_slots.pop()
            lines.append((a.symbol.name, printed.assignments[start + j][1], stored))
        free_slots += [slot[s] for s in reads[c] if last_read[s] == c]
        free_slots.sort(reverse=True)
        calls_parts = last and c > 0  # the contract function passes every input on
        parts.append(Part(
            lines=lines,
            unused=[] if calls_parts else [g for g in inputs if g not in groups[c]],
            op_count=count_ops(exprs[start:stop] + (outputs if last else [])),
        ))  # fmt: skip
    return parts, nslots


def _bounds(sizes: list[int], tail: int, limit: int) -> list[tuple[int, int]]:
    """Greedy ``(start, stop)`` runs of ``sizes`` of at most ``limit`` in total (a bigger item
    alone), the last run with room for ``tail`` more (possibly empty)."""
    if limit <= 0:
        return [(0, len(sizes))]
    bounds, start, total = [], 0, 0
    for j, size in enumerate(sizes):
        if total and total + size > limit:
            bounds.append((start, j))
            start, total = j, 0
        total += size
    if total and total + tail > limit:
        bounds.append((start, len(sizes)))
        start = len(sizes)
    bounds.append((start, len(sizes)))
    return bounds


def _spell(leaf: Leaf) -> str:
    if leaf.group == "y":
        return "y"
    if leaf.group == "P":
        return "P->delta" if leaf.field == "delta" else f"P->{leaf.field}[{leaf.offset}]"
    if leaf.group == CONSTANTS:
        return f"D->c[{leaf.index}]"
    if leaf.group == "ts":
        return "D->ts"
    return f"{leaf.group}[{leaf.index}]"


def signature(ret: str, name: str, args: list[str]) -> str:
    """``ret name(args)``, wrapped to :data:`WIDTH` with continuation lines under the '('."""
    head = f"{ret} {name}("
    lines, line = [], head
    for i, arg in enumerate(args):
        piece = arg + (", " if i + 1 < len(args) else ")")
        if len(line) + len(piece.rstrip()) > WIDTH and line.strip() != head.strip():
            lines.append(line.rstrip())
            line = " " * len(head)
        line += piece
    lines.append(line)
    return "\n".join(lines)


def render(ctx: EmitContext) -> dict[str, str]:
    """``{<name>.h: text, <name>.c: text}``."""
    s, name = ctx.shape, ctx.name
    real = "float" if ctx.float_build else "double"
    hoisted = fused(ctx.programs["rhs"], s)
    programs = dict(ctx.programs)
    if hoisted is not None:
        programs.update(prepare=hoisted.prepare, step=hoisted.step)
    printer = CPrinter(leaf_access(programs, _spell), ctx.float_build)
    common = [f"const {name}_params *P", "const {T} *x", "{T} y", "const {T} *yr", "const {T} *q"]
    discrete = f"const {name}_discrete *D"
    functions = [_function(ctx, fn, program, printer,
                           [a.format(T=real) for a in common + OUT_ARGS[fn]])
                 for fn, program in ctx.programs.items()]  # fmt: skip
    prepare_args = [common[0], f"{name}_discrete *D"]
    if hoisted is None:  # nothing to prepare: the step evaluates rhs
        nc, step_body = 0, None
        functions.append({"name": "prepare", "doc": DOCS["prepare_none"],
                          "signature": signature("void", f"{name}_prepare", prepare_args),
                          "parts": [], "body": Part([], ["P", "D"], 0), "outputs": [],
                          "op_count": 0})  # fmt: skip
    else:
        nc = len(hoisted.prepare.outputs[CONSTANTS])
        functions.append(_function(ctx, "prepare", hoisted.prepare, printer, prepare_args,
                                   ("P", "D")))  # fmt: skip
        step_body = _function(ctx, "step", hoisted.step, printer, [],
                              ("P", "D", "x", "y", "yr", "q"), _finish_ops(s))  # fmt: skip
    NAME = name.upper()
    signals = [a.format(T=real) for a in common[2:]]
    steps = {}
    for key, exact, comp in (("step", True, False), ("step_compensated", True, True),
                             ("step_rk4", False, False), ("step_rk4_compensated", False, True)):
        args = [common[0], *([discrete] if exact else []), f"{real} *x",
                *([f"{real} *xc"] if comp else []), *signals,
                *([] if exact else [f"{real} dt"]), f"{real} *u"]  # fmt: skip
        steps[key] = {"doc": DOCS[key].format(name=name, NAME=NAME, fused=f"{FUSED_OPS:,}"),
                      "exact": exact,
                      "signature": signature("int", f"{name}_{key}", args),
                      "dt": "D->ts" if exact else "dt",
                      "increment": f"{name}_increment" + ("_exact" if exact else "")}  # fmt: skip
    discrete_size = {"doc": DOCS["discrete_size"].format(NAME=NAME),
                     "signature": signature("int", f"{name}_discrete_size", ["void"])}
    check_params = {"doc": DOCS["check_params"].format(NAME=NAME),
                    "signature": signature("int", f"{name}_check_params",
                                           [common[0]])}  # fmt: skip
    tail = [f"{real} *dx", f"{real} *u"]
    increment = {"signature": signature("static void", f"{name}_increment",
                                        [common[0], f"const {real} *x", *signals,
                                         f"{real} dt", *tail])}  # fmt: skip
    # dx restrict: its unrolled rows then read each x and D entry once, not after every store
    increment_exact = {"signature": signature("static void", f"{name}_increment_exact",
                                              [common[0], discrete, f"const {real} *x",
                                               *signals, f"{real} *restrict dx",
                                               tail[1]])}  # fmt: skip
    context = {
        "name": name,
        "NAME": NAME,
        "math_header": uses_math(ctx.programs),
        "real": real,
        "preamble": ctx.preamble,
        "sizes": {"NX": s.nx, "NP": s.np, "NYR": s.nyr, "NQ": s.nq, "NSTEPS": s.nsteps,
                  "NTHETA": s.ntheta, "ND": nd(s) + nc, "NC": nc},  # fmt: skip
        "state_offsets": [(key.upper(), sl.start) for key, sl in s.state_slices.items()],
        "fields": [_field(key, sl, PARAM_DOCS, "P") for key, sl in s.param_slices.items()],
        "discrete_fields": [_field(key, sl, {**DISCRETE_DOCS, CONSTANTS: CONSTANTS_DOC}, "D")
                            for key, sl in discrete_fields(s, nc).items()],  # fmt: skip
        "functions": functions,
        "split": any(fn["parts"] for fn in [*functions, *([step_body] if step_body else [])]),
        "step_body": step_body,
        "step_linear": fused_update(s, real),
        "step_linear_compensated": fused_update(s, real, compensated=True),
        "step_states": [t for t, _, _ in linear_update(s, "")],
        "step_increments": [f"out_dtheta_{j}" for j in range(s.ntheta)],
        **steps,
        "increment": increment,
        "increment_exact": increment_exact,
        "check_params": check_params,
        "discrete_size": discrete_size,
        "param_rules": param_rules(s, f"{name}_finite", printer.literal(Fraction(0)),
                                   ctx.design.zero),
        "status": STATUS,
        "chain_start": s.state_slices["u_chain"].start if s.k > 0 else None,
        "linear_update": linear_update(s, "v" if s.k else "*u"),
        "chain_last": s.state_slices["u_chain"].stop - 1,
        "theta_start": s.state_slices["theta_hat"].start,
        "literal": {"half": printer.literal(Fraction(1, 2)), "two": printer.literal(Fraction(2)),
                    "six": printer.literal(Fraction(6)),
                    "zero": printer.literal(Fraction(0))},  # fmt: skip
    }
    return {
        f"{name}.h": render_template("c99/controller.h.jinja", **context),
        f"{name}.c": render_template("c99/controller.c.jinja", **context),
    }


def _function(ctx: EmitContext, fn: str, program: Program, printer: CPrinter, args: list[str],
              inputs: tuple[str, ...] = INPUTS, after: int = 0) -> dict[str, object]:
    """What the templates need of one straight-line function ``<name>_<fn>(args)``: its parts
    (when split, the last with room for ``after`` operations that follow the program), the
    body and the outputs as ``(target, code)`` (target None: returned)."""
    name, real = ctx.name, "float" if ctx.float_build else "double"
    printed = print_program(program, printer)
    outputs = []
    for key, codes in printed.outputs.items():
        target = TARGETS[fn][key]
        outputs += [(None if target is None else target.format(j=j, T=real), code)
                    for j, code in enumerate(codes)]  # fmt: skip
    limit = PART_OPS if 0 < CHUNK_OPS < program.op_count else 0
    (*parts, body), slots = split(program, printed, limit, inputs, after)
    part_args = [_ARG_DECLS[a].format(name=name, T=real) for a in (*inputs, "w")]
    helpers = [{"name": f"{name}_{fn}_part{i}", "part": part,
                "signature": signature(f"static {name.upper()}_NOINLINE void",
                                       f"{name}_{fn}_part{i}", part_args)}
               for i, part in enumerate(parts, 1)]  # fmt: skip
    return {
        "name": fn,
        "doc": DOCS.get(fn, ""),
        "signature": signature("void" if fn != "law" else real, f"{name}_{fn}", args),
        "parts": helpers,
        "call": ", ".join((*inputs, "w")),
        "scratch": max(slots, 1),
        "body": body,
        "outputs": outputs,
        "op_count": printed.op_count,
    }


#: Declarations of the arguments a part of a split function receives.
_ARG_DECLS = {"P": "const {name}_params *P", "D": "const {name}_discrete *D",
              "x": "const {T} *x", "y": "{T} y", "yr": "const {T} *yr", "q": "const {T} *q",
              "w": "{T} *w"}  # fmt: skip


def linear_update(s: Shape, held: str) -> list[tuple[int, list[str], list[str]]]:
    """The exact step's update of the linear states (method.md §11) unrolled: per entry of dx,
    the products it sums, as ``(target, late, early)``: ``late`` the product with the input the
    law holds over the sample (``held``: u, or u^(k) for k >= 1), ``early`` the products known
    before the law (y's or q's column, then the matrix row in column order). ``late + early``
    is D's input column first, then the row.

    The sizes are the shape's, so no loop, index arithmetic or scratch copy is left to the
    compiler; the entries of a_lam that are zero for every T (a u-chain entry depends on
    neither lambda nor the chain entries up to its own: the chain is a shift) are not read.
    """
    n, sl = s.n, s.state_slices
    eta, psi, lam = sl["eta"].start, sl["psi"].start, sl["lambda"].start
    chain = sl["u_chain"].start
    rows: list[tuple[int, list[str], list[str]]] = []
    filters = [(eta, "D->g_eta", "y")]
    filters += [(psi + n * b, "D->g_psi", f"q[{b}]") for b in range(s.nq)]
    for start, column, drive in filters:
        rows += [(start + i, [], [f"{column}[{i}] * {drive}"]
                  + [f"D->a_eta[{n * i + j}] * x[{start + j}]" for j in range(n)])
                 for i in range(n)]  # fmt: skip
    w = [lam + j for j in range(n)] + [chain + j for j in range(s.k)]
    for i, target in enumerate(w):
        columns = range(len(w)) if i < n else range(i + 1, len(w))
        rows.append((target, [f"D->g_lam[{i}] * {held}"],
                     [f"D->a_lam[{len(w) * i + j}] * x[{w[j]}]" for j in columns]))
    return rows


def _finish_ops(s: Shape) -> int:
    """Operations of the fused steps after their program, the compensated one's (the larger):
    the update's products and sums (:func:`fused_update`), theta_hat's increment, two
    selections and its NaN test, the finiteness sum (two per state entry and u), and Kahan's
    three per entry (dx + xc, then what the sum lost) with theta_hat's test of its selections."""
    update = sum(2 * len(late + early) for _, late, early in linear_update(s, ""))
    return update + 5 * s.ntheta + 2 * (s.nx + 1) + 3 * s.nx + s.ntheta


def fused_update(s: Shape, real: str, compensated: bool = False) -> tuple[list[str], list[str]]:
    """The linear update of :func:`linear_update` as the fused step's C lines, split into
    those before the law's program and those after it: ``xn_<i>`` = x[i] + dx[i], whole before
    the law when dx[i] does not read the law's output, else its rest summed first (``lin_<i>``)
    and the law's term added after. Left to the end, every row would start only when the
    registers are full of the law's values, and gcc reloads its x and D entries.
    ``compensated``: the lines end at ``dx_<i>``, which the template's Kahan sum adds to x."""
    before, after = [], []

    def line(target: int, terms: list[str]) -> str:
        if compensated:
            return f"const {real} dx_{target} = {' + '.join(terms)};"
        return f"const {real} xn_{target} = x[{target}] + ({' + '.join(terms)});"

    for target, late, early in linear_update(s, "out_v" if s.k else "out_u"):
        if not late:
            before.append(line(target, early))
            continue
        rest = []
        if early:
            before.append(f"const {real} lin_{target} = {' + '.join(early)};")
            rest = [f"lin_{target}"]
        after.append(line(target, late + rest))
    return before, after


def param_rules(s: Shape, finite: str, zero: str, fixed: Sequence[str] = ()
                ) -> list[dict[str, object]]:  # fmt: skip
    """The checks of ``_check_params`` in the order of certificates.validate, so that C and
    Python name the same first broken rule: each a C condition that is true for a bad entry,
    over i < size (size None: one condition, no loop), and its code; ``fixed``: the gains the
    law was derived with fixed at 0 (``Design.zero``), which P must then hold at 0."""

    def field(key: str, bad: str, code: str) -> dict[str, object]:
        sl = s.param_slices[key]
        if key == "delta":
            return {"size": None, "bad": bad.format(v="P->delta"), "code": code}
        return {"size": sl.stop - sl.start, "bad": bad.format(v=f"P->{key}[i]"), "code": code}

    rules = [field(key, f"!{finite}({{v}})", FINITE_CODES.get(key, "EGAIN"))
             for key in s.param_slices]  # fmt: skip
    rules.append({"size": s.ntheta, "bad": "!(P->theta_min[i] < P->theta_max[i])", "code": "EBOX"})
    rules.append({"size": None, "code": "EBM",
                  "bad": f"P->theta_min[{s.ib}] <= {zero} && {zero} <= P->theta_max[{s.ib}]"})
    rules += [field(key, f"{{v}} <= {zero}", "EGAIN") for key in POSITIVE]
    rules += [field(key, f"{{v}} < {zero}", "EGAIN") for key in NONNEGATIVE]
    rules += [field(key, f"{{v}} != {zero}", "EGAIN") for key in fixed]
    return rules


def discrete_fields(s: Shape, nc: int) -> dict[str, slice]:
    """Field -> slice of the C struct D: darcgen.discretization's fields, then the block of
    ``nc`` constants that ``<name>_prepare`` fills (contract.md, "The discretization D")."""
    fields = discrete_slices(s)
    return {**fields, CONSTANTS: slice(nd(s), nd(s) + nc)} if nc else fields


def _field(key: str, sl: slice, docs: dict[str, str], vector: str) -> dict[str, str]:
    """A struct field of the flat vector ``vector``: a scalar when it has one entry."""
    size = sl.stop - sl.start
    decl = key if key in ("delta", "ts") else f"{key}[{size}]"
    return {"decl": decl, "doc": f"{vector}[{sl.start}:{sl.stop}]: {docs[key]}"}


BACKEND = Backend(
    lang="c",
    summary="NAME.h and NAME.c, C99 for firmware",
    render=render,
    files=lambda name: [f"{name}.h", f"{name}.c"],
)

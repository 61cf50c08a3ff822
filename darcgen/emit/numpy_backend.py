"""NumPy backend: the design as one pure-NumPy module (contract.md, "NumPy module").

The code is scalar, C-shaped straight-line code; every input may carry a trailing batch axis
and the arithmetic broadcasts, so one call evaluates B plants. A Piecewise (the projection,
b_low) becomes ``numpy.where``, its conditions elementwise ``&`` and ``|``.
"""

from __future__ import annotations

from fractions import Fraction

import sympy
from sympy.printing.numpy import NumPyPrinter

from ..discretization import discrete_slices, nd
from .core import Backend, EmitContext, Leaf, render_template
from .printing import ProgramPrinterMixin, choices, leaf_access, print_program

#: Outputs that are one value, not a vector (returned unstacked).
SCALAR_OUTPUTS = frozenset({"u", "u_k"})

DOCS = {
    "rhs": [
        "(xdot, u, z): controller state derivative (projection applied to theta_hat, last",
        "u-chain entry = u^(k)), the plant input at this instant, the error variables z_1..z_N.",
    ],
    "law": ["u^(k), the highest input derivative, as the law gives it (no projection)."],
    "init_chain": ["A copy of x with the u-chain set so that z_{rho+1} .. z_N = 0."],
}


class ModulePrinter(ProgramPrinterMixin, NumPyPrinter):
    """NumPy printer: literals as Python floats, a Piecewise as nested ``numpy.where`` (the
    stock ``numpy.select`` and ``logical_and.reduce`` do not broadcast a batch against a
    scalar)."""

    def literal(self, value: Fraction) -> str:
        return repr(float(value))

    def _print_Piecewise(self, expr: sympy.Piecewise) -> str:
        pairs, other = choices(expr)
        where = self._module_format("numpy.where")
        text = self._print(other)
        for cond, value in reversed(pairs):
            text = f"{where}({self._print(cond)}, {self._print(value)}, {text})"
        return text

    def _print_And(self, expr: sympy.Basic) -> str:
        return "(" + " & ".join(self._print(a) for a in expr.args) + ")"

    def _print_Or(self, expr: sympy.Basic) -> str:
        return "(" + " | ".join(self._print(a) for a in expr.args) + ")"


def _spell(leaf: Leaf) -> str:
    return "y" if leaf.group == "y" else f"{leaf.group}[{leaf.index}]"


def _returns(outputs: dict[str, list[str]]) -> str:
    """How the stacked outputs are split into the contract's return value."""
    parts, start = [], 0
    for key, values in outputs.items():
        stop = start + len(values)
        parts.append(f"out[{start}]" if key in SCALAR_OUTPUTS else f"out[{start}:{stop}]")
        start = stop
    return "out" if len(parts) == 1 and not set(outputs) & SCALAR_OUTPUTS else ", ".join(parts)


def render(ctx: EmitContext) -> dict[str, str]:
    """``{<name>.py: text}``."""
    s = ctx.shape
    printer = ModulePrinter(leaf_access(ctx.programs, _spell))
    functions = []
    for fn, program in ctx.programs.items():
        printed = print_program(program, printer)
        functions.append({
            "name": fn,
            "doc": DOCS[fn],
            "assignments": printed.assignments,
            "outputs": [code for values in printed.outputs.values() for code in values],
            "returns": _returns(printed.outputs),
            "op_count": printed.op_count,
        })  # fmt: skip
    text = render_template(
        "numpy/controller.py.jinja",
        preamble=ctx.preamble,
        shape="{" + ", ".join(f'"{k}": {v}' for k, v in s.as_dict().items()) + "}",
        sizes={"NX": s.nx, "NTHETA": s.ntheta, "NYR": s.nyr, "NQ": s.nq, "NSTEPS": s.nsteps,
               "NP": s.np, "ND": nd(s)},  # fmt: skip
        state_slices=_slices(s.state_slices),
        param_slices=_slices(s.param_slices),
        discrete_slices=_slices(discrete_slices(s)),
        functions=functions,
    )
    return {f"{ctx.name}.py": text}


def _slices(slices: dict[str, slice]) -> list[tuple[str, str]]:
    return [(key, f"slice({sl.start}, {sl.stop})") for key, sl in slices.items()]


BACKEND = Backend(
    lang="numpy",
    summary="NAME.py, a pure-NumPy module",
    render=render,
    files=lambda name: [f"{name}.py"],
)

"""Markdown backend: ``equations.md``, the design for a reader (GitHub-renderable LaTeX).

Every step's quantities in terms of earlier named quantities (see :mod:`.equations`), the
operation counts of the contract's functions and the layouts of x, the signals and P.
"""

from __future__ import annotations

from .core import PARAM_DOCS, Backend, EmitContext, render_template
from .equations import equations, input_latex

FILENAME = "equations.md"

OUTPUTS = {"rhs": "xdot (NX), u, z (N)", "law": "u^(k)", "init_chain": "x (NX)"}


def _rows(slices: dict[str, slice], names: list[str]) -> list[dict[str, str]]:
    """One table row per part of a layout: index range, part name, first and last entry."""
    rows = []
    for key, sl in slices.items():
        part = names[sl.start:sl.stop]
        if not part:
            continue
        entries = ", ".join(part) if len(part) <= 2 else f"{part[0]} .. {part[-1]}"
        span = str(sl.start) if len(part) == 1 else f"{sl.start}..{sl.stop - 1}"
        rows.append({"index": span, "name": key, "size": str(len(part)), "entries": entries})
    return rows


def render(ctx: EmitContext) -> dict[str, str]:
    """``{equations.md: text}``."""
    design, s = ctx.design, ctx.shape
    x_names = [symbol.name for symbol in design.inputs.x]
    p_names = [symbol.name for symbol in design.inputs.P]
    signals = [
        {"name": "y", "size": "1", "entries": "measured output"},
        {"name": "yr", "size": str(s.nyr),
         "entries": f"y_r, y_r', ..., y_r^({s.nsteps}) (${input_latex('yr_0')}$ .. "
                    f"${input_latex(f'yr_{s.nsteps}')}$)"},
    ]  # fmt: skip
    if s.nq:
        signals.append({"name": "q", "size": str(s.nq), "entries": "disturbance basis q_1 .. q_p"})
    text = render_template(
        "markdown/equations.md.jinja",
        preamble=ctx.preamble,
        name=ctx.name,
        shape=s,
        theta_names=s.theta_names(),
        programs=[(fn, OUTPUTS[fn], p) for fn, p in ctx.programs.items()],
        state_rows=_rows(s.state_slices, x_names),
        param_rows=[{**row, "doc": PARAM_DOCS[row["name"]]}
                    for row in _rows(s.param_slices, p_names)],  # fmt: skip
        signals=signals,
        sections=equations(design),
    )
    return {FILENAME: text}


BACKEND = Backend(
    lang="md",
    summary="equations.md, the formulas in LaTeX",
    render=render,
    files=lambda name: [FILENAME],
)

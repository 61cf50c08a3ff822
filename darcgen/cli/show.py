"""``darcgen show ...``: print a design's equations (text, or LaTeX)."""

from __future__ import annotations

import argparse

from ..design import derive
from ..emit import FUNCTIONS
from ..emit.equations import equations
from ..exceptions import UsageError
from .shape_flags import add_shape_flags, shape_from, zero_from


def configure(parser: argparse.ArgumentParser) -> None:
    add_shape_flags(parser)
    parser.add_argument("--step", type=int, metavar="I", help="only backstepping step I")
    parser.add_argument("--latex", action="store_true", help="LaTeX ($$ ... $$) instead of text")


def run(options: argparse.Namespace) -> int:
    shape = shape_from(options)
    if options.step is not None and not 1 <= options.step <= shape.nsteps:
        raise UsageError(f"--step must be in 1..N = {shape.nsteps}, got {options.step}")
    design = derive(shape, zero=zero_from(options))
    counts = ", ".join(f"{fn} {design.op_count(fn)}" for fn in FUNCTIONS)
    fixed = f"; gains fixed at 0: {', '.join(design.zero)}" if design.zero else ""
    print(f"D-ARC shape (n, rho, k, p, l) = {tuple(shape.as_dict().values())}: "
          f"backstepping steps N = {shape.nsteps}; operations {counts}{fixed}")  # fmt: skip
    for section in equations(design):
        if options.step is not None and section.step != options.step:
            continue
        print(f"\n# {section.title}")
        for eq in section.equations:
            if options.latex:
                print(f"$$ {eq.latex} $$")
            else:
                for entry in eq.entries:
                    print(f"{entry.name} = {entry.text}")
    return 0


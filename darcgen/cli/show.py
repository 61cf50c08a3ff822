"""``darcgen show [CASE] ...``: print a design's equations (text, or LaTeX).

The design is a case file's (its shape and its ``[design].zero`` gains fixed at 0, what
``darcgen design CASE`` writes) or the one the shape flags ask for.
"""

from __future__ import annotations

import argparse

from ..design import derive
from ..emit import FUNCTIONS
from ..emit.equations import equations
from ..exceptions import UsageError
from ..shape import Shape
from .shape_flags import add_shape_flags, contradictions, shape_from, zero_from


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("case", metavar="CASE", nargs="?",
                        help="case file (TOML): show its design (shape and [design].zero); "
                             "else give the shape flags")  # fmt: skip
    add_shape_flags(parser, required=False)
    parser.add_argument("--step", type=int, metavar="I", help="only backstepping step I")
    parser.add_argument("--latex", action="store_true", help="LaTeX ($$ ... $$) instead of text")


def run(options: argparse.Namespace) -> int:
    shape, zero = _design(options)
    if options.step is not None and not 1 <= options.step <= shape.nsteps:
        raise UsageError(f"--step must be in 1..N = {shape.nsteps}, got {options.step}")
    design = derive(shape, zero=zero)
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


def _design(options: argparse.Namespace) -> tuple[Shape, tuple[str, ...]]:
    """The shape and the gains fixed at 0: the case file's (shape flags given beside it must
    agree with it), else the shape flags'."""
    if options.case is None:
        return shape_from(options), zero_from(options)
    from .common import load_model  # the flag form does not load the case workflow

    model = load_model(options, shape_only=True)  # a [tune] case has its design too
    wrong = contradictions(options, model.shape, model.case.zero)
    if wrong:
        raise UsageError(f"{options.case}: the shape flags contradict the case's design: "
                         f"{'; '.join(wrong)} (leave them out: the case fixes its design)")
    return model.shape, model.case.zero

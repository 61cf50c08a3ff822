"""What several subcommands share: the :class:`Command` record, the shape flags, and the flags,
paths and messages of the case-file commands."""

from __future__ import annotations

import argparse
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

from ..cases import Model
from ..cases.runs import METRICS
from ..shape import Shape


@dataclass(frozen=True)
class Command:
    """A subcommand: its help line, the function that adds its flags, and the one that runs it
    (returning the exit status)."""

    help: str
    configure: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int]


# -- shape flags -------------------------------------------------------------------------------


def add_shape_flags(parser: argparse.ArgumentParser) -> None:
    """--order, --rel-degree, --dynamic-order, --disturbance-basis, --disturbance-degree."""
    group = parser.add_argument_group("design shape (method.md)")
    group.add_argument("--order", type=int, required=True, metavar="N", help="plant order n")
    group.add_argument("--rel-degree", type=int, required=True, metavar="R",
                       help="relative degree rho of the plant (1 <= rho <= n)")
    group.add_argument("--dynamic-order", type=int, metavar="K",
                       help="dynamic order k: 0 = conventional ARC, n - rho = full D-ARC "
                            "(default n - rho)")
    group.add_argument("--disturbance-basis", type=int, default=0, metavar="P",
                       help="number p of known disturbance basis signals q (default 0)")
    group.add_argument("--disturbance-degree", type=int, default=0, metavar="L",
                       help="degree l of D(s), 0 <= l <= n - 2 (only with p > 0; default 0)")


def shape_from(options: argparse.Namespace) -> Shape:
    """The Shape the flags ask for (a ShapeError says which rule they break)."""
    n, rho = options.order, options.rel_degree
    k = n - rho if options.dynamic_order is None else options.dynamic_order
    return Shape(n, rho, k, options.disturbance_basis, options.disturbance_degree)


# -- case-file commands ------------------------------------------------------------------------


def add_case_flags(parser: argparse.ArgumentParser, samples: bool = False,
                   float_check: bool = False) -> None:  # fmt: skip
    """CASE and --out; --float for the commands that run, --samples/--jobs for the Monte Carlo."""
    parser.add_argument("case", metavar="CASE", help="case file (TOML; see darcgen.cases)")
    parser.add_argument("--out", metavar="DIR", help="output directory, replaced as a whole")
    if float_check:
        parser.add_argument("--float", dest="float_build", action="store_true",
                            help="also run the float C build (needs a C compiler) and compare")
    if samples:
        parser.add_argument("--samples", type=int, metavar="N",
                            help="number of plants (default [simulation].samples)")
        parser.add_argument("--jobs", type=int, metavar="J",
                            help="worker processes (default min(2, CPUs))")


def out_dir(options: argparse.Namespace, model: Model, suffix: str) -> Path:
    """--out, or ./generated/<case name><suffix>."""
    return Path(options.out) if options.out else Path("generated") / f"{model.case.name}{suffix}"


def file_units(model: Model) -> dict[str, str]:
    """The units the case file is written in (the units of every reported metric)."""
    u = model.units
    return {"time": u.time, "output": u.output, "input": u.input}


def format_metrics(model: Model, values: Mapping[str, float | None]) -> str:
    """``e_M = 1.234 um, ...`` in the file's units (``-`` for a missing value)."""
    unit = {"output": model.units.output, "input": model.units.input, None: ""}
    return ", ".join(f"{k} = {'-' if v is None else f'{v:.4g}'} {unit[METRICS[k]]}".rstrip()
                     for k, v in values.items())  # fmt: skip


def format_differences(values: Mapping[str, float | None], signed: bool) -> str:
    """Relative differences as percentages (``signed``: with their sign; else magnitudes)."""
    spec = "+.3f" if signed else ".3f"
    return ", ".join(f"{k} {'-' if v is None else format(100 * v, spec) + ' %'}"
                     for k, v in values.items())  # fmt: skip


def describe(model: Model) -> None:
    """Print the case's one-line summary: plant order, reduction, shape, internal units."""
    u, s = model.units, model.shape
    reduced = f", reduced to order {s.n}" if model.case.reduction else ""
    print(f"{model.case.name}: plant of order {model.truth.nstates}{reduced}; shape (n, rho, k) "
          f"= ({s.n}, {s.rho}, {s.k}), N = {s.nsteps}, NP = {s.np}; internal units "
          f"{u.internal_time}/{u.internal_output}/{u.internal_input}")  # fmt: skip

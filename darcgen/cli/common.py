"""What the subcommands beyond generate and show share: bounded integer flags, and for the
case-file ones (design, simulate, montecarlo) their flags, output paths and messages."""

from __future__ import annotations

import argparse
import os
from collections.abc import Callable, Mapping
from pathlib import Path

from ..analysis.executor import require_cluster
from ..cases import Case, Model, load
from ..cases.runs import METRICS, RESOLUTION, warn_limits
from ..exceptions import UsageError
from .shape_flags import add_force_flag, directory
from .simulation_flags import SIMULATION_FLAGS, add_simulation_flags, simulation_overrides


def bounded(low: int, high: int | None = None) -> Callable[[str], int]:
    """An argparse ``type``: an integer in low..high (argparse's error line names the range)."""
    span = f"in {low}..{high}" if high is not None else f">= {low}"

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be an integer {span}, got {text!r}") from None
        if value < low or (high is not None and value > high):
            raise argparse.ArgumentTypeError(f"must be an integer {span}, got {value}")
        return value

    return parse


# -- case-file commands ------------------------------------------------------------------------


def add_case_flags(parser: argparse.ArgumentParser, suffix: str, samples: bool = False,
                   float_check: bool = False) -> None:  # fmt: skip
    """CASE, --out (default ./generated/<case name><suffix>, :func:`out_dir`) and --force
    (every case command derives its design), the sampled loop's [simulation] flags; --float
    for the commands that run, --samples/--jobs for the Monte Carlo."""
    parser.add_argument("case", metavar="CASE", help="case file (TOML; see darcgen.cases)")
    parser.add_argument("--out", type=directory, metavar="DIR",
                        help=f"output directory, replaced as a whole (default "
                             f"./generated/<case name>{suffix})")  # fmt: skip
    parser.set_defaults(out_suffix=suffix)
    add_force_flag(parser)
    add_simulation_flags(parser)
    if float_check:
        parser.add_argument("--float", dest="float_build", action="store_true",
                            help="also run the float C build (needs a C compiler) and compare")
    if samples:
        parser.add_argument("--samples", type=int, metavar="N",
                            help="number of plants (default [simulation].samples)")
        add_executor_flags(parser)


def add_executor_flags(parser: argparse.ArgumentParser) -> None:
    """--jobs and --scheduler: where the independent runs go (darcgen.analysis.executor)."""
    parser.add_argument("--jobs", type=int, metavar="J",
                        help="worker processes (default min(2, CPUs))")
    parser.add_argument("--scheduler", metavar="ADDRESS",
                        help="run on a Dask distributed cluster (tcp://host:port) instead of "
                             "local processes; needs darcgen[cluster]")


def jobs(options: argparse.Namespace) -> int:
    """--jobs, checked, defaulting to min(2, CPUs); with --scheduler, Dask checked installed."""
    count = min(2, os.cpu_count() or 1) if options.jobs is None else options.jobs
    if count < 1:
        raise UsageError(f"--jobs must be >= 1, got {count}")
    if options.scheduler is not None:
        require_cluster()
    return count


def load_case(options: argparse.Namespace) -> Case:
    """The case file with the command line's [simulation] keys (its name in messages and
    records then says which flags gave them)."""
    given = simulation_overrides(options)
    return load(options.case, {"simulation": given} if given else None, _via(given))


def case_label(options: argparse.Namespace) -> str:
    """CASE as given, with the [simulation] flags that replaced its keys, for a report."""
    via = _via(simulation_overrides(options))
    return f"{options.case} (with {via})" if via else options.case


def _via(given: Mapping[str, object]) -> str:
    return " ".join(f"{SIMULATION_FLAGS[key][0]} {value}" for key, value in given.items())


def load_model(options: argparse.Namespace, *, shape_only: bool = False) -> Model:
    """The case file's model with the command line's [simulation] keys, its design shape refused
    before any derivation when its predicted cost exceeds the limits and --force is not given
    (Shape.check_cost); a sampled loop that b_m ties above the sampling rate, and a mode outside
    RK4's stability region, are warned about (runs.warn_limits). ``shape_only`` (a command that
    needs the design, not its gains): a [tune] case without [gains] is built on the tuner's
    starting gains, of which nothing is warned."""
    from ..cases.tune import load_for_tuning  # the tuner's modules only when asked for

    case = load_case(options)
    tuning = shape_only and not case.gains and case.tune is not None
    model = load_for_tuning(case) if tuning else case.build()
    model.shape.check_cost(options.force)
    warn_limits(model, gains=not tuning)
    return model


def out_dir(options: argparse.Namespace, model: Model) -> Path:
    """--out, or ./generated/<case name><suffix> (the suffix add_case_flags gave, which its
    --help names)."""
    if options.out:
        return Path(options.out)
    return Path("generated") / f"{model.case.name}{options.out_suffix}"


def file_units(model: Model) -> dict[str, str]:
    """The units the case file is written in (the units of every reported metric)."""
    u = model.units
    return {"time": u.time, "output": u.output, "input": u.input}


def _unit(model: Model, key: str) -> str:
    """The file unit metric ``key`` is reported in ("" for a ratio)."""
    return {"output": model.units.output, "input": model.units.input,
            "time": model.units.time, None: ""}[METRICS[key]]  # fmt: skip


def format_metrics(model: Model, values: Mapping[str, float | None]) -> str:
    """``e_M = 1.234 um, ...`` in the file's units (``-`` for a missing value)."""
    return ", ".join(f"{k} = {'-' if v is None else f'{v:.4g}'} {_unit(model, k)}".rstrip()
                     for k, v in values.items())  # fmt: skip


def format_differences(model: Model, relative: Mapping[str, float | None],
                       absolute: Mapping[str, float | None], signed: bool) -> str:  # fmt: skip
    """Float-vs-double differences: a percentage where ``relative`` has one, the difference in
    file units where ``absolute`` has one (a double value below the resolution, darcgen.cases.
    runs.compare), both for a Monte Carlo's worst; ``signed``: with their sign, else
    magnitudes; ``-`` for neither."""
    sign = "+" if signed else ""

    def one(key: str) -> str:
        rel, ab = relative[key], absolute[key]
        parts = [] if rel is None else [f"{100 * rel:{sign}.3f} %"]
        parts += [] if ab is None else [f"{ab:{sign}.3g} {_unit(model, key)}".rstrip()]
        return " / ".join(parts) or "-"

    text = ", ".join(f"{k} {one(k)}" for k in relative)
    if any(v is not None for v in absolute.values()):
        text += (f" (a difference in file units: the double value is below {RESOLUTION:.0e} "
                 "of its scale, the move, u_max or the horizon)")  # fmt: skip
    return text


def describe(model: Model) -> None:
    """Print the case's one-line summary: plant order, reduction, shape, internal units."""
    u, s = model.units, model.shape
    reduced = ", designed on [design_model]" if model.case.design_model else ""
    lag = model.case.sampler_lag
    bound = model.reduction_bound
    reduced += (f", reduced to order {s.n - bool(lag)} (" + (
        f"error bound {bound:.4g} {u.output}/{u.input})" if bound is not None else
        "no error bound: [reduction].fastest_zero removed a zero of a part on the axis)")
        if model.case.reduction is not None else "")  # fmt: skip
    reduced += f", behind the sampler lag tau = {lag:.4g} {u.time}" if lag else ""
    print(f"{model.case.name}: plant of order {model.truth.nstates}{reduced}; shape (n, rho, k) "
          f"= ({s.n}, {s.rho}, {s.k}), N = {s.nsteps}, NP = {s.np}; internal units "
          f"{u.internal_text()}")  # fmt: skip

"""The ``darcgen`` command line.

``darcgen [generate] --order N --rel-degree R ...`` derives a design and writes its NumPy module,
C pair and equations; ``darcgen show ...`` prints the equations. Subcommands live in
:data:`COMMANDS` (name -> :class:`Command`); :func:`register` adds one, and an argument list that
does not start with a subcommand's name is a ``generate``.

Every deliberate failure is a :class:`~darcgen.exceptions.DarcgenError`: :func:`main` prints it
as one ``error: ...`` line on stderr and returns 2 (``--debug`` re-raises it with its traceback).
Command-line mistakes are UsageErrors, so they take the same path.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from . import __version__
from .design import derive
from .emit import BACKENDS, check_name, cli_command, output_files, parse_langs, render
from .emit.core import FUNCTIONS
from .emit.equations import equations
from .emit.output import stale_files, write_tree
from .exceptions import DarcgenError
from .shape import Shape

DEFAULT_COMMAND = "generate"


class UsageError(DarcgenError, ValueError):
    """A malformed command line."""


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is an exception (one ``error:`` line), not an exit."""

    def error(self, message: str) -> None:  # type: ignore[override]
        raise UsageError(message)


@dataclass(frozen=True)
class Command:
    """A subcommand: its help line, the function that adds its flags, and the one that runs it
    (returning the exit status)."""

    help: str
    configure: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int]


COMMANDS: dict[str, Command] = {}


def register(name: str, help: str, configure: Callable[[argparse.ArgumentParser], None],
             run: Callable[[argparse.Namespace], int]) -> None:  # fmt: skip
    """Add subcommand ``name`` (``darcgen name ...``).

    ``configure(parser)`` adds its flags (:func:`add_shape_flags` gives the shape flags);
    ``--debug`` and ``--version`` are added to every subcommand by :func:`main`. ``run(options)``
    returns the exit status and raises a DarcgenError for anything the user must fix.
    """
    COMMANDS[name] = Command(help, configure, run)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line ``argv`` (default ``sys.argv[1:]``); return the exit status."""
    args = list(sys.argv[1:] if argv is None else argv)
    name = args[0] if args and args[0] in COMMANDS else DEFAULT_COMMAND
    if args and args[0] == name:
        args = args[1:]
    try:
        parser = _parser(name)
        try:
            options = parser.parse_args(args)
        except SystemExit as exc:  # --help, --version
            return int(exc.code or 0)
        return COMMANDS[name].run(options)
    except (DarcgenError, OSError) as exc:  # an OSError that escaped a check: still one line
        if "--debug" in args:
            raise
        message = exc if isinstance(exc, DarcgenError) else f"{exc.strerror}: {exc.filename}"
        print(f"error: {message}", file=sys.stderr)
        return 2


def _parser(name: str) -> argparse.ArgumentParser:
    command = COMMANDS[name]
    others = [f"  {n:10s} {c.help}" for n, c in COMMANDS.items() if n != DEFAULT_COMMAND]
    parser = _Parser(
        prog="darcgen" if name == DEFAULT_COMMAND else f"darcgen {name}",
        description=command.help,
        epilog=("subcommands (darcgen <subcommand> --help):\n" + "\n".join(others)
                if name == DEFAULT_COMMAND and others else None),  # fmt: skip
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    command.configure(parser)
    parser.add_argument("--debug", action="store_true", help="show tracebacks of errors")
    parser.add_argument("--version", action="version", version=f"darcgen {__version__}")
    return parser


# -- shape flags (shared) -----------------------------------------------------------------------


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


def default_name(shape: Shape, float_build: bool) -> str:
    """``darc_<tag>`` (e.g. darc_n4r1k3), with ``_float`` for a float build."""
    return f"darc_{shape.tag}" + ("_float" if float_build else "")


# -- generate -----------------------------------------------------------------------------------


def _configure_generate(parser: argparse.ArgumentParser) -> None:
    add_shape_flags(parser)
    out = parser.add_argument_group("output")
    langs = "; ".join(f"{b.lang}: {b.summary}" for b in BACKENDS.values())
    out.add_argument("--lang", default=",".join(BACKENDS), metavar="LANGS",
                     help=f"comma-separated languages ({langs}; default {','.join(BACKENDS)})")
    out.add_argument("--float", action="store_true",
                     help="C in float instead of double (F literals, no double promotion)")
    out.add_argument("--name", metavar="NAME",
                     help="C identifier: module name, C prefix and file stem "
                          "(default darc_<tag>, e.g. darc_n4r1k3; _float appended with --float)")
    out.add_argument("--out", metavar="DIR",
                     help="output directory, replaced as a whole (default ./generated/NAME)")
    out.add_argument("--check", action="store_true",
                     help="write nothing; exit 1 and name each file in --out that differs "
                          "from a fresh render")


def _run_generate(options: argparse.Namespace) -> int:
    start = time.perf_counter()
    shape = shape_from(options)
    langs = parse_langs(options.lang)
    name = check_name(options.name or default_name(shape, options.float))
    out = Path(options.out) if options.out else Path("generated") / name
    design = derive(shape)
    command = cli_command(shape, name, langs, float_build=options.float, out=options.out)
    files = render(design, name, langs, float_build=options.float, command=command)
    owned = output_files(name, list(BACKENDS))
    if options.check:
        problems = stale_files(files, out, owned)
        for line in problems:
            print(f"stale: {line}", file=sys.stderr)
        if not problems:
            print(f"up to date: {out} ({len(files)} files)")
        return 1 if problems else 0
    write_tree(files, out, owned)
    counts = ", ".join(f"{fn} {design.op_count(fn)}" for fn in FUNCTIONS)
    print(f"{name}: shape (n, rho, k, p, l) = {tuple(shape.as_dict().values())}, "
          f"backstepping steps N = {shape.nsteps}")  # fmt: skip
    print(f"  states NX = {shape.nx}, parameters NP = {shape.np}, NYR = {shape.nyr}, "
          f"NQ = {shape.nq}")  # fmt: skip
    print(f"  operations: {counts}")
    print(f"  wrote {out}: {', '.join(files)}")
    print(f"  in {time.perf_counter() - start:.2f} s (derivation {design.derive_seconds:.3f} s)")
    return 0


# -- show ---------------------------------------------------------------------------------------


def _configure_show(parser: argparse.ArgumentParser) -> None:
    add_shape_flags(parser)
    parser.add_argument("--step", type=int, metavar="I", help="only backstepping step I")
    parser.add_argument("--latex", action="store_true", help="LaTeX ($$ ... $$) instead of text")


def _run_show(options: argparse.Namespace) -> int:
    shape = shape_from(options)
    if options.step is not None and not 1 <= options.step <= shape.nsteps:
        raise UsageError(f"--step must be in 1..N = {shape.nsteps}, got {options.step}")
    design = derive(shape)
    counts = ", ".join(f"{fn} {design.op_count(fn)}" for fn in FUNCTIONS)
    print(f"D-ARC shape (n, rho, k, p, l) = {tuple(shape.as_dict().values())}: "
          f"backstepping steps N = {shape.nsteps}; operations {counts}")  # fmt: skip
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


register(DEFAULT_COMMAND, "Derive a D-ARC controller and write it as NumPy, C99 and equations.",
         _configure_generate, _run_generate)  # fmt: skip
register("show", "Print a design's equations (text, or LaTeX with --latex).",
         _configure_show, _run_show)  # fmt: skip


def _configure_vcm(parser: argparse.ArgumentParser) -> None:
    from .study import configure_parser

    configure_parser(parser)


def _run_vcm(options: argparse.Namespace) -> int:
    from .study import main as run_study

    return run_study(options)


register("vcm", "Run the seed paper's VCM study: reduction, comparison, Monte Carlo, report.",
         _configure_vcm, _run_vcm)  # fmt: skip

# Commands of later pipeline stages register themselves on import.
from . import case_cli  # noqa: E402,F401 - design, simulate, montecarlo

"""The ``darcgen`` command line: the subcommand registry, argparse, the one error handler.

``darcgen [generate] --order N --rel-degree R ...`` derives a design and writes its NumPy module,
C pair and equations; the other subcommands are in :data:`COMMANDS` (name -> :class:`Command`),
one module each, and an argument list that does not start with a subcommand's name is a
``generate``.

Every deliberate failure is a :class:`~darcgen.exceptions.DarcgenError`: :func:`main` prints it
as one ``error: ...`` line on stderr and returns 2 (``--debug`` re-raises it with its traceback).
Command-line mistakes are UsageErrors, so they take the same path.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import types
from collections.abc import Sequence
from dataclasses import dataclass

from .._version import __version__
from ..exceptions import DarcgenError, UsageError

DEFAULT_COMMAND = "generate"


@dataclass(frozen=True)
class Command:
    """A subcommand: its help line and the module that implements it, which defines
    ``configure(parser)`` (its flags) and ``run(options) -> exit status``.

    The module is imported only when its subcommand is used, so ``darcgen --order 4 ...`` never
    loads the simulator, python-control or matplotlib.
    """

    help: str
    module: str

    def implementation(self) -> types.ModuleType:
        return importlib.import_module(self.module)


#: Every subcommand, in the order ``darcgen --help`` lists them.
COMMANDS: dict[str, Command] = {
    DEFAULT_COMMAND: Command("Derive a D-ARC controller and write it as NumPy, C99 and equations.",
                             "darcgen.cli.generate"),
    "show": Command("Print a design's equations (text, or LaTeX with --latex).",
                    "darcgen.cli.show"),
    "vcm": Command("Run the seed paper's VCM study: reduction, comparison, Monte Carlo, report.",
                   "darcgen.cli.vcm"),
    "design": Command("Design from a case file: code, C parameters, certificates.",
                      "darcgen.cli.design"),
    "simulate": Command("Simulate a case file's closed loop once: metrics and a plot.",
                        "darcgen.cli.simulate"),
    "montecarlo": Command("Monte Carlo runs of a case file over its plant family.",
                          "darcgen.cli.montecarlo"),
    "tune": Command("Find D-ARC gains for a case file ([tune]): a tuned case and a report.",
                    "darcgen.cli.tune"),
    "baseline": Command("Tune a classical PID-lead design for a case file beside its D-ARC.",
                        "darcgen.cli.baseline"),
}  # fmt: skip


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is an exception (one ``error:`` line), not an exit."""

    def error(self, message: str) -> None:  # type: ignore[override]
        raise UsageError(message)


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
        return int(COMMANDS[name].implementation().run(options))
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
    command.implementation().configure(parser)
    parser.add_argument("--debug", action="store_true", help="show tracebacks of errors")
    parser.add_argument("--version", action="version", version=f"darcgen {__version__}")
    return parser

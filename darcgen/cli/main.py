"""The ``darcgen`` command line: the subcommand registry, argparse, the one error handler.

``darcgen [generate] --order N --rel-degree R ...`` derives a design and writes its NumPy module,
C pair and equations; the other subcommands are in :data:`COMMANDS` (name -> :class:`Command`),
one module each, and an argument list that does not start with a subcommand's name is a
``generate``.

Every deliberate failure is a :class:`~darcgen.exceptions.DarcgenError`: :func:`main` prints it
as one ``error: ...`` line on stderr and returns 2 (``--debug`` re-raises it with its traceback).
Command-line mistakes are UsageErrors, so they take the same path. SIGINT and SIGTERM unwind
the command as an exception (pool workers and compilers are stopped, temporaries removed, an
output transaction finishes or never starts) and end it with one ``error:`` line and the
shell's status for the signal, 130 or 143. Warnings raised on the way
to such an error (numpy's overflow on the numbers the error then names) are not shown: the error
line says what is wrong. A closed standard output (``darcgen show ... | head``) ends the command
quietly with exit status :data:`EXIT_BROKEN_PIPE` = 141, what the shell reports for a program
that SIGPIPE ended (as ``git log | head`` does).
"""

from __future__ import annotations

import argparse
import contextlib
import difflib
import importlib
import os
import signal
import sys
import threading
import types
import warnings
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

from .._version import __version__
from ..exceptions import DarcgenError, DarcgenWarning, UsageError

DEFAULT_COMMAND = "generate"
#: Exit status when standard output is closed early: 128 + SIGPIPE, as the shell reports it.
EXIT_BROKEN_PIPE = 141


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
    "simulate": Command("Simulate a case file's closed loop once: metrics, plot, time series.",
                        "darcgen.cli.simulate"),
    "montecarlo": Command("Monte Carlo runs of a case file over its plant family.",
                          "darcgen.cli.montecarlo"),
    "footprint": Command("Cycles, code size and stack of one float step (a case's own) on a "
                         "Cortex-M core.",
                         "darcgen.cli.footprint"),
    "tune": Command("Find D-ARC gains for a case file ([tune]): a tuned case and a report.",
                    "darcgen.cli.tune"),
    "baseline": Command("Tune a classical PID-lead design for a case file beside its D-ARC.",
                        "darcgen.cli.baseline"),
}  # fmt: skip


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is an exception (one ``error:`` line), not an exit."""

    def error(self, message: str) -> None:  # type: ignore[override]
        raise UsageError(message)


class _Interrupted(BaseException):
    """SIGINT or SIGTERM, raised where the command is so that it unwinds; a BaseException so
    that no ``except Exception`` on the way can swallow it."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum


_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def _interrupt(signum: int, frame: object) -> None:
    for s in _SIGNALS:  # the unwinding itself is not interrupted again
        signal.signal(s, signal.SIG_IGN)
    raise _Interrupted(signum)


@contextlib.contextmanager
def _signals_unwind() -> Iterator[None]:
    """SIGINT and SIGTERM as :class:`_Interrupted` while a command runs (main thread only: the
    one Python runs handlers in); the previous handlers afterwards."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {s: signal.signal(s, _interrupt) for s in _SIGNALS}
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line ``argv`` (default ``sys.argv[1:]``); return the exit status."""
    try:
        with _signals_unwind():
            return _main(list(sys.argv[1:] if argv is None else argv))
    except _Interrupted as exc:
        print(f"error: interrupted by {signal.Signals(exc.signum).name}; workers stopped, "
              "temporaries removed, outputs as they were or complete", file=sys.stderr)  # fmt: skip
        return 128 + exc.signum


def _main(args: list[str]) -> int:
    debug = "--debug" in args
    try:
        with warnings.catch_warnings(record=not debug) as caught:
            try:
                name, args = _subcommand(args)
                status = _run(name, args)
            finally:
                sys.stdout.flush()  # a closed pipe shows here, not at interpreter exit
        for w in caught or []:  # the run succeeded: its warnings are news
            if issubclass(w.category, DarcgenWarning):
                print(f"warning: {_one_line(str(w.message))}", file=sys.stderr)
            else:
                warnings.showwarning(w.message, w.category, w.filename, w.lineno)
        return status
    except BrokenPipeError:
        if debug:
            raise
        _discard_stdout()
        return EXIT_BROKEN_PIPE
    except (DarcgenError, OSError) as exc:  # an OSError that escaped a check: still one line
        if debug:
            raise
        message = str(exc) if isinstance(exc, DarcgenError) else f"{exc.strerror}: {exc.filename}"
        print(f"error: {_one_line(message)}", file=sys.stderr)
        return 2


def _subcommand(args: list[str]) -> tuple[str, list[str]]:
    """The subcommand ``args`` start with and the rest, or :data:`DEFAULT_COMMAND` and all of
    them when they start with a flag. Any other first word is a mistake (generate takes no
    positional argument): ``darcgen simulat case.toml`` or ``darcgen case.toml`` said
    'the following arguments are required: --order, --rel-degree'."""
    if args and args[0] in COMMANDS:
        return args[0], args[1:]
    if args and not args[0].startswith("-"):
        word, others = args[0], [n for n in COMMANDS if n != DEFAULT_COMMAND]
        close = difflib.get_close_matches(word, others, n=1)
        hint = (f"a case file goes after a subcommand, e.g. darcgen simulate {word}"
                if word.endswith(".toml") else f"the subcommands are {', '.join(others)}; "
                "without one, darcgen generates from --order and --rel-degree")  # fmt: skip
        raise UsageError(f"{word!r} is not a subcommand"
                         + (f" (did you mean {close[0]!r}?)" if close else "") + f"; {hint}")
    return DEFAULT_COMMAND, args


def _run(name: str, args: list[str]) -> int:
    parser = _parser(name)
    try:
        options = parser.parse_args(args)
    except SystemExit as exc:  # --help, --version
        return int(exc.code or 0)
    return int(COMMANDS[name].implementation().run(options))


def _one_line(message: str) -> str:
    """``message`` with its unprintable characters escaped: user text quoted in it (a flag, a key
    with a newline or a form feed) cannot break the one error line."""
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in message)


def _discard_stdout() -> None:
    """Point the closed standard output at /dev/null, so that exiting flushes nothing into it."""
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):  # not a real file (a test's StringIO)
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, fd)
    os.close(devnull)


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

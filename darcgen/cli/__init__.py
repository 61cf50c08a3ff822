"""The ``darcgen`` command line (:mod:`darcgen.cli.main`), one module per subcommand."""

from .main import COMMANDS, Command, main

__all__ = ["COMMANDS", "Command", "main"]

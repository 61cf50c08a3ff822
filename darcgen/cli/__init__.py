"""The ``darcgen`` command line (:mod:`darcgen.cli.main`), one module per subcommand."""

from .common import Command
from .main import COMMANDS, main

__all__ = ["COMMANDS", "Command", "main"]

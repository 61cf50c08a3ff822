"""``python -m darcgen``: the command line of :mod:`darcgen.cli`."""

from .cli import main

raise SystemExit(main())

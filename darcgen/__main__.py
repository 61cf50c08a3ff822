"""``python -m darcgen``: the command line of :mod:`darcgen.cli`."""

from .cli.main import main

raise SystemExit(main())

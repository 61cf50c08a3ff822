"""darcgen: dynamic adaptive robust backstepping (D-ARC) controllers, derived and emitted."""

__version__ = "0.1.0"

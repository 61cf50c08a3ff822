"""Exception hierarchy: every error darcgen raises on purpose is a DarcgenError.

All of them live here, so any stage can raise or catch them without importing a later one.

The CLI turns a DarcgenError into one ``error: ...`` line and exit code 2; anything else is a bug.
A DarcgenWarning (not refused, but the user should know) becomes one ``warning: ...`` line.
"""


class DarcgenError(Exception):
    """Root of all deliberate darcgen errors."""


class ShapeError(DarcgenError, ValueError):
    """An impossible design shape (n, rho, k, p, l)."""


class ParameterError(DarcgenError, ValueError):
    """A numeric parameter vector or value that violates a rule of method.md."""


class CaseError(DarcgenError, ValueError):
    """A malformed or inconsistent case file (names the file, key and rule)."""


class FileError(DarcgenError, OSError):
    """A file or directory given to the API that cannot be read or written (errno, filename)."""


class OutputError(DarcgenError, OSError):
    """An output that cannot be written."""


class CompilerError(DarcgenError, RuntimeError):
    """A C compiler that is missing or rejected generated code."""


class DriverError(DarcgenError, RuntimeError):
    """The driver failed at run time (for a sanitizer build: a report, quoted in the message)."""


class ArgumentError(DarcgenError, TypeError):
    """A public API function called with an argument of the wrong type (names the parameter)."""


class UsageError(DarcgenError, ValueError):
    """A malformed command line."""


class EmitError(DarcgenError, ValueError):
    """A request the emitters cannot honour (a bad name, an unknown language, ...)."""


class DarcgenWarning(UserWarning):
    """Something darcgen does not refuse but a run may not survive (a sampled loop b_m ties
    above the sampling rate): one ``warning: ...`` line on the command line, not Python's
    ``file:line: UserWarning`` with a source line the user never wrote."""

"""darcgen: dynamic adaptive robust backstepping (D-ARC) controllers, derived and emitted.

The public Python API, the same pipeline the ``darcgen`` command runs::

    >>> import darcgen
    >>> design = darcgen.derive(darcgen.Shape(n=4, rho=1, k=1))   # SymPy: design.law, ...
    >>> files = darcgen.render(design, "vcm", ["numpy", "c"])      # {filename: text}
    >>> darcgen.write(files, "out/vcm")                            # all files or none
    >>> ctl = darcgen.build_controller(design.shape, "vcm")        # compiled C (or NumPy)
    >>> model = darcgen.load_case("my_plant.toml").build()          # a case file's numbers
    >>> res = darcgen.simulate(model.truth, ctl, model.P, 0.02, 1e-5)

Every name is imported on first use (PEP 562), so ``import darcgen`` costs almost nothing and a
user who only derives never loads the simulator or python-control. Errors raised on purpose are
:class:`DarcgenError` subclasses (ValueError, OSError or RuntimeError as they fit).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from ._version import __version__

#: public name -> (module, attribute), in pipeline order.
_API: dict[str, tuple[str, str]] = {
    "Shape": ("darcgen.shape", "Shape"),
    "reduce": ("darcgen.reduction", "reduce"),
    "derive": ("darcgen.design", "derive"),
    "Design": ("darcgen.design", "Design"),
    "certify": ("darcgen.certificates", "certify"),
    "render": ("darcgen.emit", "render"),
    "write": ("darcgen.emit.output", "write_tree"),
    "build_controller": ("darcgen.pipeline", "build_controller"),
    "load_controller": ("darcgen.pipeline", "load_controller"),
    "simulate": ("darcgen.simulation", "simulate"),
    "SimulationResult": ("darcgen.simulation", "SimulationResult"),
    "load_case": ("darcgen.cases", "load"),
    "DarcgenError": ("darcgen.exceptions", "DarcgenError"),
    "ShapeError": ("darcgen.exceptions", "ShapeError"),
    "ParameterError": ("darcgen.exceptions", "ParameterError"),
    "CaseError": ("darcgen.exceptions", "CaseError"),
    "OutputError": ("darcgen.exceptions", "OutputError"),
    "CompilerError": ("darcgen.exceptions", "CompilerError"),
    "EmitError": ("darcgen.exceptions", "EmitError"),
}

__all__ = [  # the keys of _API (a test holds them equal), written out for tools that read it
    "__version__", "Shape", "reduce", "derive", "Design", "certify", "render", "write",
    "build_controller", "load_controller", "simulate", "SimulationResult", "load_case",
    "DarcgenError", "ShapeError", "ParameterError", "CaseError", "OutputError", "CompilerError",
    "EmitError",
]  # fmt: skip

if TYPE_CHECKING:  # what type checkers and IDEs see; the same objects as __getattr__ returns
    from .cases import load as load_case
    from .certificates import certify
    from .design import Design, derive
    from .emit import render
    from .emit.output import write_tree as write
    from .exceptions import (
        CaseError,
        CompilerError,
        DarcgenError,
        EmitError,
        OutputError,
        ParameterError,
        ShapeError,
    )
    from .pipeline import build_controller, load_controller
    from .reduction import reduce
    from .shape import Shape
    from .simulation import SimulationResult, simulate


def __getattr__(name: str) -> Any:
    try:
        module, attribute = _API[name]
    except KeyError:
        raise AttributeError(f"module 'darcgen' has no attribute {name!r}") from None
    value = getattr(importlib.import_module(module), attribute)
    globals()[name] = value  # later look-ups skip this function
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))

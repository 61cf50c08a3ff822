"""darcgen: dynamic adaptive robust backstepping (D-ARC) controllers, derived and emitted.

The public Python API, the same pipeline the ``darcgen`` command runs::

    >>> import darcgen
    >>> design = darcgen.derive(darcgen.Shape(n=4, rho=1, k=1))   # SymPy: design.law, ...
    >>> files = darcgen.render(design, "vcm", ["numpy", "c"])      # {filename: text}
    >>> darcgen.write(files, "out/vcm")                            # all files or none
    >>> ctl = darcgen.build_controller(design.shape, "vcm")        # compiled C (or NumPy)
    >>> model = darcgen.load_case("my_plant.toml").build()          # a case file's numbers
    >>> res = darcgen.simulate(model.truth, ctl, model.P, 0.02, 1e-5)
    >>> rows, summary, _ = darcgen.montecarlo(model, samples=20, jobs=2)  # its plant family
    >>> tuned = darcgen.tune("my_plant.toml", Path("state.pkl"), budget=200)  # its [tune]
    >>> P = darcgen.gain_parameters(shape, theta_min, theta_max, gains)  # P, no case file

Every name is imported on first use (PEP 562), so ``import darcgen`` costs almost nothing and a
user who only derives never loads the simulator or python-control. Errors raised on purpose are
:class:`DarcgenError` subclasses (ValueError, TypeError, OSError or RuntimeError as they fit).
Each function here checks its arguments against its annotations before it runs, so a wrong type
is an :class:`ArgumentError` naming the parameter, not an AttributeError from deep inside.
"""

from __future__ import annotations

import collections.abc
import functools
import importlib
import inspect
import numbers
import types
import typing
from collections.abc import Callable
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
    "gain_parameters": ("darcgen.cases.model", "gain_parameters"),
    "load_case": ("darcgen.cases", "load"),
    "montecarlo": ("darcgen.cases.runs", "montecarlo"),
    "tune": ("darcgen.cases.tune", "tune"),
    "DarcgenError": ("darcgen.exceptions", "DarcgenError"),
    "ArgumentError": ("darcgen.exceptions", "ArgumentError"),
    "ShapeError": ("darcgen.exceptions", "ShapeError"),
    "ParameterError": ("darcgen.exceptions", "ParameterError"),
    "CaseError": ("darcgen.exceptions", "CaseError"),
    "FileError": ("darcgen.exceptions", "FileError"),
    "OutputError": ("darcgen.exceptions", "OutputError"),
    "CompilerError": ("darcgen.exceptions", "CompilerError"),
    "EmitError": ("darcgen.exceptions", "EmitError"),
}

__all__ = [  # the keys of _API (a test holds them equal), written out for tools that read it
    "__version__", "Shape", "reduce", "derive", "Design", "certify", "render", "write",
    "build_controller", "load_controller", "simulate", "SimulationResult", "gain_parameters",
    "load_case", "montecarlo", "tune", "DarcgenError", "ArgumentError", "ShapeError",
    "ParameterError", "CaseError", "FileError", "OutputError", "CompilerError", "EmitError",
]  # fmt: skip

if TYPE_CHECKING:  # what type checkers and IDEs see; the same objects as __getattr__ returns
    from .cases import load as load_case
    from .cases.model import gain_parameters
    from .cases.runs import montecarlo
    from .cases.tune import tune
    from .certificates import certify
    from .design import Design, derive
    from .emit import render
    from .emit.output import write_tree as write
    from .exceptions import (
        ArgumentError,
        CaseError,
        CompilerError,
        DarcgenError,
        EmitError,
        FileError,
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
    if callable(value) and not isinstance(value, type):  # a function (or a cached one)
        value = _checked(value)
    globals()[name] = value  # later look-ups skip this function
    return value


def _checked(function: Callable[..., Any]) -> Callable[..., Any]:
    """``function``, its arguments first bound to its signature and checked against its
    annotations (the classes they name; containers one level deep); an OSError of the call (a
    file it was given) becomes a FileError, which still is one."""
    from .exceptions import ArgumentError, DarcgenError, FileError

    signature = inspect.signature(function)
    allowed = {name: _classes(p.annotation, function) for name, p in signature.parameters.items()}

    @functools.wraps(function)
    def checked(*args: Any, **kwargs: Any) -> Any:
        try:
            bound = signature.bind(*args, **kwargs)
        except TypeError as exc:
            raise ArgumentError(f"{function.__name__}(): {exc}") from None
        for name, value in bound.arguments.items():
            problem = _mismatch(value, allowed[name])
            if problem:
                raise ArgumentError(f"{function.__name__}(): {name} {problem}")
        try:
            return function(*args, **kwargs)
        except OSError as exc:
            if isinstance(exc, DarcgenError):
                raise
            raise FileError(exc.errno, exc.strerror, exc.filename) from exc

    return checked


#: A checkable annotation: alternatives, each a class and the classes of its items (None: any).
_Allowed = tuple[tuple[type, tuple[type, ...] | None, tuple[type, ...] | None], ...] | None


def _classes(annotation: Any, function: Callable[..., Any]) -> _Allowed:
    """The alternatives of ``annotation`` as classes, or None when it cannot be checked (Any, a
    name only known to type checkers, a protocol)."""
    if annotation is inspect.Parameter.empty:
        return None
    try:
        scope = getattr(inspect.unwrap(function), "__globals__", {})
        hint = eval(annotation, scope) if isinstance(annotation, str) else annotation
    except Exception:  # noqa: BLE001 - a TYPE_CHECKING-only name: not checkable at run time
        return None
    out = []
    for member in typing.get_args(hint) if _is_union(hint) else (hint,):
        origin, args = typing.get_origin(member) or member, typing.get_args(member)
        if member is None or member is type(None):
            origin = type(None)
        if origin is float:
            origin = numbers.Real
        if not isinstance(origin, type) or not _isinstance_works(origin):
            return None
        keys = values = None
        if args and issubclass(origin, collections.abc.Mapping):
            keys, values = _flat(args[0]), _flat(args[1])
        elif args and issubclass(origin, collections.abc.Iterable) and origin is not tuple:
            values = _flat(args[0])
        out.append((origin, keys, values))
    return tuple(out)


def _flat(hint: Any) -> tuple[type, ...] | None:
    """The plain classes of an item annotation (None when it has anything else, or is Any:
    a class since Python 3.11, which isinstance refuses)."""
    members = typing.get_args(hint) if _is_union(hint) else (hint,)
    if all(isinstance(m, type) and not typing.get_args(m) and m is not typing.Any
           for m in members):  # fmt: skip
        return tuple(members)
    return None


def _is_union(hint: Any) -> bool:
    return typing.get_origin(hint) in (typing.Union, types.UnionType)


def _isinstance_works(cls: type) -> bool:
    try:
        isinstance(None, cls)
    except TypeError:  # a protocol that is not runtime-checkable
        return False
    return cls is not typing.Any


def _mismatch(value: Any, allowed: _Allowed) -> str:
    """Why ``value`` fits none of the ``allowed`` alternatives ("" when it fits one)."""
    if allowed is None:
        return ""
    for cls, keys, values in allowed:
        if not isinstance(value, cls) or (cls is numbers.Real and isinstance(value, bool)):
            continue
        if isinstance(value, collections.abc.Mapping):
            bad = [k for k, v in value.items() if not _fits(k, keys) or not _fits(v, values)]
        elif isinstance(value, list | tuple) and not isinstance(value, str):
            bad = [v for v in value if not _fits(v, values)]
        else:
            bad = []
        if not bad:
            return ""
    names = list(dict.fromkeys(_name(cls) for cls, _, _ in allowed))
    if any(name.startswith("_") for name in names):  # numpy.typing.ArrayLike's own protocols
        names = ["array_like (an ndarray, a number or a list of numbers)",
                 *(["None"] if "None" in names else [])]  # fmt: skip
    return (f"must be {' or '.join(names)} (with items of the annotated types), got "
            f"{_describe(value)}")


def _fits(value: Any, classes: tuple[type, ...] | None) -> bool:
    return classes is None or isinstance(value, classes)


def _name(cls: type) -> str:
    return {type(None): "None", numbers.Real: "a real number"}.get(cls, cls.__name__)


def _describe(value: Any) -> str:
    text = repr(value)
    return f"{type(value).__name__} {text if len(text) <= 40 else text[:37] + '...'}"


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))

"""derive -> render -> build: the one place a design becomes a runnable controller.

:func:`build_controller` derives a shape, renders it and loads it (compiled C with the closed-loop
harness when a compiler exists, the rendered NumPy module otherwise), cached per process and,
through the compile cache, per machine; :func:`load_controller` does the last step for code
that is already rendered (files, paths or modules).
"""

from __future__ import annotations

import functools
import logging
import os
import types
from collections.abc import Iterable, Mapping

from .build.compiler import find_compiler
from .build.ctypes_controller import CController
from .build.identifier import CIdentifier, NumpyIdentifier
from .build.numpy_controller import NumpyController, load_module, module_from_text
from .design import derive
from .emit import render
from .emit.identify import identify_files
from .exceptions import CompilerError, ParameterError, ShapeError
from .shape import Shape

__all__ = ["build_controller", "build_identifier", "load_controller"]

log = logging.getLogger(__name__)

#: What :func:`build_controller` and :func:`load_controller` return (both satisfy the simulator's
#: :class:`~darcgen.simulation.controllers.Controller` protocol).
Runnable = CController | NumpyController


def load_controller(
    numpy_module: types.ModuleType | str | os.PathLike[str] | None = None,
    c_sources: Mapping[str, str] | Iterable[str | os.PathLike[str]] | None = None,
    *,
    shape: Shape | None = None,
    name: str | None = None,
    prefer: str = "c",
    cc: str | None = None,
    float_build: bool = False,
    cache: str | os.PathLike[str] | None = None,
    identify: Mapping[str, str] | None = None,
) -> Runnable:
    """Load a design's controller, compiled C when possible, NumPy otherwise.

    Parameters
    ----------
    numpy_module
        The generated NumPy module: a module object, an importable name, or a ``.py`` path.
    c_sources
        The generated ``<name>.h/.c`` as ``{filename: text}`` or paths.
    shape
        Needed only when no NumPy module is given (its SHAPE is used otherwise).
    name
        C prefix; default the ``.h`` file's stem.
    prefer
        ``"c"`` (default): compile the C when a compiler exists, else fall back to the NumPy
        module; ``"numpy"``: use the NumPy module when given.
    cc, float_build, cache
        Passed to :func:`darcgen.build.compiler.compile_shared`.

    Returns
    -------
    CController or NumpyController

    Raises
    ------
    CompilerError
        C is needed but there is no compiler, or the compiler rejects the code (a compile error
        is a bug in the design or the emitter and never falls back silently).
    ParameterError
        Nothing to load, or no shape for C-only loading.
    """
    if prefer not in ("c", "numpy"):
        raise ParameterError(f"prefer must be 'c' or 'numpy', got {prefer!r}")
    if numpy_module is None and c_sources is None:
        raise ParameterError("load_controller needs numpy_module, c_sources or both")
    npc = NumpyController(load_module(numpy_module)) if numpy_module is not None else None
    if npc is not None:
        if shape is not None and shape != npc.shape:
            raise ShapeError(f"shape {shape} differs from the module's SHAPE {npc.shape}")
        shape = npc.shape
    if npc is not None and (c_sources is None or prefer == "numpy"):
        return npc
    if shape is None or c_sources is None:
        raise ParameterError("a C-only controller needs shape=")
    compiler = cc or find_compiler()
    if compiler is None:
        if npc is not None:
            log.info("no C compiler found; using the NumPy controller")
            return npc
        raise CompilerError("no C compiler found (set CC or install gcc/clang) and no NumPy module")
    return CController.from_sources(
        c_sources, shape, name, cc=compiler, float_build=float_build, cache=cache,
        identify=identify,
    )


@functools.cache
def build_controller(shape: Shape, name: str, *, float_build: bool = False,
                     prefer: str = "c", identify: int | None = None) -> Runnable:  # fmt: skip
    """Derive ``shape``, render it as ``name`` and load it (:func:`load_controller`).

    The double build comes with its NumPy module (the fallback without a compiler, or the
    choice with ``prefer="numpy"``); the float build is C only, named ``<name>_float``, and
    needs a compiler. With ``identify`` (the zeros the design's reduction removed), the C
    library links the output-error identifier for them and its harness runs it (method.md
    §23). Cached per process.

    Raises
    ------
    CompilerError
        The compiler rejects the emitted C (a bug, never hidden by a fallback), or a float
        build without a compiler.
    """
    stem = f"{name}_float" if float_build else name
    fit = None if identify is None else identify_files(shape, identify, stem)
    if float_build:
        files = render(derive(shape), stem, ("c",), float_build=True)
        return load_controller(c_sources=files, shape=shape, float_build=True, identify=fit)
    files = render(derive(shape), name, ("numpy", "c"))
    module = module_from_text(name, files[f"{name}.py"])
    sources = {f: text for f, text in files.items() if f.endswith((".c", ".h"))}
    return load_controller(numpy_module=module, c_sources=sources, prefer=prefer, identify=fit)


@functools.cache
def build_identifier(shape: Shape, removed: int, name: str, *,
                     prefer: str = "c") -> CIdentifier | NumpyIdentifier:  # fmt: skip
    """Render the output-error identifier of a design of ``shape`` whose reduction removed
    ``removed`` zeros (method.md §23) and load it: compiled C when a compiler exists and
    ``prefer`` is "c", else its NumPy module. Cached per process.

    Raises
    ------
    CompilerError
        The compiler rejects the emitted C (a bug, never hidden by a fallback).
    """
    if prefer not in ("c", "numpy"):
        raise ParameterError(f"prefer must be 'c' or 'numpy', got {prefer!r}")
    files = identify_files(shape, removed, name)
    if prefer == "c" and find_compiler() is not None:
        return CIdentifier.from_files(files, name, shape, removed)
    return NumpyIdentifier.from_files(files, name)

"""Shared, cached work of the emitter tests: each shape is derived, rendered, imported and
compiled once per test process, however many tests use it."""

from __future__ import annotations

import functools
import types
from pathlib import Path

import numpy as np
import pytest

from darcgen.build.compiler import FLOAT_FLAGS, SANITIZE_FLAGS, STRICT_FLAGS
from darcgen.build.ctypes_controller import CController
from darcgen.build.driver import Case, build_driver, sample_inputs
from darcgen.design import Design, derive
from darcgen.discretization import discretization
from darcgen.emit import render
from darcgen.exceptions import CompilerError
from darcgen.shape import Shape

#: The shapes every conformance test covers (method.md §6 sizes up to (4,1,3)).
SHAPES = [Shape(2, 1, 1), Shape(3, 2, 1), Shape(4, 1, 0), Shape(4, 1, 1), Shape(4, 1, 3)]
#: A shape with a disturbance model, so that Psi, q and d_lambda are exercised too.
DISTURBED = Shape(3, 1, 1, p=1, l=1)
IDS = [s.tag for s in SHAPES]


def name_of(shape: Shape, float_build: bool = False) -> str:
    return f"t_{shape.tag}" + ("_f" if float_build else "")


@functools.cache
def design(shape: Shape) -> Design:
    return derive(shape)


@functools.cache
def rendered(shape: Shape, float_build: bool = False) -> dict[str, str]:
    return render(design(shape), name_of(shape, float_build), float_build=float_build)


def c_files(shape: Shape, float_build: bool = False) -> dict[str, str]:
    name = name_of(shape, float_build)
    files = rendered(shape, float_build)
    return {f: files[f] for f in (f"{name}.h", f"{name}.c")}


@functools.cache
def module(shape: Shape) -> types.ModuleType:
    """The emitted NumPy module, imported from its text."""
    name = name_of(shape)
    mod = types.ModuleType(name)
    exec(compile(rendered(shape)[f"{name}.py"], f"{name}.py", "exec"), mod.__dict__)
    return mod


@functools.cache
def inputs(shape: Shape, ncases: int = 6, seed: int = 7) -> tuple[np.ndarray, list[Case]]:
    """Well-scaled inputs (darcgen.build.driver.sample_inputs), dt scaled by the module's rhs."""
    return sample_inputs(shape, ncases, seed, module(shape).rhs)


@functools.cache
def c_controller(shape: Shape, cc: str, float_build: bool = False) -> CController:
    """The C pair compiled with the strict flags of the C backend's contract, loaded."""
    flags = (*STRICT_FLAGS, "-O2", *(FLOAT_FLAGS if float_build else ()))
    return CController.from_sources(c_files(shape, float_build), shape, name_of(shape, float_build),
                                    cc=cc, flags=flags, float_build=float_build, harness=False)


#: Any ASan report (a leak too) aborts the sanitized driver, so the run fails.
SANITIZE_ENV = {"ASAN_OPTIONS": "detect_leaks=1:abort_on_error=1"}


def reference(shape: Shape, case: Case, P: np.ndarray) -> dict[str, np.ndarray]:
    """Every contract function of the NumPy module at one case, keyed like the C driver's
    output (xdot, u, z, law, init_chain, step_u, step_x, step_rk4_u, step_rk4_x)."""
    mod = module(shape)
    args = (case.x, case.y, case.yr, case.q, P)
    xdot, u, z = mod.rhs(*args)
    x_next, u_step = mod.step(*args, discretization(shape, P, case.dt))
    x_rk4, u_rk4 = mod.step_rk4(*args, case.dt)
    return {
        "xdot": xdot, "u": np.atleast_1d(u), "z": z, "law": np.atleast_1d(mod.law(*args)),
        "init_chain": mod.init_chain(*args), "step_u": np.atleast_1d(u_step), "step_x": x_next,
        "step_rk4_u": np.atleast_1d(u_rk4), "step_rk4_x": x_rk4,
    }  # fmt: skip


def relative_error(got: np.ndarray, want: np.ndarray) -> float:
    """max |got - want| / max |want| (norm-wise, so an entry near zero does not dominate)."""
    got, want = np.asarray(got, dtype=float), np.asarray(want, dtype=float)
    assert got.shape == want.shape, (got.shape, want.shape)
    scale = float(np.max(np.abs(want), initial=0.0))
    return float(np.max(np.abs(got - want), initial=0.0)) / (scale if scale > 0 else 1.0)


def compare_with_numpy(shape: Shape, ctl: CController, tol: float) -> None:
    """Every contract function of ``ctl`` (rhs, law, init_chain, step) against the NumPy module
    at :func:`inputs`, to relative error ``tol``."""
    P, cases = inputs(shape)
    for c in cases:
        want = reference(shape, c, P)
        xdot, u, z = ctl.rhs(c.x, c.y, c.yr, c.q, P)
        x_next, u_step = ctl.step(c.x, c.y, c.yr, c.q, P, c.dt, method="exact")
        x_rk4, u_rk4 = ctl.step(c.x, c.y, c.yr, c.q, P, c.dt, method="rk4")
        got = {"xdot": xdot, "u": [u], "z": z, "law": [ctl.law(c.x, c.y, c.yr, c.q, P)],
               "init_chain": ctl.init_chain(c.x, c.y, c.yr, c.q, P), "step_u": [u_step],
               "step_x": x_next, "step_rk4_u": [u_rk4], "step_rk4_x": x_rk4}  # fmt: skip
        for key, value in want.items():
            err = relative_error(got[key], value)
            assert err <= tol, f"{key}: relative error {err:.2e} > {tol:.0e}"


def sanitized_driver(files: dict[str, str], name: str, work: Path, cc: str,
                     float_build: bool = False) -> Path:  # fmt: skip
    """The driver of the C pair built with ASan + UBSan (any report aborts), or skip the test
    when the compiler cannot build sanitizer binaries."""
    flags = [*STRICT_FLAGS, *SANITIZE_FLAGS, *(FLOAT_FLAGS if float_build else ())]
    try:
        return build_driver(files, name, work, cc, flags, float_build)
    except CompilerError as exc:
        if "sanitize" in str(exc) or "asan" in str(exc).lower():
            pytest.skip(f"the compiler cannot build sanitizer binaries: {exc}")
        raise

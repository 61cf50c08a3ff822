"""A standalone executable around a generated C pair: conformance runs and timing.

ctypes is the fast way to call generated C from Python, but a sanitizer build (ASan/UBSan)
cannot be loaded into a Python process without preloading its runtime, and a timing loop in
Python measures Python. The driver (``templates/c99/driver.c.jinja``) reads a parameter vector
and a few cases from a text file and either prints every contract function's outputs or times
``<name>_rhs``, ``<name>_step`` or ``<name>_step_rk4``; it prints the status codes of
``<name>_check_params`` and of each step, and reads non-finite numbers (``nan``, ``inf``) as
such. The tests compare its output with the NumPy module; the benchmarks use its timing mode.
"""

from __future__ import annotations

import os
import subprocess
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..discretization import step_discretization
from ..emit.core import render_template
from ..exceptions import DriverError
from ..shape import Shape
from .compiler import run_compiler, write_sources


@dataclass(frozen=True)
class Case:
    """One evaluation point: controller state, measured output, reference, basis values, dt."""

    x: np.ndarray
    y: float
    yr: np.ndarray
    q: np.ndarray
    dt: float


def sample_inputs(
    shape: Shape, ncases: int, seed: int = 0, rhs: Callable[..., tuple] | None = None
) -> tuple[np.ndarray, list[Case]]:
    """A parameter vector and ``ncases`` cases, all O(1), for comparing implementations.

    theta lies in a +-50 % box around O(1) values (b_m > 0, so b_low > 0 and b_hat_m stays away
    from zero); some theta_hat entries sit exactly on the box so that the projection's
    branches are exercised. The gains that enter squared through D_i (d_i, delta, W, g_i,
    kappa_i) are small, or the law grows doubly exponentially with the steps (1e20 for (4,1,3)
    at O(1) gains) and a float build overflows. With ``rhs`` (a NumPy module's), dt is
    0.1 / max|xdot| so that one RK4 step changes x by O(0.1) at most.
    """
    rng = np.random.default_rng(seed)
    ps, ss = shape.param_slices, shape.state_slices
    P = np.zeros(shape.np)
    centre = rng.uniform(0.5, 1.5, shape.ntheta) * rng.choice([-1.0, 1.0], shape.ntheta)
    centre[shape.ib] = abs(centre[shape.ib])
    P[ps["k_obs"]] = rng.uniform(1.0, 3.0, shape.n)
    P[ps["theta_min"]] = centre - 0.5 * np.abs(centre)
    P[ps["theta_max"]] = centre + 0.5 * np.abs(centre)
    for key, (lo, hi) in _GAIN_RANGES.items():
        if key in ps:
            P[ps[key]] = rng.uniform(lo, hi, ps[key].stop - ps[key].start)
    cases = []
    for _ in range(ncases):
        x = rng.uniform(-0.5, 0.5, shape.nx)
        box_lo, box_hi = P[ps["theta_min"]], P[ps["theta_max"]]
        theta = rng.uniform(box_lo, box_hi)
        edge = rng.integers(0, 3, shape.ntheta)  # 0: inside, 1: at the lower end, 2: upper
        x[ss["theta_hat"]] = np.where(edge == 1, box_lo, np.where(edge == 2, box_hi, theta))
        y, yr, q = float(rng.uniform(-1, 1)), rng.uniform(-1, 1, shape.nyr), rng.uniform(
            -1, 1, shape.nq)
        dt = 0.01 if rhs is None else 0.1 / max(1.0, float(np.max(np.abs(rhs(x, y, yr, q, P)[0]))))
        cases.append(Case(x=x, y=y, yr=yr, q=q, dt=dt))
    return P, cases


#: Ranges of the design constants in :func:`sample_inputs`.
_GAIN_RANGES = {
    "gamma": (0.1, 1.0), "f": (0.5, 2.0), "r": (0.5, 2.0), "d_lambda": (0.5, 1.5),
    "w": (0.0, 0.05), "delta": (0.0, 0.05), "d": (0.0, 0.01), "g": (0.0, 1e-3),
    "kappa": (0.0, 1e-3),
}  # fmt: skip


def driver_source(name: str, float_build: bool) -> str:
    """C text of the driver for ``<name>.h`` (real type float when ``float_build``)."""
    return render_template(
        "c99/driver.c.jinja",
        name=name,
        NAME=name.upper(),
        real="float" if float_build else "double",
        preamble=[f"Driver of {name}, rendered by darcgen.build.driver; do not edit."],
    )


def build_driver(
    files: Mapping[str, str],
    name: str,
    workdir: str | os.PathLike[str],
    cc: str,
    flags: Sequence[str],
    float_build: bool = False,
) -> Path:
    """Write ``files`` (the rendered ``<name>.h/.c``) and the driver into ``workdir`` and
    compile them into ``workdir/<name>_driver``.

    Raises
    ------
    CompilerError
        The compiler rejected the code (the message carries its first lines).
    """
    work = write_sources({**files, f"{name}_driver.c": driver_source(name, float_build)}, workdir)
    exe = work / f"{name}_driver"
    run_compiler(cc, [*flags, "-o", exe.name, f"{name}_driver.c", f"{name}.c"], work, exe.name)
    return exe


def write_input(path: Path, shape: Shape, P: np.ndarray, cases: Sequence[Case]) -> None:
    """The driver's input file (each case with the discretization D of P at its dt)."""
    rows = [str(len(cases)), _numbers(P)]
    for c in cases:
        D = step_discretization(shape, P, c.dt)
        rows.append(" ".join(_numbers(v) for v in (c.x, [c.y], c.yr, c.q, [c.dt], D)))
    path.write_text("\n".join(rows) + "\n")


def run_cases(exe: Path, shape: Shape, P: np.ndarray, cases: Sequence[Case],
              env: Mapping[str, str] | None = None) -> list[dict[str, np.ndarray]]:  # fmt: skip
    """Every case's outputs: keys xdot, u, z, law, init_chain, step_status, step_u, step_x,
    step_compensated_{status,u,x,xc}, step_rk4_{status,u,x}, and check_params (the code of P,
    the same in every case).

    Raises
    ------
    DriverError
        The driver failed.
    """
    stdout = _run(exe, shape, P, cases, [], env)
    head, *lines = stdout.splitlines()
    tag, code = head.split()
    results: list[dict[str, np.ndarray]] = []
    for line in lines:
        tag, *values = line.split()
        if tag == "xdot":
            results.append({"check_params": np.array([float(code)])})
        results[-1][tag] = np.array([float(v) for v in values])
    return results


#: What the driver's timing mode can call.
TIMED = ("rhs", "step", "step_rk4", "step_compensated")


def time_calls(exe: Path, shape: Shape, P: np.ndarray, cases: Sequence[Case], repeats: int,
               fn: str = "rhs") -> list[float]:  # fmt: skip
    """Nanoseconds per ``<name>_<fn>`` call (fn in :data:`TIMED`; a step advances a copy of
    the case's x, reset every call), one number per round of ``repeats`` calls."""
    if fn not in TIMED:
        raise DriverError(f"the driver times one of {', '.join(TIMED)}, not {fn!r}")
    stdout = _run(exe, shape, P, cases, [str(repeats), str(TIMED.index(fn))], None)
    return [float(line.split()[1]) for line in stdout.splitlines()]


def _run(exe: Path, shape: Shape, P: np.ndarray, cases: Sequence[Case], extra: list[str],
         env: Mapping[str, str] | None) -> str:  # fmt: skip
    data = exe.with_suffix(".in")
    write_input(data, shape, P, cases)
    proc = subprocess.run([str(exe), str(data), *extra], capture_output=True, text=True,
                          check=False, env=None if env is None else {**os.environ, **env})
    if proc.returncode != 0:
        raise DriverError(f"{exe.name} exited with {proc.returncode}:\n{proc.stderr[-3000:]}")
    return proc.stdout


def _numbers(values: np.ndarray | Sequence[float]) -> str:
    return " ".join(repr(float(v)) for v in np.ravel(values))

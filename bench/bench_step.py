"""Step benchmark (issue 12): host ns per call of the C ``<name>_step`` (the exact step: the law
once, the linear states by the discretization D) against ``<name>_step_rk4`` (four rhs
evaluations), and of ``<name>_step_compensated`` (what float firmware calls: the exact step
with the update summed by Kahan's method); double and float, -O2, timed by the standalone
driver (:func:`darcgen.build.driver.time_calls`; median of its rounds) on ``sample_inputs``.
"""

from __future__ import annotations

import statistics
import tempfile
from pathlib import Path

from darcgen.build.compiler import FLOAT_FLAGS, STRICT_FLAGS, find_compiler
from darcgen.build.driver import build_driver, sample_inputs, time_calls
from darcgen.design import derive
from darcgen.emit import render
from darcgen.shape import Shape

SHAPES = [Shape(4, 1, 1), Shape(4, 1, 3)]
CALLS = 20_000


def run() -> None:
    print("== host: ns per C step call, exact (_step) against RK4 (_step_rk4), -O2 ==")
    cc = find_compiler()
    if cc is None:
        print("no C compiler; nothing measured")
        return
    print(f"{'(n,rho,k)':>10} {'real':>7} {'rk4 ns':>9} {'exact ns':>9} {'rk4/exact':>10} "
          f"{'comp ns':>8}")  # fmt: skip
    with tempfile.TemporaryDirectory(prefix="bench_step-") as tmp:
        for shape in SHAPES:
            design = derive(shape)
            for float_build in (False, True):
                name = f"s_{shape.tag}" + ("_f" if float_build else "")
                files = render(design, name, "c", float_build=float_build)
                flags = [*STRICT_FLAGS, "-O2", *(FLOAT_FLAGS if float_build else ())]
                exe = build_driver(files, name, Path(tmp) / name, cc, flags, float_build)
                P, cases = sample_inputs(shape, 16, 0)
                ns = {fn: statistics.median(time_calls(exe, shape, P, cases, CALLS, fn))
                      for fn in ("step_rk4", "step", "step_compensated")}  # fmt: skip
                dims = str((shape.n, shape.rho, shape.k))
                print(f"{dims:>10} {'float' if float_build else 'double':>7} "
                      f"{ns['step_rk4']:9.0f} {ns['step']:9.0f} "
                      f"{ns['step_rk4'] / ns['step']:9.2f}x "
                      f"{ns['step_compensated']:8.0f}")  # fmt: skip


if __name__ == "__main__":
    run()

"""Emission benchmark: what the generated code costs where it runs.

* ns per ``<name>_rhs`` call of the C pair, double and float, from a timing loop in C
  (``darcgen.build.driver``, -O2, median of its rounds): the controller's cost per RK4 stage;
* ns per call of the NumPy module's ``rhs`` on one plant, and per plant in a batch of 1000
  (the broadcast path Monte-Carlo runs use), with the batch's gain over scalar calls;
* CPU seconds of ``cc -O2 -c`` on the (6,2,4) file unsplit (``CHUNK_OPS = 0``) and split into
  parts of ``PART_OPS`` operations, in the same run: what the split buys the compiler.

Run through bench/run.py, or as a script.
"""

from __future__ import annotations

import os
import statistics
import tempfile
import time
import types
from pathlib import Path

import numpy as np

from darcgen.build.compiler import (
    FLOAT_FLAGS,
    STRICT_FLAGS,
    find_compiler,
    run_compiler,
    write_sources,
)
from darcgen.build.driver import build_driver, sample_inputs, time_calls
from darcgen.design import derive
from darcgen.emit import build_programs, c99_backend, render
from darcgen.shape import Shape

SHAPES = [Shape(4, 1, 1), Shape(4, 1, 3)]
COMPILE_SHAPE = Shape(6, 2, 4)  # about 56,000 operations: gcc -O2 takes minutes unsplit
C_CALLS = 20_000  # per timing round (the driver runs 7 rounds)
NUMPY_SECONDS = 0.5  # of scalar calls per measurement
BATCH = 1000


def _numpy_module(files: dict[str, str], name: str) -> types.ModuleType:
    mod = types.ModuleType(name)
    exec(compile(files[f"{name}.py"], f"{name}.py", "exec"), mod.__dict__)
    return mod


def _per_call(fn, min_seconds: float) -> float:
    """Seconds per call of ``fn()``: the best of 3 runs of at least ``min_seconds`` each."""
    best = float("inf")
    for _ in range(3):
        calls, start = 0, time.perf_counter()
        while (elapsed := time.perf_counter() - start) < min_seconds:
            fn()
            calls += 1
        best = min(best, elapsed / calls)
    return best


def _numpy_ns(mod: types.ModuleType, P: np.ndarray, cases: list) -> tuple[float, float]:
    """(ns per scalar rhs call, ns per plant of a batched call)."""
    c = cases[0]
    scalar = _per_call(lambda: mod.rhs(c.x, c.y, c.yr, c.q, P), NUMPY_SECONDS / 3)
    pick = [cases[i % len(cases)] for i in range(BATCH)]
    x = np.stack([k.x for k in pick], axis=1)
    y = np.array([k.y for k in pick])
    yr = np.stack([k.yr for k in pick], axis=1)
    q = np.stack([k.q for k in pick], axis=1)
    batch = _per_call(lambda: mod.rhs(x, y, yr, q, P), NUMPY_SECONDS / 3) / BATCH
    return scalar * 1e9, batch * 1e9


def _c_ns(files: dict[str, str], name: str, float_build: bool, shape: Shape, P, cases,
          cc: str, work: Path) -> float:  # fmt: skip
    flags = [*STRICT_FLAGS, "-O2", *(FLOAT_FLAGS if float_build else ())]
    c_files = {f: t for f, t in files.items() if f.endswith((".h", ".c"))}
    exe = build_driver(c_files, name, work / name, cc, flags, float_build)
    return statistics.median(time_calls(exe, shape, P, cases, C_CALLS))


def run() -> None:
    cc = find_compiler()
    print("== emitted code: cost per rhs call (bench_footprint: the float C on Cortex-M) ==")
    print(f"{'(n,rho,k)':>10} {'rhs ops':>8} {'C double':>9} {'C float':>9} "
          f"{'NumPy 1':>9} {'NumPy/plant':>12} {'gain':>6}")
    with tempfile.TemporaryDirectory(prefix="bench_emit-") as tmp:
        work = Path(tmp)
        for shape in SHAPES:
            design = derive(shape)
            program = build_programs(design)["rhs"]
            name = f"b_{shape.tag}"
            files = render(design, name, ("numpy", "c"))
            float_files = render(design, f"{name}_f", "c", float_build=True)
            mod = _numpy_module(files, name)
            P, cases = sample_inputs(shape, 16, 0, mod.rhs)
            scalar, per_plant = _numpy_ns(mod, P, cases)
            if cc is None:
                c_double = c_float = "no cc"
            else:
                c_double = f"{_c_ns(files, name, False, shape, P, cases, cc, work):.0f} ns"
                single = _c_ns(float_files, f"{name}_f", True, shape, P, cases, cc, work)
                c_float = f"{single:.0f} ns"
            dims = str((shape.n, shape.rho, shape.k))
            print(f"{dims:>10} "
                  f"{program.op_count:8d} {c_double:>9} "
                  f"{c_float:>9} {scalar / 1e3:7.1f} us {per_plant:9.0f} ns "
                  f"{scalar / per_plant:5.0f}x")
    print(f"C: {cc or '-'} -O2, {C_CALLS} calls per round, median of 7 rounds. NumPy: best of 3, "
          f"batch B = {BATCH}, gain = scalar / per plant.")

    if cc is not None:
        compile_split(cc)


def _compile_seconds(files: dict[str, str], name: str, cc: str, work: Path) -> float:
    """CPU seconds (user + system) of ``cc -O2 -c <name>.c`` with the strict flags."""
    write_sources(files, work)
    before = os.times()
    run_compiler(cc, [*STRICT_FLAGS, "-O2", "-c", f"{name}.c"], work, f"{name}.c")
    after = os.times()
    return (after.children_user - before.children_user
            + after.children_system - before.children_system)  # fmt: skip


def compile_split(cc: str) -> None:
    """The (6,2,4) C file compiled unsplit and split, in the same run."""
    shape, chunk = COMPILE_SHAPE, c99_backend.CHUNK_OPS
    dims = str((shape.n, shape.rho, shape.k))
    print(f"== compiling the {dims} C file: unsplit against parts of {c99_backend.PART_OPS} "
          "operations ==")
    design = derive(shape)
    seconds = {}
    with tempfile.TemporaryDirectory(prefix="bench_emit-") as tmp:
        for label, limit in (("unsplit", 0), ("split", chunk)):
            c99_backend.CHUNK_OPS = limit
            try:
                files = render(design, f"b_{shape.tag}", "c")
            finally:
                c99_backend.CHUNK_OPS = chunk
            seconds[label] = _compile_seconds(files, f"b_{shape.tag}", cc, Path(tmp) / label)
    ops = sum(p.op_count for p in build_programs(design).values())
    print(f"{dims}: {ops} operations; {cc} -O2: unsplit {seconds['unsplit']:.1f} s, split "
          f"{seconds['split']:.1f} s ({seconds['unsplit'] / seconds['split']:.1f}x), CPU time "
          "of the compiler (user + system)")


if __name__ == "__main__":
    run()

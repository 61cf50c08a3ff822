"""Identifier benchmark (method.md §23): one fit of the VCM study's output-error identifier
(``vcm_identified_identify``, 2 Gauss-Newton steps then the tests) on the samples of a 5 ms
window (200 samples, 2 inputs each), host wall time of the C build (called by ctypes) against
its NumPy module; and the study's 20 ms closed loop in the C harness with the identifier (23
fits) against the same loop without it.
"""

from __future__ import annotations

import dataclasses
import statistics
import time

from darcgen.build.compiler import find_compiler
from darcgen.cases import runs
from darcgen.identification import identifier_slices
from darcgen.pipeline import build_identifier
from darcgen.study import vcm

ROUNDS = 7


def _seconds(fn, repeat: int) -> float:
    """Median over ROUNDS of the mean time of ``repeat`` calls."""
    times = []
    for _ in range(ROUNDS):
        start = time.perf_counter()
        for _ in range(repeat):
            fn()
        times.append((time.perf_counter() - start) / repeat)
    return statistics.median(times)


def run() -> None:
    print("== host: one identifier fit (200 samples, M = 2, 2 steps): C against NumPy ==")
    if find_compiler() is None:
        print("no C compiler; nothing measured")
        return
    model = vcm.sampled_model()
    settings = model.identifier()
    res = runs.run(model)  # the nominal run: its samples and inputs are the fit's data
    rate, count = settings.rate, 200
    y, u = res.y[::rate][:count], res.u[: rate * (count - 1)]
    start = settings.constants[identifier_slices(model.shape, settings.removed)["mean"]]
    fits = {prefer: build_identifier(model.shape, settings.removed, model.case.name,
                                     prefer=prefer) for prefer in ("c", "numpy")}  # fmt: skip
    got = {k: f.fit(settings.constants, y, u, rate, settings.iterations, start)
           for k, f in fits.items()}
    assert got["c"][0] == got["numpy"][0], "C and NumPy disagree on the fit's status"
    c_s = _seconds(lambda: fits["c"].fit(settings.constants, y, u, rate, 2, start), 50)
    np_s = _seconds(lambda: fits["numpy"].fit(settings.constants, y, u, rate, 2, start), 3)
    without = dataclasses.replace(model, case=dataclasses.replace(model.case, identifier=None))
    with_s = _seconds(lambda: runs.run(model), 3)
    without_s = _seconds(lambda: runs.run(without), 3)
    print(f"{'C fit us':>9} {'NumPy fit ms':>13} {'NumPy/C':>8} {'run ms':>8} "
          f"{'run without':>12} {'ratio':>6}")  # fmt: skip
    print(f"{c_s * 1e6:9.1f} {np_s * 1e3:13.1f} {np_s / c_s:8.0f} {with_s * 1e3:8.1f} "
          f"{without_s * 1e3:12.1f} {with_s / without_s:6.2f}")  # fmt: skip

"""Executor benchmark (issue 11, part 7): Monte Carlo plants per second for the VCM at one and
two worker processes, their ratio, and the wall time of a small ``darcgen tune`` of the VCM.

The Monte Carlo is the firmware case (darcgen/cases/vcm_firmware.toml: sampled at 25 us, the
modal family), each run the emitted C through its harness; the times include starting the
workers and loading the case in each (what a user waits for). The goal is a ratio >= 1.7 on two
cores; the machine may be shared, so the 1-minute load average is printed beside it.
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

from darcgen.cases import CASES_DIR, load
from darcgen.cases.runs import montecarlo
from darcgen.cases.tune import tune

SAMPLES = 600  # long enough that worker start-up (model build, library load) does not dominate
TUNE_BUDGET = 45
GOAL_RATIO = 1.7
TUNE_CASE = Path(__file__).resolve().parent.parent / "examples" / "cases" / "vcm_tune.toml"


def run() -> None:
    case = CASES_DIR / "vcm_firmware.toml"
    model = load(case).build()
    montecarlo(model, 2, 1)  # compile into the cache, warm the imports
    rates = {}
    for jobs in (1, 2):
        start = time.perf_counter()
        rows, _, _ = montecarlo(model, SAMPLES, jobs)
        rates[jobs] = len(rows) / (time.perf_counter() - start)
    ratio = rates[2] / rates[1]
    load1 = os.getloadavg()[0]
    print(f"Monte Carlo, VCM firmware case, {SAMPLES} plants (load average {load1:.2f}, "
          f"{os.cpu_count()} CPUs)")
    print("| jobs | plants / s |\n|---|---|")
    for jobs, rate in rates.items():
        print(f"| {jobs} | {rate:.2f} |")
    print(f"ratio jobs 2 / jobs 1: {ratio:.2f} (goal >= {GOAL_RATIO}: "
          f"{'met' if ratio >= GOAL_RATIO else 'NOT met'})")
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        tuned = tune(TUNE_CASE, Path(tmp) / "state.pkl", budget=TUNE_BUDGET, jobs=2,
                     progress=False)  # fmt: skip
        wall = time.perf_counter() - start
    print(f"darcgen tune examples/cases/vcm_tune.toml, budget {TUNE_BUDGET}, jobs 2: "
          f"{wall:.1f} s for {tuned.result.evaluations} candidates "
          f"({tuned.result.rejected} screened out), best objective "
          f"{tuned.result.best_value:.4g}")

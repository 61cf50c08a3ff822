"""Import benchmark: what ``import darcgen`` costs on top of the libraries it builds on.

Each figure is the median of fresh interpreters. The baseline is the same interpreter importing
only the libraries, so the ratio says how much of a user's start-up is darcgen's own.
"""

from __future__ import annotations

import json
import statistics
import subprocess
import sys

#: Libraries darcgen builds on, imported first so that darcgen's own work is timed apart.
LIBRARIES = ("numpy", "scipy.linalg", "scipy.integrate", "sympy", "jinja2", "control",
             "threadpoolctl")  # fmt: skip
REPEATS = 5

_TIMED = """
import importlib, json, time
start = time.perf_counter()
for lib in {libraries!r}:
    importlib.import_module(lib)
libraries = time.perf_counter() - start
import darcgen
{work}
print(json.dumps([libraries, time.perf_counter() - start - libraries]))
"""

WORKS = {"import darcgen (lazy)": "",
         "whole API resolved": "for name in darcgen.__all__: getattr(darcgen, name)"}  # fmt: skip


def _seconds(work: str) -> tuple[float, float]:
    """Median (libraries, darcgen's own) seconds over REPEATS fresh interpreters."""
    runs = [json.loads(subprocess.run([sys.executable, "-c", _TIMED.format(libraries=LIBRARIES,
                       work=work)], capture_output=True, text=True, check=True).stdout)
            for _ in range(REPEATS)]  # fmt: skip
    return statistics.median(r[0] for r in runs), statistics.median(r[1] for r in runs)


def run() -> None:
    print(f"== import: darcgen's own time against its libraries' (median of {REPEATS}) ==")
    print(f"{'work':>22} {'libraries s':>12} {'darcgen s':>10} {'/libraries':>11}")
    for name, work in WORKS.items():
        libraries, own = _seconds(work)
        print(f"{name:>22} {libraries:12.3f} {own:10.3f} {own / libraries:11.3f}")


if __name__ == "__main__":
    run()

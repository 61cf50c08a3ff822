"""Run every benchmark (bench/bench_*.py, each with a run() that prints its table)."""

from __future__ import annotations

import importlib
import sys
import time
from pathlib import Path

HERE = Path(__file__).parent


def main(argv: list[str]) -> int:
    sys.path.insert(0, str(HERE))
    names = argv or sorted(p.stem for p in HERE.glob("bench_*.py"))
    for name in names:
        start = time.perf_counter()
        importlib.import_module(name).run()
        print(f"[{name}: {time.perf_counter() - start:.1f} s]\n", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

"""Multirate output for the VCM study's sampled D-ARC (docs/method.md section 22.6): u updated
M times per measurement, measured with the shipped gains.

The position is measured every Ts = 25 us; the controller's step runs M times per sample at
Ts/M, the measurement and the reference held from the last sample, so its input changes at
Ts/M from the controller's own prediction of the sample (HDD practice: M = 2). The run is
darcgen/cases/vcm_sampled.toml on its truth plant (double, NumPy, the case's `_step_rk4`),
metrics at every update instant. Each update costs one step, so the input rate costs M steps
per sample.

    python examples/multirate.py              # about 30 s
    python examples/multirate.py --family 100 # M = 1, 2 on the study's Monte Carlo plants too
"""

from __future__ import annotations

import argparse
import dataclasses
from typing import Any

import numpy as np

from darcgen.cases import load, runs
from darcgen.cases.schema import CASES_DIR
from darcgen.pipeline import build_controller
from darcgen.study import vcm


class Multirate:
    """A controller stepped at Ts/M that reads y and yr only at every M-th call (the sample)
    and holds them in between; everything else is the wrapped controller's."""

    def __init__(self, ctl: Any, m: int):
        self._ctl, self._m, self._calls = ctl, m, 0
        self._held: tuple[float, np.ndarray] | None = None

    def __getattr__(self, name: str) -> Any:
        return getattr(self._ctl, name)

    def step(self, x: Any, y: float, yr: Any, q: Any, P: Any, dt: float,
             **options: Any) -> tuple[np.ndarray, float]:  # fmt: skip
        if self._calls % self._m == 0 or self._held is None:
            self._held = (y, np.array(yr, dtype=float))
        self._calls += 1
        return self._ctl.step(x, self._held[0], self._held[1], q, P, dt, **options)


def _at_rate(model: Any, m: int) -> Any:
    """The case's model stepped at Ts/m."""
    sim = dataclasses.replace(model.case.simulation, ts=model.case.simulation.ts / m)
    return dataclasses.replace(model, case=dataclasses.replace(model.case, simulation=sim))


def family(members: int) -> None:
    """M = 1 and 2 on the first ``members`` plants of each Monte Carlo family (seed 5)."""
    study, model = vcm.Study.default(), vcm.sampled_model()
    ctl = build_controller(model.shape, model.case.name)
    for m in (1, 2):
        e_m: dict[str, list[float]] = {"full": [], "reduced": []}
        lost = 0
        for name in e_m:
            for index in range(members):
                plant = vcm._in_case_units(model, study.plant(name, index, vcm.DEFAULT_SEED))
                res = runs.run(_at_rate(model, m), plant, ctl=Multirate(ctl, m))
                value = runs.metrics(model, res)["e_M"]
                lost += value is None
                if value is not None:
                    e_m[name].append(value)
        print(f"M = {m}: {lost} of {2 * members} lost; e_M um median / p90 / worst: " + "; ".join(
            f"{name} {np.median(v):.3f} / {np.percentile(v, 90):.3f} / {max(v):.3f}"
            for name, v in e_m.items()))  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--family", type=int, metavar="N",
                        help="instead: M = 1, 2 on N plants of each Monte Carlo family")
    options = parser.parse_args()
    if options.family:
        family(options.family)
        return
    case = load(CASES_DIR / "vcm_sampled.toml")
    model = case.build()
    ctl = build_controller(model.shape, case.name, prefer="numpy")
    print(f"{'M':>2} {'input every':>12} {'steps/sample':>13} {'verdict':>8} {'e_M um':>8} "
          f"{'L2[e] um':>9}")  # fmt: skip
    for m in (1, 2, 3, 4):
        res = runs.run(_at_rate(model, m), ctl=Multirate(ctl, m))
        metrics = runs.metrics(model, res)
        values = [("-" if metrics[k] is None else f"{metrics[k]:.3f}") for k in ("e_M", "L2_e")]
        print(f"{m:>2} {case.simulation.ts / m * 1e6:>9.2f} us {m:>13} {res.verdict:>8} "
              f"{values[0]:>8} {values[1]:>9}")  # fmt: skip


if __name__ == "__main__":
    main()

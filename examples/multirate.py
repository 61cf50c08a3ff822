"""Multirate output for the VCM study's sampled D-ARC (docs/method.md sections 13.3 and 22.6):
u updated M times per measurement, measured with the shipped gains.

The position is measured every Ts = 25 us; with ``[simulation].multirate = M`` the controller's
step runs M times per sample at Ts/M on the measurement and the reference held from the sample,
so its input changes at Ts/M from the controller's own prediction (HDD practice: M = 2). The
run is darcgen/cases/vcm_sampled.toml on its truth plant (double C, the case's `_step_rk4`),
metrics at every update instant. Each update costs one step, so the input rate costs M steps
per sample.

    python examples/multirate.py              # a few seconds
    python examples/multirate.py --family 100 # M = 1, 2 on the study's Monte Carlo plants too
"""

from __future__ import annotations

import argparse

import numpy as np

from darcgen.cases import Model, load, runs
from darcgen.cases.schema import CASES_DIR
from darcgen.pipeline import build_controller
from darcgen.study import vcm


def at_rate(model: Model, m: int) -> Model:
    """The case with ``[simulation].multirate = m``."""
    return model.with_simulation(multirate=m)


def family(members: int) -> None:
    """M = 1 and 2 on the first ``members`` plants of each Monte Carlo family (seed 5)."""
    study, model = vcm.Study.default(), vcm.sampled_model(vcm.SINGLE_RATE_CASE)
    ctl = build_controller(model.shape, model.case.name)
    for m in (1, 2):
        e_m: dict[str, list[float]] = {"full": [], "reduced": []}
        lost = 0
        for name in e_m:
            for index in range(members):
                plant = vcm._in_case_units(model, study.plant(name, index, vcm.DEFAULT_SEED))
                value = runs.metrics(model, runs.run(at_rate(model, m), plant, ctl=ctl))["e_M"]
                lost += value is None
                if value is not None:
                    e_m[name].append(value)
        print(f"M = {m}: {lost} of {2 * members} lost; e_M um median / p90 / worst: " + "; ".join(
            f"{name} {np.median(v):.3f} / {np.percentile(v, 90):.3f} / {max(v):.3f}"
            for name, v in e_m.items()))  # fmt: skip


def table(model: Model, rates: tuple[int, ...] = (1, 2, 3, 4)) -> list[dict[str, float | None]]:
    """The case's run at each input rate: its metrics (file units) and verdict."""
    ctl = build_controller(model.shape, model.case.name)
    out = []
    for m in rates:
        res = runs.run(at_rate(model, m), ctl=ctl)
        out.append({"M": m, "verdict": res.verdict, **runs.metrics(model, res)})
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--family", type=int, metavar="N",
                        help="instead: M = 1, 2 on N plants of each Monte Carlo family")
    options = parser.parse_args()
    if options.family:
        family(options.family)
        return
    model = load(CASES_DIR / "vcm_sampled.toml").build()
    print(f"{'M':>2} {'input every':>12} {'steps/sample':>13} {'verdict':>8} {'e_M um':>8} "
          f"{'L2[e] um':>9}")  # fmt: skip
    for row in table(model):
        values = [("-" if row[k] is None else f"{row[k]:.3f}") for k in ("e_M", "L2_e")]
        print(f"{row['M']:>2} {model.case.simulation.ts / row['M'] * 1e6:>9.2f} us "
              f"{row['M']:>13} {row['verdict']:>8} {values[0]:>8} {values[1]:>9}")  # fmt: skip


if __name__ == "__main__":
    main()

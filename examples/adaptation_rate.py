"""How fast the VCM's sampled D-ARC may adapt (docs/method.md section 22.7): the shipped set
with the a-entries of Gamma scaled, on the study's two Monte Carlo families.

The reduced family (the design model's structure, theta uniform in the +-10 % box) is a
parametric error that faster adaptation corrects; the full family (the 12th-order model, its
resonances perturbed) has dynamics no theta of the design model matches, and there faster
adaptation drifts the estimates into a loop that grows. The run is
darcgen/cases/vcm_sampled.toml (double C, the case's `_step_rk4`) on each plant, its input in the
case's unit, metrics at the samples as the study's.

    python examples/adaptation_rate.py                 # 40 plants per family, about a minute
    python examples/adaptation_rate.py --members 400 --scales 1 1.5 2 --horizon 0.1
    python examples/adaptation_rate.py --entries=-a_1 --scales 1 10   # one entry of Gamma
    python examples/adaptation_rate.py --scales 1 --damping 0 5e-4 3e-7 --seed 99
        # [gains].d replaced: the nonlinear damping d_i D_i^2 of sigma_i (method.md 22.8)
    python examples/adaptation_rate.py --members 400 --scales 1 0 --start truth
        # theta_hat starting at each reduced member's own theta (method.md 22.9): what the
        # loop does once the parametric error is gone
    python examples/adaptation_rate.py --case out/vcm_multirate_tune/vcm_multirate_tune_tuned.toml \
        --members 400 --entries b_2 --scales 1 0
        # another case file on the same plants (here the set darcgen tune writes for two
        # inputs per sample, with and without b_2's adaptation: method.md 22.10)
"""

from __future__ import annotations

import argparse
import dataclasses
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from darcgen.cases import Model, runs
from darcgen.exceptions import CaseError
from darcgen.study import vcm

FAMILIES = ("nominal", "reduced", "full")


def scaled(model: Model, scale: float, entries: Sequence[str] | None = None,
           damping: Sequence[float] | None = None) -> Model:  # fmt: skip
    """The case with Gamma's entries for ``entries`` (theta names; default the a-coefficients,
    the -a_i of theta) times ``scale``, and [gains].d replaced by ``damping`` when given."""
    P = model.P.copy()  # noqa: N806
    names, slices = model.shape.theta_names(), model.shape.param_slices
    unknown = set(entries or ()) - set(names)
    if unknown:
        raise ValueError(f"no theta entry {sorted(unknown)}; choose among {names}")
    for j, name in enumerate(names):
        if (name in entries) if entries else name.startswith("-a"):
            P[slices["gamma"].start + j] *= scale
    if damping is not None:
        if len(damping) != model.shape.nsteps:
            raise ValueError(f"--damping needs {model.shape.nsteps} values (one d_i per step), "
                             f"got {len(damping)}")
        P[slices["d"]] = damping
    return dataclasses.replace(model, P=P)


def e_m(model: Model, members: int, scale: float, horizon: float | None = None,
        entries: Sequence[str] | None = None, damping: Sequence[float] | None = None,
        seed: int = vcm.DEFAULT_SEED, start: str = "design"
        ) -> dict[str, list[float | None]]:  # fmt: skip
    """e_M (um) per family at ``scale`` (:func:`scaled`): the nominal truth, then ``members``
    plants of each Monte Carlo family (default the study's seed); None for a run not judged
    stable (diverged, or growing: method.md section 19). ``horizon`` (s) replaces the
    scenario's 20 ms. ``start`` "truth" starts theta_hat of each reduced-family run at the
    member's own theta (:meth:`Model.structure_theta`; the others have none, and start at the
    design model's, as with "design")."""
    study, trial = vcm.Study.default(), scaled(model, scale, entries, damping)
    if horizon is not None:
        trial = trial.with_simulation(horizon=horizon)
    ctl = runs.controller(model)
    out: dict[str, list[float | None]] = {}
    for family in FAMILIES:
        plants = ([study.full] if family == "nominal" else
                  [study.plant(family, i, seed) for i in range(members)])  # fmt: skip
        out[family] = []
        for plant in plants:
            truth = vcm._in_case_units(model, plant)
            known = (model.structure_theta(truth) if start == "truth" and family == "reduced"
                     else None)  # fmt: skip
            res = runs.run(trial, truth, ctl=ctl, theta_start=known)
            out[family].append(runs.metrics(model, res)["e_M"] if res.stable else None)
    return out


def summary(values: list[float | None]) -> str:
    """"median / p90 / worst (lost)" of a family's e_M (lost: not judged stable)."""
    kept = [v for v in values if v is not None]
    lost = len(values) - len(kept)
    if not kept:
        return f"all {lost} lost"
    figures = f"{np.median(kept):.2f} / {np.percentile(kept, 90):.2f} / {max(kept):.2f}"
    return figures + (f" ({lost} lost)" if lost else "")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--members", type=int, default=40, metavar="N",
                        help="plants per Monte Carlo family (default 40)")
    parser.add_argument("--scales", type=float, nargs="+", default=[1.0, 3.0, 10.0],
                        help="factors of the Gamma entries (default 1 3 10)")
    parser.add_argument("--entries", nargs="+", metavar="NAME",
                        help="theta entries whose Gamma entry is scaled (default the -a_i)")
    parser.add_argument("--damping", type=float, nargs="+", metavar="D",
                        help="[gains].d, one per step (default the case's)")
    parser.add_argument("--seed", type=int, default=vcm.DEFAULT_SEED,
                        help=f"seed of the families (default the study's, {vcm.DEFAULT_SEED})")
    parser.add_argument("--start", choices=("design", "truth"), default="design",
                        help="theta_hat's start on the reduced family: the design model's "
                             "theta (default) or each member's own")
    parser.add_argument("--horizon", type=float, metavar="S",
                        help="run length in s (default the scenario's 0.020)")
    parser.add_argument("--case", type=Path, default=vcm.SINGLE_RATE_CASE, metavar="FILE",
                        help="case file whose design is run (default the single-rate set, "
                             "darcgen/cases/vcm_sampled.toml)")
    options = parser.parse_args()
    try:  # refuse a bad case file, unknown entries and a wrong count before any run
        model = vcm.sampled_model(options.case.resolve())
        scaled(model, 1.0, options.entries, options.damping)
    except (CaseError, ValueError) as err:
        parser.error(str(err))
    print(f"{model.case.name}: e_M um on the nominal truth, and median / p90 / worst over "
          f"{options.members} plants per family (seed {options.seed}), "
          f"{options.horizon or model.case.simulation.horizon:g} s runs; Gamma entries scaled: "
          f"{' '.join(options.entries) if options.entries else 'the -a_i'}"
          + (f"; d = {options.damping}" if options.damping else "")
          + ("; reduced members start at their own theta" if options.start == "truth" else ""))
    print(f"{'Gamma x':>9} {'nominal':>8}  {'reduced family':<28} {'full family':<28}")
    for scale in options.scales:
        values = e_m(model, options.members, scale, options.horizon, options.entries,
                     options.damping, options.seed, options.start)  # fmt: skip
        nominal = values["nominal"][0]
        print(f"{scale:>9g} {'lost' if nominal is None else f'{nominal:.3f}':>8}  "
              f"{summary(values['reduced']):<28} {summary(values['full']):<28}", flush=True)


if __name__ == "__main__":
    main()

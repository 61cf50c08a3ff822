"""The output-error identifier on cases it was not tuned for (docs/method.md section 23).

Each case file gets an [identifier] table (noise 1e-6 of the move, the window the move itself,
about ten fits in it) and its Monte Carlo runs with and without it; for a family of the design
model's structure, also with theta_hat starting at each member's own theta and no identifier,
the loop the identifier can at best give. Prints e_M as median / worst (lost) and the fits used.

    python examples/identifier_elsewhere.py                        # four shipped examples
    python examples/identifier_elsewhere.py examples/cases/stage.toml --members 10
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import control
import numpy as np

from darcgen.cases import Model, load, parse, runs
from darcgen.exceptions import DarcgenError, ParameterError

EXAMPLES = Path(__file__).resolve().parent / "cases"
DEFAULT = ("stage.toml", "maglev.toml", "third_order.toml", "flex_axis.toml")


def identified(path: Path) -> Model:
    """The case with an [identifier] table: noise 1e-6 of the move, fits from 2 % of the move
    to its end (half the horizon for a step), about ten of them."""
    case = load(path)
    sim, ref = case.simulation, case.reference
    end = min(ref.time if ref.kind != "step" else sim.horizon / 2, sim.horizon)
    every = max(1, round(end / sim.ts / 10))
    table = (f"\n[identifier]\nnoise = {abs(ref.height) * 1e-6:g}\n"
             f"window = [{0.02 * end:g}, {end:g}]\nevery = {every}\n")  # fmt: skip
    return parse(path.read_text() + table, path.name, stem=path.stem,
                 directory=path.parent).build()  # fmt: skip


def figures(model: Model, members: int, start: str = "design") -> str:
    """"median / worst (lost), fits on k of N" of the case's first ``members`` plants."""
    values, fitted = [], 0
    for i in range(members):
        plant = model.plant_sample(i)
        theta = None
        if start == "truth":
            sl = model.shape.param_slices
            theta = np.clip(model.structure_theta(control.tf(plant), clip=False),
                            model.P[sl["theta_min"]], model.P[sl["theta_max"]])  # fmt: skip
        res = runs.run(model, plant, theta_start=theta)
        fitted += res.fits > 0
        if res.stable:
            values.append(runs.metrics(model, res)["e_M"])
    lost = members - len(values)
    shown = f"{np.median(values):.4g} / {max(values):.4g}" if values else "-"
    return f"{shown} ({lost} lost), fits on {fitted} of {members}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("cases", nargs="*", type=Path,
                        default=[EXAMPLES / name for name in DEFAULT])
    parser.add_argument("--members", type=int, default=40, metavar="N",
                        help="plants of each case's family (default 40)")
    options = parser.parse_args()
    if options.members < 1:
        parser.error("--members must be >= 1")
    for path in options.cases:
        try:
            model = identified(path)
        except DarcgenError as err:
            print(f"{path.name}: {err}")
            continue
        plain = dataclasses.replace(model, case=dataclasses.replace(model.case, identifier=None))
        print(f"{path.name} ({model.shape.tag}), e_M {model.case.units.output} median / worst:")
        print(f"  gradient only:       {figures(plain, options.members)}")
        print(f"  with the identifier: {figures(model, options.members)}")
        try:
            print(f"  each member's theta: {figures(plain, options.members, 'truth')}")
        except ParameterError:
            print("  each member's theta: - (the family is not of the design's structure)")


if __name__ == "__main__":
    main()

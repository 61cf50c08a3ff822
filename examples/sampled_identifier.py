"""A least-squares identifier of the sampled plant beside the VCM's sampled D-ARC (docs/method.md
section 22.9): a prototype around the emitted step, not part of the emitted controller.

The gradient adaptation corrects the reduced family's parametric error too slowly for the first
seek. This controller is the case's, with theta_hat overwritten from a batch least-squares fit
of the plant's ZOH model, y_j = -a_1 y_{j-1} - ... - a_n y_{j-n} + b_1 u_{j-1} + ... +
b_n u_{j-n}, exact at the samples for a plant of the design model's order, mapped back to
continuous time (the matrix logarithm of the discrete realization) and into the design model's
structure (:meth:`darcgen.cases.Model.structure_theta`). The fit is used only where that map
exists (no discrete pole real and <= 0), with ``--box-margin`` only where its theta lies in the
box widened by that many box widths on each side (the box is the design's prior: a
12th-order plant's order-4 fit lands far outside it), and only inside a window of the seek,
before the runout, which the ARX model does not hold, biases it. With M inputs per sample
([simulation].multirate) the model has M input coefficients per past sample, whose sums are
the single-rate ZOH model's. The run is darcgen/cases/vcm_sampled.toml, or ``--case``'s file
(double C, the case's own step), on the study's plants.

    python examples/sampled_identifier.py                       # 40 plants per family
    python examples/sampled_identifier.py --members 400         # about 10 minutes
    python examples/sampled_identifier.py --members 40 --window 1 10 --gamma zero
    python examples/sampled_identifier.py --case examples/cases/vcm_multirate.toml \
        --members 400 --box-margin 0.5     # two inputs per sample (method.md 22.10)
    python examples/sampled_identifier.py --case examples/cases/vcm_multirate.toml \
        --box-margin 0.5 --noise 0.001     # 1 nm of measurement noise (method.md 13.4)
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path
from typing import Any

import control
import numpy as np
import scipy.linalg

from darcgen.cases import Model, runs
from darcgen.exceptions import CaseError, ParameterError
from darcgen.pipeline import build_controller
from darcgen.simulation import Controller, SimulationResult
from darcgen.study import vcm

FAMILIES = ("nominal", "reduced", "full")


def continuous_theta(model: Model, a: np.ndarray, b: np.ndarray,
                     margin: float | None = None) -> np.ndarray | None:  # fmt: skip
    """theta of the ZOH model with denominator [1, a_1..a_n] and numerator [b_1..b_n] (powers
    of 1/z) at the case's Ts, in the design model's structure, clipped into the box; None where
    no real continuous model samples to it (a discrete pole real and <= 0), the structure does
    not fit, or (with ``margin``) the theta lies outside the box widened by ``margin`` times
    its width on each side."""
    ts, n = model.simulation().ts, a.size
    sampled = control.ss(control.tf(np.r_[0.0, b], np.r_[1.0, a], ts))
    ad, bd = np.asarray(sampled.A), np.asarray(sampled.B)
    poles = np.linalg.eigvals(ad)
    if np.any((np.abs(poles.imag) < 1e-12) & (poles.real <= 0.0)):
        return None
    with np.errstate(all="ignore"):
        log = scipy.linalg.logm(ad)
    if not np.all(np.isfinite(log)) or np.max(np.abs(np.imag(log))) > 1e-9:
        return None
    ac = np.real(log) / ts
    bc = np.linalg.solve(ad - np.eye(n), ac @ bd)  # ZOH: B_d = A_c^-1 (A_d - I) B_c
    fit = control.ss(ac, bc, np.asarray(sampled.C), 0.0)
    # rounding leaves a first Markov parameter near zero: a spurious zero near infinity, which
    # would count as a fast zero; so the model is rebuilt from its poles and its finite zeros
    zeros = np.asarray(control.zeros(fit), dtype=complex)
    zeros = zeros[np.abs(zeros) < 1e6 / ts]
    num, den = np.real(np.poly(zeros)), np.real(np.poly(np.linalg.eigvals(ac)))
    s0 = 1.0 / ts  # the gain is matched at a real point away from the poles
    gain = complex(fit(s0)) / (np.polyval(num, s0) / np.polyval(den, s0))
    try:
        theta = model.structure_theta(control.tf(gain.real * num, den), clip=False)
    except (ParameterError, np.linalg.LinAlgError, ValueError):
        return None
    sl = model.shape.param_slices
    lo, hi = model.P[sl["theta_min"]], model.P[sl["theta_max"]]
    if margin is not None and not np.all((lo - margin * (hi - lo) <= theta)
                                         & (theta <= hi + margin * (hi - lo))):  # fmt: skip
        return None
    return np.clip(theta, lo, hi)


class Identified:
    """The case's controller (the contract's interface) with theta_hat set, every ``every``
    samples whose time is inside ``window`` (internal units), from the fit of all samples so
    far (:func:`continuous_theta`); one instance per run, since it keeps the samples. The step
    is called [simulation].multirate times per sample with the sample's y."""

    def __init__(self, model: Model, ctl: Controller, window: tuple[float, float],
                 every: int, margin: float | None = None) -> None:  # fmt: skip
        self.model, self.ctl, self.window, self.every = model, ctl, window, every
        sim = model.simulation()
        self.margin, self.rate, self.ts = margin, sim.multirate, sim.ts
        self.shape, self.dtype = ctl.shape, getattr(ctl, "dtype", np.float64)
        self.y: list[float] = []
        self.u: list[float] = []
        self.rows: list[np.ndarray] = []
        self.theta: np.ndarray | None = None
        self.used = 0  # fits that gave a theta

    def rhs(self, *args: Any) -> Any:
        return self.ctl.rhs(*args)

    def law(self, *args: Any) -> Any:
        return self.ctl.law(*args)

    def init_chain(self, *args: Any) -> Any:
        return self.ctl.init_chain(*args)

    def step(self, x: Any, y: float, yr: Any, q: Any, P: Any, dt: float,  # noqa: N803
             **options: Any) -> tuple[np.ndarray, float]:  # fmt: skip
        if len(self.u) % self.rate == 0:  # the first of the sample's steps
            self._sample(float(y))
        x = np.array(x, dtype=float)
        if self.theta is not None:
            x[self.shape.state_slices["theta_hat"]] = self.theta
        x_next, u = self.ctl.step(x, y, yr, q, P, dt, **options)
        self.u.append(float(u))
        return x_next, u

    def _sample(self, y: float) -> None:
        """Record sample j's y and, when due, fit and map (:func:`continuous_theta`)."""
        n, m, j = self.shape.n, self.rate, len(self.y)
        self.y.append(y)
        if j >= n:  # sample j's regression row: n past outputs, the inputs of n past samples
            self.rows.append(np.r_[[-self.y[j - k] for k in range(1, n + 1)],
                                   self.u[m * (j - n):m * j][::-1]])
        t = j * self.ts
        if self.window[0] <= t <= self.window[1] and j % self.every == 0 and j >= 3 * n * m:
            w = np.linalg.lstsq(np.array(self.rows), np.array(self.y[n:]), rcond=None)[0]
            b = w[n:].reshape(n, m).sum(axis=1)  # the single-rate ZOH model's b_1..b_n
            theta = continuous_theta(self.model, w[:n], b, self.margin)
            if theta is not None:
                self.theta, self.used = theta, self.used + 1


def run(model: Model, plant: control.StateSpace, window: tuple[float, float] = (0.5, 5.0),
        every: int = 4, gamma: str = "kept", margin: float | None = None
        ) -> tuple[SimulationResult, int]:  # fmt: skip
    """The case's run on ``plant`` (internal units) with the identifier (``margin``: the box
    test of :func:`continuous_theta`); ``gamma`` "zero" turns the gradient adaptation off.
    Returns the run and how many fits gave a theta."""
    if gamma == "zero":
        P = model.P.copy()  # noqa: N806
        P[model.shape.param_slices["gamma"]] = 0.0
        model = dataclasses.replace(model, P=P)
    ctl = Identified(model, build_controller(model.shape, model.case.name), window, every,
                     margin)
    return runs.run(model, plant, ctl=ctl), ctl.used


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--members", type=int, default=40, metavar="N",
                        help="plants per Monte Carlo family (default 40)")
    parser.add_argument("--window", type=float, nargs=2, default=[0.5, 5.0],
                        metavar=("FROM", "TO"), help="fit inside this time window, ms "
                        "(default 0.5 5: inside the seek, before the runout)")  # fmt: skip
    parser.add_argument("--every", type=int, default=4, help="samples between fits (default 4)")
    parser.add_argument("--gamma", choices=("kept", "zero"), default="kept",
                        help="the gradient adaptation beside the fit (default kept)")
    parser.add_argument("--box-margin", type=float, metavar="X",
                        help="use a fit only if its theta is in the box widened by X box "
                             "widths on each side (default: no such test)")
    parser.add_argument("--noise", type=float, default=0.0, metavar="UM",
                        help="RMS of the measurement noise, um per sample ([simulation].noise, "
                             "method.md 13.4; default 0)")
    parser.add_argument("--case", type=Path, default=vcm.SINGLE_RATE_CASE, metavar="FILE",
                        help="case file whose design is run (default the single-rate set, "
                             "darcgen/cases/vcm_sampled.toml)")
    options = parser.parse_args()
    try:
        model = vcm.sampled_model(options.case.resolve()).with_simulation(noise=options.noise)
        model.output_disturbance()  # a bad noise level is refused before any run
    except (CaseError, ParameterError) as err:
        parser.error(str(err))
    study = vcm.Study.default()
    print(f"{model.case.name}: e_M um as median / p90 / worst (lost), worst L2[e] um, fits used; "
          f"window {options.window} ms, every {options.every} samples, Gamma {options.gamma}"
          + ("" if options.box_margin is None else f", box margin {options.box_margin:g}")
          + (f", noise {options.noise:g} um" if options.noise else ""))
    for family in FAMILIES:
        plants = ([study.full] if family == "nominal" else
                  [study.plant(family, i, vcm.DEFAULT_SEED) for i in range(options.members)])
        values, l2, used = [], [], 0
        for plant in plants:
            res, fits = run(model, vcm._in_case_units(model, plant), tuple(options.window),
                            options.every, options.gamma, options.box_margin)  # fmt: skip
            if res.stable:
                m = runs.metrics(model, res)
                values.append(m["e_M"])
                l2.append(m["L2_e"])
            used += fits > 0
        figures = (f"{np.median(values):.2f} / {np.percentile(values, 90):.2f} / "
                   f"{max(values):.2f}, {max(l2):.2f}" if values else "-")  # fmt: skip
        print(f"{family:>8}: {figures} ({len(plants) - len(values)} lost); a fit used on "
              f"{used} of {len(plants)}", flush=True)

if __name__ == "__main__":
    main()

"""The seed paper's VCM study end to end: reduce, derive, emit, simulate, compare, report.

:func:`run` (``darcgen vcm``) reduces the 12th-order VCM model to the order-4 design model,
derives and emits conventional ARC (k = 0) and D-ARC k = 1, 2, 3 for it, compiles the emitted
C (:func:`build_controller`, the one place controllers are made; the emitted NumPy module when
there is no compiler), runs the seek-and-follow scenario of :mod:`darcgen.analysis.metrics` on a
reduced-model plant with sampled parameters and on the 12th-order model, runs the Monte Carlo
over both uncertain plant families in parallel, and writes ``results.json``, the figures and
``report.md``. Units: ms, um, V inside (every coefficient O(1)..O(1e2)); s, um, V in reports.

Gain selection
--------------
Table 4 of the paper does not carry over (it is written for non-smooth robust terms, in
seconds, and violates its own Lemma 1), so every controller got its gains from one procedure,
a small search over the simulator (everything in ms/um/V):

1. Structure. Parameter box: the design model's theta +-10 % (B(s) is then Hurwitz over the
   whole box by Kharitonov, and b_m > 0). Observer poles p (1, 1 + s, 1 + 2 s, 1 + 3 s), so A0
   is Hurwitz. Robust weights W = w_scale times the certified sqrt(n_theta) (theta_max -
   theta_min). delta = d_i = 0.
2. Tuning set, disjoint from the Monte Carlo (its own seed): the nominal 12th-order model, 24
   12th-order models with every resonance frequency and damping perturbed by up to +-12 %
   (wider than the Monte Carlo's +-10 %, as a margin), four corners (first resonance +-10 %,
   the three upper resonances -10 %, their dampings x1 or x0.9) and six reduced-family plants.
   Objective: the worst over the set of max(e_M / 2.41 um, L2[e] / 1.82 um), the paper's
   Set 1; infinite when any run diverges. Continuous time, the table's setting.
3. Stage 1: 300 to 1000 random draws of (p, s, f_i, r_i; w_scale in {0, 1} for k >= 2)
   without adaptation.
4. Stage 2: Gamma_j = g_0 / max_t |phi_ij|^2 (maximum over the steps i, from a non-adaptive
   run on the design model), which lets every parameter adapt at a comparable rate whatever
   the size of its regressor; g_0 on a grid 0.03..3 for the four best of stage 1.
5. Stage 3: about 1500 random multiplicative steps around the best, each kept if it lowers the
   objective, then 4 significant digits. For k >= 1 stage 3 was run a second time with the
   Lemma-1 condition imposed (kappa_j searched, g_i = 1.001 (N/4) sum_j 1/kappa_j).
6. Validation: the Monte Carlo below, on plants the search never saw.

What the search found:

- The certified robust weights are usable only with large r_i (1e5 .. 1e13): h_i^2 / (4 r_i)
  then adds a moderate gain; the robust condition holds, but the bound it guarantees through
  r_i is loose. For k = 3 no stable setting with the certified W was found (w_scale = 0).
- Lemma 1 (g_i >= (N/4) sum_(j>=2) 1/kappa_j) makes g_i ||Gamma o phi_i||^2 and
  kappa_j ||d alpha_(j-1) / d theta_hat||^2 large together unless Gamma is small, and the loop
  on the 12th-order model tolerates little extra gain (a 18.6 krad/s resonance and a
  25.9 krad/s right-half-plane zero). For k = 1 the search with the condition imposed lost
  little (worst tuning objective 0.75 against 0.65), so the default first-order D-ARC meets all
  five certificates. For k = 2 and 3 it had to shrink Gamma by four or more decades
  (adaptation practically off) and the objective rose to 2.70 and 1.35, so their defaults give
  Lemma 1 up; the certified sets are reported as alternatives.
- More steps do not help on this plant: phi_i and D_i grow by more than an order of magnitude
  per step, so later steps are high-gain paths to the unmodelled resonances; the best worst-case
  objectives were 0.71, 0.75, 1.20 and 0.98 for k = 0..3. Conventional ARC does as well as
  first-order D-ARC here, although the paper says it "can not possibly stabilize this system".

Simulation mode
---------------
The comparison is simulated in continuous time, as the paper's design is stated and judged:
plant and controller integrated jointly by RK4 at the case file's dt (5 us; halving it
changes e_M by under 0.005 um). For k = 0 on the biproper 12th-order model the law is static in
y, so y = C x + D u(y) is an algebraic loop; the simulator solves it at every RK4 stage and
would report a failure to converge as an unstable run. For k >= 1 the input is a controller
state and there is no loop. The same runs are repeated in sampled data (ZOH at Ts = 25 us,
the emitted ``_step``, y_j = C x_j + D u_{j-1}, the firmware setting): the continuous-time gains
lose stability there. The sampled-tuned first-order D-ARC is a design of its own, the case
``darcgen/cases/vcm_sampled.toml`` (:data:`SAMPLED_CASE`; method.md section 22.4): D-ARC
inverts its design model's zeros, and the Hankel model's real zero at -34.8 /ms is a mode a
25 us loop cannot hold, so its design model drops that zero (relative degree 2, shape
(4, 2, 1)) and its input is in units of 11.5 mV (b_m near 1). The study runs that case as a
whole (:func:`sampled_case`: the case's own run, on the study's plants with their input in the
case's unit) on the reduced plant, on the 12th-order model (:func:`sampled_runs`, double and
float C) at 25 us, at 37.88 us and at 25 us with a 5 us computation delay (an input delay,
method.md section 13.1), each with the largest |e| between the samples beside the sampled
metrics (:mod:`darcgen.study.intersample`), and over the Monte
Carlo's plants at 25 us in float C (``monte_carlo_sampled``), each with the distance from
instability of its loop linearized at rest (``linearized``; :mod:`darcgen.cases.linearized`),
which sees the growth too slow for the 20 ms horizon.
"""

from __future__ import annotations

import functools
import json
import math
import os
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .. import pipeline
from ..analysis.families import box_member, perturb_full, theta_box
from ..analysis.metrics import TIME_UNIT_S, Metrics, Scenario, tracking_metrics
from ..analysis.montecarlo import Progress, run_jobs, summarize
from ..build.compiler import find_compiler
from ..cases import CASES_DIR, Model, load
from ..cases import runs as case_runs
from ..cases.baseline import ClassicalLoop, family_of, stored_design
from ..cases.linearized import instability
from ..certificates import certify
from ..discretization import DEFAULT_METHOD
from ..emit.output import check_writable, write_tree
from ..exceptions import CaseError, ParameterError
from ..plant import scale_input
from ..shape import Shape
from ..simulation import Controller, SimulationResult, simulate
from . import report
from .gains import Gains, gain_sets
from .intersample import intersample_error
from .paper import paper_data
from .plants import DESIGN_ORDER, VCM_CASE, DesignModel, design_model, input_floor

if TYPE_CHECKING:
    import control

__all__ = [
    "CONTROLLERS",
    "Study",
    "build_controller",
    "monte_carlo",
    "run",
    "sampled_case",
    "sampled_model",
    "simulate_case",
]

#: Dynamic orders compared, with their names in tables (k = 0 is conventional ARC).
CONTROLLERS: dict[int, str] = {0: "ARC", 1: "D-ARC k=1", 2: "D-ARC k=2", 3: "D-ARC k=3"}
#: Monte Carlo samples per plant family, and the seed of every random draw of the study.
DEFAULT_SAMPLES = 400
DEFAULT_SEED = 5
#: Index of the "Set 1" reduced plant (the table's reduced-model row) in the reduced family.
SET1 = 0
_FAMILIES = ("reduced", "full")
_RECORD_METRICS = ("e_M_um", "L2_e_um", "L2_u_V")
#: The sampled rows of the first-order D-ARC with the sampled gains on the 12th-order model:
#: (Ts, computation delay) in ms and the input updates per sample (None: the case's own, two).
#: 25 us is an HDD servo's rate, 37.88 us the slower 26.4 kHz one, 5 us the computation lag of
#: an interrupt that applies u_j 5 us after reading y_j, simulated as that input delay
#: (method.md section 13.1), and one update per sample the same gains without the multirate
#: output (section 13.3) that they were tuned for.
SAMPLED_SETTINGS: tuple[tuple[float, float, int | None], ...] = (
    (0.025, 0.0, None), (0.03788, 0.0, None), (0.025, 0.005, None), (0.025, 0.0, 1))
#: Seeks per plant in the sampled Monte Carlo: each from rest, theta_hat kept from the one
#: before (method.md section 22.9); the first is the scenario's run.
SEEKS = 4
#: Points per sample at which the error between the samples is evaluated (method.md 13.2).
INTERSAMPLE_POINTS = 10
_RESULTS, _REPORT = "results.json", "report.md"


# -- controllers --------------------------------------------------------------------------------


def build_controller(k: int, prefer: str = "c", float_build: bool = False) -> Controller:
    """The emitted controller of dynamic order ``k`` for the 4th-order design model, ``vcm_k<k>``.

    Made by :func:`darcgen.pipeline.build_controller` (derive, render NumPy and C99, compile the C
    with the closed-loop harness into the content-addressed cache, load; the emitted NumPy
    module without a C compiler), which caches it per process.

    Parameters
    ----------
    k : int
        Dynamic order, 0..3.
    prefer : {"c", "numpy"}
        "numpy" uses the emitted NumPy module even when a compiler exists (for comparisons).
    float_build : bool
        The float C build instead (what firmware runs; needs a compiler).

    Returns
    -------
    Controller
        A :class:`~darcgen.build.ctypes_controller.CController` with the harness, or a
        :class:`~darcgen.build.numpy_controller.NumpyController`.

    Raises
    ------
    CompilerError
        The compiler rejects the emitted C (a bug, never hidden by a fallback).
    """
    return pipeline.build_controller(Shape(DESIGN_ORDER, 1, k), f"vcm_k{k}",
                                     float_build=float_build, prefer=prefer)


# -- the study's fixed data ---------------------------------------------------------------------


@dataclass(frozen=True)
class Study:
    """Plants, scenario and gains of the study (everything a run needs besides the mode).

    ``box`` is the relative half-width of the parameter box around the design model's theta
    (all controllers, and the reduced Monte Carlo family); ``fraction`` the relative
    perturbation of the full model's resonance frequencies and dampings (the full family);
    ``dt`` the RK4 step of the continuous-time runs and ``ts`` the sampling period of the
    sampled-data runs (ms; 25 us, a realistic HDD servo rate). All are the case file's
    ([box].relative, [simulation].fraction, dt, ts).
    """

    full: control.StateSpace
    design: DesignModel
    scenario: Scenario
    box: float
    fraction: float
    dt: float
    ts: float
    gains: dict[int, Gains] = field(default_factory=lambda: dict(gain_sets()["continuous"]))

    @classmethod
    def default(cls, profile_order: int = 4) -> Study:
        """The study of the shipped case file ``darcgen/cases/vcm.toml`` (truth plant, seek,
        horizon, runout, in internal units) with the continuous-time gains; only the track
        pitch, which a generic case file has no key for, comes from the paper's data."""
        model = load(VCM_CASE).build()
        ref, sim, runout = model.reference(), model.simulation(), model.disturbance()
        if runout is None:
            raise CaseError(f"{VCM_CASE}: the VCM study needs the case's [disturbance] (runout)")
        pitch = float(paper_data()["seek"]["track_pitch_um"])
        scenario = Scenario(y_f=ref.height, t_f=ref.time, horizon=sim.horizon, track_um=pitch,
                            runout=runout, profile_order=profile_order)  # fmt: skip
        (box,) = model.case.box
        return cls(model.truth, design_model(model.truth), scenario, box, sim.fraction, sim.dt,
                   sim.ts)  # fmt: skip

    def shape(self, k: int) -> Shape:
        """Shape of the order-k design (n = 4, rho = 1)."""
        return Shape(self.design.a.size, 1, k)

    def parameters(self, k: int) -> np.ndarray:
        """The parameter vector P of the order-k controller."""
        return self.gains[k].parameters(self.shape(k), self.design.theta, self.box)

    def x0(self, k: int) -> np.ndarray:
        """Controller state at t = 0: filters at rest, theta_hat at the design model's theta."""
        shape = self.shape(k)
        x0 = np.zeros(shape.nx)
        x0[shape.state_slices["theta_hat"]] = self.design.theta
        return x0

    def plant(self, family: str, index: int, seed: int) -> control.StateSpace:
        """Member ``index`` of a Monte Carlo family, the same for every worker count."""
        rng = np.random.default_rng([seed, _FAMILIES.index(family), index])
        if family == "reduced":
            n = self.design.a.size  # relative degree 1: m = n - 1
            return box_member(*theta_box(self.design.theta, self.box), n, n - 1, rng)
        return perturb_full(self.full, self.fraction, rng)


# -- one run ------------------------------------------------------------------------------------


@dataclass
class Case:
    """One closed-loop run and the numbers that reproduce it.

    ``x0`` is the controller state handed to the simulator; for k >= 1 the simulator sets the
    u-chain from it with ``init_chain`` at t = 0, so the record reproduces the run exactly.
    """

    k: int
    plant: str
    mode: str
    dt: float
    P: np.ndarray
    x0: np.ndarray
    result: SimulationResult
    metrics: Metrics | None

    def record(self, scenario: Scenario) -> dict[str, Any]:
        """The ``runs`` entry of results.json (numbers in um, V, s)."""
        res = self.result
        out: dict[str, Any] = {
            "controller": CONTROLLERS[self.k],
            "k": self.k,
            "plant": self.plant,
            "mode": self.mode,
            "stable": bool(res.stable),
            "diverged_at_s": None if res.stable else _seconds(res.diverged_at),
            "message": res.message,
            "verdict": res.verdict,
            "criterion": res.criterion,
        }
        values = self.metrics.as_dict() if self.metrics else {}
        for key in ("e_M_um", "L2_e_um", "L2_u_V", "e_F_um", "chattering", "settling_time_s",
                    "runout_attenuation", "u_max_V"):  # fmt: skip
            out[key] = values.get(key)
        out.update(
            time_unit_s=TIME_UNIT_S,
            dt=self.dt,
            profile_order=scenario.profile_order,
            P=self.P.tolist(),
            x0=self.x0.tolist(),
        )
        return out


def _seconds(t: float | None) -> float | None:
    return None if t is None else float(t) * TIME_UNIT_S


def simulate_case(
    study: Study,
    k: int,
    plant: control.StateSpace,
    *,
    label: str = "full",
    mode: str = "continuous",
    gains: Gains | None = None,
    record_x: bool = False,
) -> Case:
    """Run the scenario once: controller ``k`` on ``plant``.

    Parameters
    ----------
    study : Study
    k : int
        Dynamic order (a key of :data:`CONTROLLERS`).
    plant : control.StateSpace
        Truth plant (internal units).
    label : str
        Plant name for the record ("full" or "reduced").
    mode : {"continuous", "sampled"}
        Continuous: RK4 at ``study.dt`` (for k = 0 and the biproper plant the
        simulator solves the algebraic loop at every stage). Sampled: ZOH plant at
        ``study.ts``, the controller's emitted ``_step``, ``y_j = C x_j + D u_{j-1}``.
    gains : Gains, optional
        Instead of the study's gains for k.
    record_x : bool
        Keep the controller state trace.

    Returns
    -------
    Case
        Metrics are None when the run diverged (it is reported, never raised).
    """
    shape = study.shape(k)
    P = (gains or study.gains[k]).parameters(shape, study.design.theta, study.box)
    x0 = study.x0(k)
    dt = study.dt if mode == "continuous" else study.ts
    sc = study.scenario
    res = simulate(
        plant,
        build_controller(k),
        P,
        sc.horizon,
        dt,
        mode=mode,
        reference=sc.reference(shape.nyr),
        output_disturbance=sc.runout,
        x0=x0,
        record_x=record_x,
    )
    metrics = tracking_metrics(res.time, res.e, res.u, sc) if res.stable else None
    return Case(k, label, mode, dt, P, x0, res, metrics)


def sampled_fields(study: Study, case: Case, plant: control.StateSpace, *,
                   float_build: bool = False, delay: float = 0.0,
                   multirate: int = 1) -> dict[str, Any]:  # fmt: skip
    """What a sampled record adds to :meth:`Case.record`: its Ts, input updates per sample
    (``case.dt`` is Ts / multirate), build, computation delay and step method, and the largest
    |e| between the updates (:func:`intersample_error` at :data:`INTERSAMPLE_POINTS` per update;
    None for a run that is not stable, whose numbers only say where the horizon ended)."""
    res, sc = case.result, study.scenario
    e_max = None
    if res.stable:
        e = intersample_error(plant, res.u, case.dt, INTERSAMPLE_POINTS,
                              reference=sc.reference(1), output_disturbance=sc.runout,
                              delay=delay)[1]  # fmt: skip
        e_max = float(np.max(np.abs(e)))
    return {"ts_s": case.dt * multirate * TIME_UNIT_S, "multirate": multirate,
            "float": float_build, "compute_delay_s": delay * TIME_UNIT_S,
            "step_method": DEFAULT_METHOD, "intersample_e_max": e_max,
            "identifier_fits": res.fits}  # fmt: skip


# -- the sampled-data design: a case of its own -------------------------------------------------

#: The sampled-tuned first-order D-ARC (method.md sections 22.4 and 23): its own design model
#: (the Hankel model without its real zero at -34.8 /ms, which a 25 us loop cannot invert:
#: shape (4, 2, 1)), its input unit (11.5 mV), two input updates per sample, gains tuned for
#: them, and the output-error identifier, run through the case machinery.
SAMPLED_CASE = CASES_DIR / "vcm_identified.toml"
#: The single-rate set before it (method.md section 22.8), gradient adaptation only: the case
#: the examples of sections 22.7 to 22.10 measure their levers on.
SINGLE_RATE_CASE = CASES_DIR / "vcm_sampled.toml"


@functools.cache
def sampled_model(path: Path = SAMPLED_CASE) -> Model:
    """The sampled-tuned design's case (or another case file to run on the study's plants, such
    as a set ``darcgen tune`` wrote), built once per process and path.

    Raises
    ------
    CaseError
        The case's internal time or output unit is not the study's (ms, um): only its input
        unit may differ, which :func:`sampled_case` converts.
    """
    model = load(path).build()
    units = model.units
    if (units.internal_time, units.internal_output) != ("ms", "um"):
        raise CaseError(f"{model.case.file}: [units]: the VCM study runs in ms and um; set "
                        "internal_time = \"ms\" and internal_output = \"um\"")  # fmt: skip
    return model


def _in_case_units(model: Model, plant: control.StateSpace) -> control.StateSpace:
    """A study plant (ms/um/V) with its input in the case's internal unit."""
    return scale_input(plant, model.units.input_factor)


def _check_scenario(model: Model, study: Study) -> None:
    """Refuse a case that does not run the study's scenario at its Ts and horizon."""
    sim = model.simulation()
    if not (math.isclose(sim.ts, study.ts) and math.isclose(sim.horizon, study.scenario.horizon)):
        raise CaseError(f"{model.case.file}: [simulation]: must run at the study's "
                        f"Ts = {study.ts} ms and horizon {study.scenario.horizon} ms")  # fmt: skip


def sampled_case(study: Study, plant: control.StateSpace, label: str = "full", *,
                 ts: float | None = None, delay: float = 0.0, multirate: int | None = None,
                 float_build: bool = False) -> Case:  # fmt: skip
    """The sampled-tuned design (:func:`sampled_model`) on a study plant, sampled.

    The run is :func:`darcgen.cases.runs.run` of the case, on ``plant`` with its input in the
    case's unit, so the study runs the case's own design, shape and P; the metrics are the
    study's (:func:`tracking_metrics` of ``study.scenario``, u in V).

    Parameters
    ----------
    study : Study
    plant : control.StateSpace
        Truth plant, ms/um/V.
    label : str
        Plant name for the record.
    ts : float, optional
        Sampling period (ms; default the case's).
    delay : float
        Computation delay (ms), an input delay of the plant (method.md section 13.1).
    multirate : int, optional
        Input updates per sample (default the case's; method.md section 13.3).
    float_build : bool
        The float C build (needs a compiler).

    Returns
    -------
    Case
        ``P`` and ``x0`` in the case's internal units (ms, um, 11.5 mV); ``dt`` the step of
        its records, Ts / multirate.
    """
    model = sampled_model()
    _check_scenario(model, study)
    f = model.units.time_factor
    base = model.case.simulation
    at = model.with_simulation(compute_delay=delay / f, ts=base.ts if ts is None else ts / f,
                               multirate=base.multirate if multirate is None else multirate)
    ctl = case_runs.controller(model, float_build=float_build)
    res = case_runs.run(at, _in_case_units(model, plant), ctl=ctl)
    metrics = _sampled_metrics(study, model, res)
    return Case(model.case.k, label, "sampled", at.simulation().update, model.P, model.x0(),
                res, metrics)  # fmt: skip


def _sampled_metrics(study: Study, model: Model, res: SimulationResult) -> Metrics | None:
    """The study's metrics of a run of the sampled case (its input converted to V), None for a
    run not stable."""
    if not res.stable:
        return None
    return tracking_metrics(res.time, res.e, res.u / model.units.input_factor, study.scenario)


def sampled_design() -> dict[str, Any]:
    """What a sampled-tuned record says of its design: case file, shape and internal units."""
    model = sampled_model()
    units, spec = model.units, model.case.identifier
    return {"case": SAMPLED_CASE.name, "shape": [model.shape.n, model.shape.rho, model.shape.k],
            "internal_units": units.internal() | {"input_V": units.size(units.internal_input)},
            "identifier": None if spec is None else {
                "noise_um": spec.noise * units.output_factor, "accept": spec.accept,
                "margin": spec.margin, "every": spec.every,
                "window_s": [w * units.time_factor * TIME_UNIT_S for w in spec.window],
                "iterations": spec.iterations}}  # fmt: skip


def _sampled_record(study: Study, plant: control.StateSpace, label: str = "full", *,
                    ts: float | None = None, delay: float = 0.0, multirate: int | None = None,
                    float_build: bool = False) -> dict[str, Any]:  # fmt: skip
    """A ``sampled_runs`` record of :func:`sampled_case` (its metrics in um/V, P and x0 in the
    case's internal units, as ``internal_units`` says)."""
    model = sampled_model()
    multirate = model.simulation().multirate if multirate is None else multirate
    case = sampled_case(study, plant, label, ts=ts, delay=delay, multirate=multirate,
                        float_build=float_build)  # fmt: skip
    return (case.record(study.scenario) | {"gains": "sampled-tuned"} | sampled_design()
            | sampled_fields(study, case, _in_case_units(model, plant), float_build=float_build,
                             delay=delay, multirate=multirate))  # fmt: skip


# -- Monte Carlo --------------------------------------------------------------------------------


@functools.cache
def _worker_study(gains: tuple[tuple[int, Gains], ...], box: float, profile_order: int) -> Study:
    return replace(Study.default(profile_order), gains=dict(gains), box=box)


def _mc_task(
    task: tuple[tuple[tuple[tuple[int, Gains], ...], float, int], tuple[int, ...], str,
                tuple[int, ...], int],
) -> list[dict[str, Any]]:
    """Run every controller in ``ks`` on members ``indices`` of one family (a worker's job).

    Top level and fed with plain data so that it pickles: the worker rebuilds the study and
    loads its controllers from the disk cache of compiled designs.
    """
    spec, ks, family, indices, seed = task
    study = _worker_study(*spec)
    rows = []
    for index in indices:
        plant = study.plant(family, index, seed)
        rows += [_row(simulate_case(study, k, plant, label=family), index) for k in ks]
    return rows


def _row(case: Case, index: int) -> dict[str, Any]:
    """A Monte Carlo row: the plant, stability, and the metrics or where the run diverged."""
    row: dict[str, Any] = {"k": case.k, "family": case.plant, "index": index,
                           "stable": case.result.stable}  # fmt: skip
    if case.metrics is not None:
        row.update({key: getattr(case.metrics, key) for key in _RECORD_METRICS})
    else:
        row["diverged_at_s"] = _seconds(case.result.diverged_at)
    return row


def _sampled_task(job: tuple[tuple[tuple[()], float, int], str, tuple[int, ...], int, bool]
                  ) -> list[dict[str, Any]]:  # fmt: skip
    """The sampled-tuned design (:func:`sampled_case`) on members ``indices`` of one family."""
    spec, family, indices, seed, float_build = job
    study, model = _worker_study(*spec), sampled_model()
    ctl = case_runs.controller(model)
    run_ctl = case_runs.controller(model, float_build=float_build)
    rows = []
    for index in indices:
        plant = study.plant(family, index, seed)
        case = sampled_case(study, plant, family, float_build=float_build)
        truth = _in_case_units(model, plant)
        later = case_runs.repeated_seeks(model, truth, run_ctl, SEEKS, first=case.result)[1:]
        rows.append(_row(case, index)
                    | {"linearized": instability(model, ctl, model.P, truth),
                       "fits": case.result.fits,
                       "seeks": [_seek_row(study, model, res) for res in later]})  # fmt: skip
    return rows


def _seek_row(study: Study, model: Model, res: SimulationResult) -> dict[str, Any]:
    """A later seek's stability and metrics (um, V), as :func:`_row` has the first's."""
    m = _sampled_metrics(study, model, res)
    if m is None:
        return {"stable": False}
    return {"stable": True} | {key: getattr(m, key) for key in _RECORD_METRICS}


def _seek_summaries(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """:func:`_families` of each later seek (a member lost before it counts as unstable)."""
    return [{"seek": i + 2, **_families([{"family": r["family"], "index": r["index"]}
                                         | case_runs.later_seek(r, i) for r in rows])}
            for i in range(SEEKS - 1)]  # fmt: skip


def _summary(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Median ("typical"), 90th percentile ("p90") and per-metric maximum ("worst", with the
    [family, index] of the plant where it occurs) over the stable rows."""
    stats = summarize(rows, _RECORD_METRICS)
    where = {key: None if r is None else [r["family"], r["index"]]
             for key, r in stats.worst_row.items()}  # fmt: skip
    return {"samples": stats.samples, "unstable": stats.samples - stats.stable,
            "typical": stats.median, "p90": stats.p90, "worst": stats.worst,
            "worst_at": where}  # fmt: skip


def _families(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """:func:`_summary` over both families, with each family's apart (``by_family``)."""
    return {**_summary(rows),
            "by_family": {f: _summary([r for r in rows if r["family"] == f]) for f in _FAMILIES}}


def _jobs(samples: int, workers: int | None) -> tuple[int, list[tuple[str, tuple[int, ...]]]]:
    """The worker count (default: the machine's cores) and the Monte Carlo's jobs: runs of
    members of each family, about four per worker so that the progress bar moves.

    Raises
    ------
    ParameterError
        ``samples`` or ``workers`` is not a positive integer.
    """
    if isinstance(samples, bool) or not isinstance(samples, int) or samples < 1:
        raise ParameterError(f"Monte Carlo needs samples >= 1, got {samples!r}")
    workers = (os.cpu_count() or 1) if workers is None else int(workers)
    if workers < 1:
        raise ParameterError(f"workers must be >= 1, got {workers}")
    chunk = max(1, math.ceil(samples / (4 * workers)))
    return workers, [(family, tuple(range(i, min(i + chunk, samples))))
                     for family in _FAMILIES for i in range(0, samples, chunk)]  # fmt: skip


def monte_carlo(
    study: Study,
    samples: int = DEFAULT_SAMPLES,
    *,
    workers: int | None = None,
    seed: int = DEFAULT_SEED,
    ks: Iterable[int] | None = None,
    progress: bool = True,
    title: str = "monte carlo",
) -> dict[str, Any]:
    """Every controller on ``samples`` members of each uncertain plant family, in continuous
    time (the sampled-tuned design has its own: :func:`_sampled_monte_carlo`).

    Families: "reduced" (the design model's structure, theta uniform in the box) and "full"
    (the 12th-order model, resonance frequencies and dampings perturbed by
    +-``study.fraction``). Member i of a family depends only on (seed, family, i), so
    results do not depend on the worker count.

    Parameters
    ----------
    study : Study
        Only its gains, box and reference profile are used: every process (this one included,
        so that the worker count cannot change a result) rebuilds the plants from the case
        data, as :meth:`Study.default` does, because python-control models do not pickle.
    samples : int
        Members per family (>= 1).
    workers : int, optional
        Processes (default: the machine's cores); 1 runs serially in this process.
    seed : int
    ks : iterable of int, optional
        Dynamic orders to run (default: every one the study has gains for).
    progress : bool
        Draw a progress bar on stderr.
    title : str
        Its label.

    Returns
    -------
    dict
        ``{"samples", "seed", "modal_fraction", "box", "controllers": {name: {"k", "samples",
        "unstable", "typical", "worst", "worst_at", "by_family": {family: summary}}}}``;
        "typical" is the median and "worst" the maximum of each metric over the stable runs of
        both families (unstable runs are counted, not averaged), "worst_at" the
        ``[family, index]`` of the plant where each maximum occurs.
    """
    workers, jobs = _jobs(samples, workers)
    ks = tuple(study.gains if ks is None else ks)
    spec = (tuple(sorted(study.gains.items())), study.box, study.scenario.profile_order)
    if workers > 1:
        for k in ks:  # compile once here, so the workers only load from the disk cache
            build_controller(k)
    tasks = [(spec, ks, family, indices, seed) for family, indices in jobs]
    rows = [row for part in run_jobs(_mc_task, tasks, workers=workers,
                                     progress=Progress(2 * samples, title,
                                                       None if progress else False),
                                     weight=lambda task: len(task[3]))
            for row in part]  # fmt: skip
    controllers = {CONTROLLERS[k]: {"k": k, **_families([r for r in rows if r["k"] == k])}
                   for k in ks}  # fmt: skip
    return {"samples": samples, "seed": seed, "modal_fraction": study.fraction,
            "box": study.box, "controllers": controllers}  # fmt: skip


# -- the whole study ----------------------------------------------------------------------------


def _roots(values: Iterable[complex]) -> list[list[float]]:
    return [[float(np.real(v)), float(np.imag(v))] for v in values]


def _reduction_summary(study: Study) -> dict[str, Any]:
    """Table 2 and Table 3 of the paper, recomputed (rates in rad/s, gains in um/V)."""
    import control

    dm = study.design
    poles, zeros = dm.poles_zeros()
    return {
        "order": int(dm.a.size),
        "method": "optimal Hankel-norm approximation, no feedthrough",
        "poles": _roots(poles),
        "zeros": _roots(zeros),
        "hankel_error": dm.hankel_error,
        "sigma_5": float(dm.hsv[dm.a.size]),
        "hinf_error": dm.hinf_error,
        "dc_gain_um_per_V": float(control.dcgain(dm.sys)),
        "full_dc_gain_um_per_V": float(control.dcgain(study.full)),
        "a_ms": dm.a.tolist(),
        "b_ms": dm.b.tolist(),
        "theta_ms": dm.theta.tolist(),
    }


def _sampled_summary(study: Study) -> dict[str, Any]:
    """results.json's ``sampled_design``: the sampled-tuned case, its shape and units, the Hankel
    model's zeros it drops ([reduction].fastest_zero) and the zeros and poles it keeps (rad/s)."""
    import control

    model = sampled_model()
    limit = model.case.fastest_zero  # rad/s: the case's file time unit is the study's report unit
    zeros = study.design.poles_zeros()[1]  # rad/s
    return sampled_design() | {
        "fastest_zero_rad_per_s": limit,
        "dropped_zeros_rad_per_s": _roots(z for z in zeros if limit is not None and abs(z) > limit),
        "design_zeros_rad_per_s": _roots(np.asarray(control.zeros(model.design)) / TIME_UNIT_S),
        "design_poles_rad_per_s": _roots(np.asarray(control.poles(model.design)) / TIME_UNIT_S),
    }


def _plant_theta(plant: control.StateSpace) -> list[float]:
    """theta of a reduced-family plant (its observer form holds it: -a in column 0, b in B)."""
    a_col = -np.asarray(plant.A, dtype=float)[:, 0]
    return np.concatenate([-a_col, np.asarray(plant.B, dtype=float)[:, 0]]).tolist()


def comparison(
    study: Study,
    mode: str = "continuous",
    label: str = "continuous-tuned",
    seed: int = DEFAULT_SEED,
) -> tuple[list[dict[str, Any]], dict[tuple[int, str], Case]]:
    """Every controller of ``study.gains`` on the "Set 1" reduced plant and the 12th-order model.

    Returns the records (results.json ``runs``; ``label`` names the gain set) and the cases
    themselves, keyed by ``(k, plant)``, for the figures. "Set 1" is member :data:`SET1` of the
    reduced family drawn with ``seed``.
    """
    set1 = study.plant("reduced", SET1, seed)
    records, cases = [], {}
    for k in study.gains:
        for name, plant in (("reduced", set1), ("full", study.full)):
            case = simulate_case(study, k, plant, label=name, mode=mode)
            record = case.record(study.scenario) | {"gains": label}
            if mode == "sampled":
                record |= sampled_fields(study, case, plant)
            if name == "reduced":
                record["plant_theta"] = _plant_theta(plant)
            records.append(record)
            cases[(k, name)] = case
    return records, cases


def _certified(study: Study, k: int) -> list[str]:
    """Names of the method.md section 4 checks that ``study``'s gains for k pass."""
    certificates = certify(study.shape(k), study.parameters(k))
    return [check.name for check in certificates.checks if check.certified]


def _plain(value: Any) -> Any:
    """``value`` with NumPy scalars and arrays as Python numbers and lists, and non-finite
    floats (e.g. an unmeetable certificate bound) as None, which strict JSON requires."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple | np.ndarray):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def run(
    out_dir: str | os.PathLike[str],
    samples: int = DEFAULT_SAMPLES,
    workers: int | None = None,
    *,
    seed: int = DEFAULT_SEED,
    figures: bool = True,
    progress: bool = True,
) -> dict[str, Any]:
    """The whole VCM study: reduction, comparison table, Monte Carlo, figures and report.

    Parameters
    ----------
    out_dir : path
        Replaced as a whole, in one transaction, by ``results.json``, ``report.md`` and the PNG
        figures (created if needed; refused before any work if it holds other files).
    samples : int
        Monte Carlo members per plant family.
    workers : int, optional
        Processes for the Monte Carlo (default: all cores; 1 = serial).
    seed : int
        Seed of every random draw.
    figures : bool
        Write the figures and report.md (False: results.json only).
    progress : bool
        Progress bar on stderr.

    Returns
    -------
    dict
        The content of results.json.
    """
    start = time.perf_counter()
    owned = [_RESULTS, _REPORT, *map(report.figure_file, report.FIGURES)]
    check_writable(out_dir, owned)  # before the expensive part: the user's to fix first
    study = Study.default()
    results, cases = _tables(study, seed)
    mc = monte_carlo(study, samples, workers=workers, seed=seed, progress=progress)
    other = _with_gains(study, gain_sets()["alternative"])
    mc_other = monte_carlo(
        other, samples, workers=workers, seed=seed, progress=progress, title="alternatives"
    )
    headline = mc["controllers"][CONTROLLERS[1]]
    results["monte_carlo"] = {
        "controller": CONTROLLERS[1],
        "samples": headline["samples"],
        "samples_per_family": samples,
        "typical": headline["typical"],
        "p90": headline["p90"],
        "worst": headline["worst"],
        "unstable": headline["unstable"],
        **{key: mc[key] for key in ("seed", "modal_fraction", "box", "controllers")},
        "alternatives": mc_other["controllers"],
    }
    results["monte_carlo_sampled"] = _sampled_monte_carlo(study, samples, workers, seed,
                                                          progress)  # fmt: skip
    results["baseline"] = classical_baseline(study, samples, seed, workers=workers,
                                             progress=progress)  # fmt: skip
    family, index = headline["worst_at"]["L2_u_V"]
    results["input_floor_V"] = _floors(study, study.plant(family, index, seed))
    files: dict[str, str | bytes] = {}
    if figures:
        traces = {label: _trace(cases[(k, "full")], study) for k, label in CONTROLLERS.items()}
        results["figures"], pngs = report.figures(study.full, study.design.sys, traces,
                                                  study.shape(1).theta_names())  # fmt: skip
        files.update(pngs)
    results["elapsed_s"] = time.perf_counter() - start
    if figures:
        files[_REPORT] = report.markdown(results, procedure_text())
    files[_RESULTS] = json.dumps(_plain(results), indent=1, allow_nan=False) + "\n"
    write_tree(files, out_dir, owned)  # one transaction: the previous set or this one
    return results


def _sampled_monte_carlo(study: Study, samples: int, workers: int | None, seed: int,
                         progress: bool) -> dict[str, Any]:  # fmt: skip
    """The sampled-tuned design (:func:`sampled_case`) over the Monte Carlo's plants (both
    families, ``samples`` each, the study's generators) at the case's Ts, float C build when a
    compiler exists, in ``workers`` processes."""
    single = find_compiler() is not None
    model = sampled_model()
    workers, jobs = _jobs(samples, workers)
    if workers > 1:  # compile once here, so the workers only load from the disk cache
        case_runs.controller(model, float_build=single)
    spec = ((), study.box, study.scenario.profile_order)
    tasks = [(spec, family, indices, seed, single) for family, indices in jobs]
    rows = [row for part in run_jobs(_sampled_task, tasks, workers=workers,
                                     progress=Progress(2 * samples, "sampled monte carlo",
                                                       None if progress else False),
                                     weight=lambda task: len(task[2]))
            for row in part]  # fmt: skip
    return {"controller": CONTROLLERS[model.case.k], "gains": "sampled-tuned", **sampled_design(),
            **_families(rows), "linearized_unstable": sum(r["linearized"] >= 0.0 for r in rows),
            "ts_s": model.simulation().ts * TIME_UNIT_S, "multirate": model.simulation().multirate,
            "float": single, "compute_delay_s": 0.0,
            "step_method": model.simulation().step_method, "seed": seed,
            "identified": {family: sum(r["fits"] > 0 for r in rows if r["family"] == family)
                           for family in _FAMILIES},
            "seeks": _seek_summaries(rows)}  # fmt: skip


def _with_gains(study: Study, gains: dict[int, Gains], profile_order: int | None = None) -> Study:
    """``study`` with other gain sets (and, optionally, another reference profile: 3 is the
    paper's quintic)."""
    scenario = study.scenario
    if profile_order is not None:
        scenario = replace(scenario, profile_order=profile_order)
    return replace(study, scenario=scenario, gains=dict(gains))


def _tables(study: Study, seed: int) -> tuple[dict[str, Any], dict[tuple[int, str], Case]]:
    """Everything of results.json but the Monte Carlo: reduction, gains, certificates, the
    comparison in continuous time and in sampled data, the quintic and the alternatives."""
    runs, cases = comparison(study, seed=seed)
    sampled = comparison(study, "sampled", seed=seed)[0]
    set1 = study.plant("reduced", SET1, seed)
    sampled.append(_sampled_record(study, set1, "reduced") | {"plant_theta": _plant_theta(set1)})
    sampled += sampled_runs(study)
    quintic = _with_gains(study, study.gains, profile_order=3)
    variants = [  # the paper's quintic: impulses in y_r^(4), so only for N = k + 1 <= 3
        simulate_case(quintic, k, study.full).record(quintic.scenario) | {"variant": "quintic"}
        for k in study.gains
        if k + 1 <= quintic.scenario.profile_order
    ]
    other = _with_gains(study, gain_sets()["alternative"])
    alternatives = comparison(other, label="alternative", seed=seed)[0]
    for record in alternatives:
        record["certificates"] = _certified(other, record["k"])
    paper = paper_data()
    results = {
        "hankel_singular_values": study.design.hsv.tolist(),
        "paper_hankel_singular_values": paper["hankel_singular_values"]["values"],
        "reduced": _reduction_summary(study),
        "scenario": study.scenario.as_dict()
        | {
            "time_unit_s": TIME_UNIT_S,
            "peak_acceleration_um_per_ms2": {
                "septic": study.scenario.profile.peak(2),
                "quintic": quintic.scenario.profile.peak(2),
            },
        },
        "simulation": {
            "table_mode": "continuous",
            "dt_continuous": study.dt,
            "ts_sampled": study.ts,
            "integrator": "RK4",
            "intersample_points": INTERSAMPLE_POINTS,
        },
        "gains": {CONTROLLERS[k]: g.as_dict() for k, g in study.gains.items()},
        "certificates": {
            CONTROLLERS[k]: certify(study.shape(k), study.parameters(k)).as_dict()
            for k in study.gains
        },
        "runs": runs,
        "sampled_design": _sampled_summary(study),
        "sampled_runs": sampled,
        "variants": variants,
        "alternative_runs": alternatives,
        "paper_results": paper["paper_results"],
        "elapsed_s": 0.0,
    }
    return results, cases


def sampled_runs(study: Study) -> list[dict[str, Any]]:
    """The sampled-tuned design (:func:`sampled_case`) on the 12th-order model at every
    :data:`SAMPLED_SETTINGS` (Ts, computation delay, input updates per sample): the double
    build, and beside it the float C build (what firmware runs; when a compiler exists) with
    its difference from the double one in % of each metric (``float_vs_double_pct``; None when
    either run is not stable)."""
    builds = (False, True) if find_compiler() is not None else (False,)
    records = []
    for ts, delay, multirate in SAMPLED_SETTINGS:
        pair = [_sampled_record(study, study.full, ts=ts, delay=delay, multirate=multirate,
                                float_build=float_build)
                for float_build in builds]  # fmt: skip
        if len(pair) == 2:
            double, single = pair
            pair[1]["float_vs_double_pct"] = {
                key: None if not (double["stable"] and single["stable"])
                else 100.0 * (single[key] - double[key]) / double[key]
                for key in _RECORD_METRICS
            }  # fmt: skip
        records += pair
    return records


def _floors(study: Study, worst_l2u_plant: control.StateSpace) -> dict[str, float]:
    """:func:`input_floor` at the paper's L2[e] for the table's plants, both profiles, and the
    Monte Carlo plant with the largest L2[u]."""
    l2e = float(paper_data()["paper_results"]["set1"]["L2_e_um"])  # the paper's Table 5 "Set 1"
    sc, quintic = study.scenario, _with_gains(study, {}, profile_order=3).scenario
    floors = {
        f"{label}_{name}": input_floor(plant, ref.reference(1), ref.horizon, l2e)
        for label, plant in (("full", study.full), ("reduced", study.design.sys))
        for name, ref in (("septic", sc), ("quintic", quintic))
    }
    floors["mc_worst_L2_u_plant"] = input_floor(
        worst_l2u_plant, sc.reference(1), sc.horizon, l2e
    )
    return floors | {"at_L2_e_um": l2e}


def _trace(case: Case, study: Study) -> report.Trace:
    """A run's signals in report units, for :mod:`darcgen.study.report`."""
    res = case.result
    return report.Trace(
        time_s=res.time * TIME_UNIT_S,
        y_um=res.y,
        yr_um=res.yr,
        u_V=res.u,
        e_um=res.e,
        w_um=study.scenario.runout(res.time),
        theta_ratio=res.theta_hat / study.design.theta[:, None],
        t_on_s=study.scenario.runout.t_on * TIME_UNIT_S,
    )


# -- the classical baseline ---------------------------------------------------------------------

#: The classical design ``darcgen baseline`` tuned for the sampled VCM: read, never tuned here.
BASELINE_CASE = CASES_DIR / "vcm_baseline.toml"
_BASELINE: dict[str, Any] = {}


def _load_baseline(case: str, box: float, profile_order: int) -> None:
    """A worker's loop of the stored classical design and the study's plants."""
    model = load(case).build()
    _BASELINE.update(loop=ClassicalLoop.of(model, family_of(model), stored_design(model)),
                     study=_worker_study((), box, profile_order))  # fmt: skip


def _baseline_task(job: tuple[str, tuple[int, ...], int]) -> list[dict[str, Any]]:
    """The classical design on members ``indices`` of one study family (a worker's job)."""
    family, indices, seed = job
    loop, study = _BASELINE["loop"], _BASELINE["study"]
    rows = []
    for index in indices:
        plant = study.plant(family, index, seed)
        res, poles = loop.run(plant), loop.poles(plant)
        worst = poles[np.argmax(np.abs(poles))]
        # the loop is linear: its spectral radius decides stability exactly, also where the
        # growth is too slow for the run's envelope to show within the horizon
        row: dict[str, Any] = {"family": family, "index": index,
                               "stable": bool(res.stable and abs(worst) < 1.0),
                               "spectral_radius": float(abs(worst)),
                               "frequency_rad_per_ms": float(abs(np.angle(worst))) / study.ts}
        if row["stable"]:
            metrics = tracking_metrics(res.time, res.e, res.u, study.scenario)
            row.update({key: getattr(metrics, key) for key in _RECORD_METRICS})
        rows.append(row)
    return rows


def classical_baseline(study: Study, samples: int, seed: int, *, workers: int | None = None,
                       progress: bool = True,
                       case: str | os.PathLike[str] = BASELINE_CASE) -> dict[str, Any]:  # fmt: skip
    """results.json's ``baseline``: the stored classical design (PID-lead + notches + low-pass,
    Tustin, with the design model's inverse as feedforward) on the study's scenario at its Ts,
    on the 12th-order model (with the intersample maximum) and over the Monte Carlo's plants
    (both families, ``samples`` each: the sampled D-ARC's), in ``workers`` processes."""
    from threadpoolctl import threadpool_limits

    model = load(os.fspath(case)).build()
    _check_scenario(model, study)
    family, x = family_of(model), stored_design(model)
    loop = ClassicalLoop.of(model, family, x)
    sc = study.scenario
    with threadpool_limits(limits=1):  # small matrices: BLAS threads only cost here
        res = loop.run(study.full)
        entry: dict[str, Any] = {
            "controller": "classical PID-lead + notches + low-pass"
                          + (" + reference feedforward" if model.case.baseline.feedforward
                             else ""),
            "case": os.path.basename(model.case.file),
            "feedforward": model.case.baseline.feedforward,
            "gains": dict(zip(("w_c_rad_per_ms", "a", "b", "c"), model.case.baseline.design,
                              strict=True)),
            "parameters_rad_per_ms": family.describe(x, model.truth),
            "plant": "full", "ts_s": study.ts * TIME_UNIT_S, "stable": bool(res.stable),
            "verdict": res.verdict,
            "spectral_radius": loop.spectral_radius(study.full),
            "feedforward_L2_V": (None if loop.feedforward is None
                                 else float(np.sqrt(np.mean(loop.feedforward**2)))),
        }  # fmt: skip
        if res.stable:
            values = tracking_metrics(res.time, res.e, res.u, sc).as_dict()
            e = intersample_error(study.full, res.u, study.ts, INTERSAMPLE_POINTS,
                                  reference=sc.reference(1), output_disturbance=sc.runout,
                                  delay=model.delay)[1]  # fmt: skip
            entry |= {key: values[key] for key in (*_RECORD_METRICS, "u_max_V",
                                                   "settling_time_s")}  # fmt: skip
            entry["intersample_e_max"] = float(np.max(np.abs(e)))
        workers, chunks = _jobs(samples, workers)
        jobs = [(f, indices, seed) for f, indices in chunks]
        rows = [row for part in run_jobs(
            _baseline_task, jobs, workers=workers, initializer=_load_baseline,
            initargs=(str(case), study.box, sc.profile_order),
            progress=Progress(2 * samples, "baseline monte carlo", None if progress else False),
            weight=lambda job: len(job[1])) for row in part]  # fmt: skip
    lost = [r["frequency_rad_per_ms"] for r in rows if not r["stable"]]
    entry["monte_carlo"] = {**_summary(rows), "seed": seed, "by_family": {
        f: _summary([r for r in rows if r["family"] == f]) for f in _FAMILIES},
        "largest_spectral_radius": max(r["spectral_radius"] for r in rows),
        "unstable_poles_rad_per_ms": [min(lost), max(lost)] if lost else None}  # fmt: skip
    w_c = model.case.baseline.design[0]
    entry["unnotched_modes_rad_per_ms"] = [w for w, _ in family.modes if w <= 2.0 * w_c]
    return entry


def procedure_text() -> str:
    """The "Gain selection" section of this module's docstring (reused by report.md)."""
    doc = __doc__ or ""
    start = doc.index("Gain selection")
    end = doc.index("Simulation mode", start)
    lines = doc[start:end].strip().splitlines()[2:]  # drop the title and its underline
    return "\n".join(lines).strip()

"""A case's closed-loop runs: one run on the truth plant, its metrics, the Monte Carlo.

Everything runs in internal units and is reported in the file's units. The Monte Carlo draws
member i of the case's plant family from ``(seed, i)`` alone (:meth:`Model.plant_sample`), so its
rows do not depend on the worker count.
"""

from __future__ import annotations

import math
import warnings
from collections import Counter
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from ..analysis.disturbances import Runout
from ..analysis.metrics import (
    Envelope,
    Scenario,
    binned,
    envelope,
    overshoot,
    settling_time,
    tracking_metrics,
)
from ..analysis.montecarlo import Progress, run_jobs, summarize
from ..build.ctypes_controller import CController
from ..build.identifier import CIdentifier, IdentifierRun, NumpyIdentifier
from ..exceptions import DarcgenWarning, ParameterError
from ..identification import identifier_slices
from ..pipeline import build_controller, build_identifier
from ..simulation import Controller, SimulationResult, simulate
from .linearized import box_ends, instability
from .model import Case, Model, complex_text

if TYPE_CHECKING:
    import control

__all__ = ["FAST_ERROR_LOOP", "METRICS", "RESOLUTION", "below_resolution", "compare",
           "controller", "identifier_run", "metric_scales", "metrics", "montecarlo", "run",
           "settling_window", "verdict", "rk4_growth", "settling_stop", "warn_fast_error_loop",
           "warn_limits", "warn_rk4_limit"]

#: Metrics reported per run, with the unit each is measured in ("output", "input", "time" or
#: None). settling_time: after the reference's end, to [metrics].settle_band (default 2 % of
#: the move), until a disturbance switches on; overshoot: a fraction of the move.
METRICS = {"e_M": "output", "L2_e": "output", "L2_u": "input", "e_F": "output",
           "u_max": "input", "runout_attenuation": None, "settling_time": "time",
           "overshoot": None}  # fmt: skip

#: The settling band without [metrics].settle_band, as a fraction of the move (2 % settling).
SETTLE_FRACTION = 0.02

#: A double run's metric below this fraction of its scale (:func:`metric_scales`) has no
#: relative float difference, only the absolute one: float resolves 6e-8 of a value, and the
#: float builds' final errors settle at 1e-5 .. 4e-5 of the move (third_order.toml, stage.toml),
#: so a percentage of a smaller double value measures that floor (or the double run's
#: rounding: e_F at 1e-13 of the move gave +7e10 %), not the design.
RESOLUTION = 1e-4

#: |b_m| Ts above which a sampled case is warned about: the motor and third-order examples tune
#: at 1.0, the HDD rigid body written in mA (1.41) has no stable gains.
FAST_ERROR_LOOP = 1.2

#: Bins of the Monte Carlo error envelope (each run is reduced to their extremes).
ENVELOPE_BINS = 500
_NO_RUNOUT = Runout(math.inf, 0.0, (), ())

Array = NDArray[np.float64]


def run(model: Model, plant: control.StateSpace | None = None, ctl: Controller | None = None,
        theta_start: Array | None = None) -> SimulationResult:  # fmt: skip
    """The case's closed-loop run (internal units) on ``plant`` (default the truth plant) behind
    the case's input delay (``[plant].delay`` plus ``[simulation].compute_delay``), with
    ``ctl`` (default the case's emitted controller, :func:`darcgen.pipeline.build_controller`)
    and theta_hat starting at ``theta_start`` (default the design model's theta)."""
    sim = model.simulation()
    ctl = ctl or controller(model)
    x0 = model.x0()
    if theta_start is not None:
        x0[model.shape.state_slices["theta_hat"]] = theta_start
    return simulate(
        model.truth if plant is None else plant,
        ctl,
        model.P,
        sim.horizon,
        sim.step,
        mode=sim.mode,
        step_method=sim.step_method,
        reference=model.reference().signal(model.shape.nyr),
        disturbance=model.basis(),
        output_disturbance=model.output_disturbance(),
        x0=x0,
        delay=model.delay + sim.compute_delay,
        pade_order=sim.pade_order,
        multirate=sim.multirate,
        identifier=identifier_run(model, ctl),
    )


def controller(model: Model, float_build: bool = False) -> Controller:
    """The case's emitted controller (:func:`darcgen.pipeline.build_controller`), with its
    [identifier] linked in when it has one, so that the C harness runs both."""
    removed = None if model.case.identifier is None else model.removed_zeros.size
    return build_controller(model.shape, model.case.name, float_build=float_build,
                            identify=removed)  # fmt: skip


def identifier_run(model: Model, ctl: Controller | None = None) -> IdentifierRun | None:
    """The case's [identifier] as the simulator takes it (None without one): the emitted
    ``<name>_identify``, phi starting at the prior's mean. Its fit is the one ``ctl``'s library
    links (:func:`controller`), else its own build (C when a compiler exists)."""
    settings = model.identifier()
    if settings is None:
        return None
    fit: CIdentifier | NumpyIdentifier
    if isinstance(ctl, CController) and ctl.has_identifier:
        fit = CIdentifier(ctl.lib, ctl.name, model.shape, settings.removed)
    else:
        fit = build_identifier(model.shape, settings.removed, model.case.name)
    mean = settings.constants[identifier_slices(model.shape, settings.removed)["mean"]]
    return IdentifierRun(fit.fit, settings.constants, mean, settings.first, settings.last,
                         settings.every, settings.least, settings.iterations)  # fmt: skip


def repeated_seeks(model: Model, plant: control.StateSpace | None, ctl: Controller, count: int,
                   first: SimulationResult | None = None) -> list[SimulationResult]:  # fmt: skip
    """The scenario ``count`` times on ``plant``, each run from rest with theta_hat where the
    run before it ended (method.md section 22.9): firmware keeps its estimates from one seek
    to the next. Stops after a run not judged stable. ``first`` is the first run when the
    caller has it already."""
    if count < 1:
        raise ParameterError(f"seeks must be >= 1, got {count}")
    done = [first if first is not None else run(model, plant, ctl)]
    while len(done) < count and done[-1].stable:
        done.append(run(model, plant, ctl, theta_start=done[-1].theta_hat[:, -1]))
    return done


def verdict(res: SimulationResult) -> dict[str, Any]:
    """The run's stability verdict, its criterion and growth rate (None when not judged), for
    JSON (method.md §19)."""
    return {"verdict": res.verdict, "criterion": res.criterion,
            "growth_rate": _finite(res.growth_rate)}  # fmt: skip


def metrics(model: Model, res: SimulationResult) -> dict[str, float | None]:
    """The study's metrics (:func:`~darcgen.analysis.metrics.tracking_metrics`) in file units.

    None for every metric of a run that is not stable (diverged, or growing: its numbers only
    say where the horizon happened to end).
    """
    if not res.stable:
        return dict.fromkeys(METRICS)
    sim, ref = model.simulation(), model.reference()
    scenario = Scenario(y_f=ref.height, t_f=ref.settled_at, horizon=sim.horizon,
                        track_um=abs(ref.height), runout=model.disturbance() or _NO_RUNOUT,
                        final_window=0.25 * sim.horizon)  # fmt: skip
    m = tracking_metrics(res.time, res.e, res.u, scenario).as_dict()
    band = model.case.settle_band
    band = SETTLE_FRACTION * abs(ref.height) if band is None else band * model.units.output_factor
    before = res.time < scenario.runout.t_on
    values = {"e_M": m["e_M_um"], "L2_e": m["L2_e_um"], "L2_u": m["L2_u_V"],
              "e_F": m["e_F_um"], "u_max": m["u_max_V"],
              "runout_attenuation": m["runout_attenuation"],
              "settling_time": settling_time(res.time, res.e, band, ref.settled_at,
                                             scenario.runout.t_on),
              "overshoot": overshoot(res.y[before], 0.0, ref.height)}  # fmt: skip
    scale = {"output": model.units.output_factor, "input": model.units.input_factor,
             "time": model.units.time_factor, None: 1.0}  # fmt: skip
    return {k: None if v is None else _finite(v / scale[METRICS[k]]) for k, v in values.items()}


def settling_window(model: Model) -> bool:
    """Whether the case's runs have a settling window: the reference's move is over before the
    horizon and before a disturbance switches on. Without one no settling time is measured, so
    a run without one has not failed to settle."""
    return model.reference().settled_at < settling_stop(model)


def settling_stop(model: Model) -> float:
    """Where a settling window closes (internal time): a disturbance's switch-on, or the
    horizon."""
    return min(model.simulation().horizon, (model.disturbance() or _NO_RUNOUT).t_on)


def _finite(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def float_run(model: Model, double: Mapping[str, float | None],
              plant: control.StateSpace | None = None) -> dict[str, Any]:  # fmt: skip
    """The same run through the float C build, and each metric's difference (:func:`compare`).

    Firmware runs the float build; a loop that amplifies rounding shows it here.

    Raises
    ------
    CaseError
        P or theta_hat's start holds a value float cannot (:meth:`Model.check_float_range`).
    """
    model.check_float_range()
    single_ctl = controller(model, float_build=True)
    return compare(model, double, metrics(model, run(model, plant, ctl=single_ctl)))


def metric_scales(model: Model, double: Mapping[str, Any]) -> dict[str, float]:
    """Each metric's own scale in file units, against which its size is judged: the move
    (reference height) for the output metrics, the double run's u_max for the input metrics,
    the horizon for the settling time, 1 for the ratios (overshoot is a fraction of the move)."""
    u_max = double["u_max"]
    by_unit = {"output": abs(model.case.reference.height), "time": model.case.simulation.horizon,
               "input": 0.0 if u_max is None else abs(u_max), None: 1.0}  # fmt: skip
    return {k: by_unit[unit] for k, unit in METRICS.items()}


def compare(model: Model, double: Mapping[str, Any],
            single: Mapping[str, float | None]) -> dict[str, Any]:  # fmt: skip
    """The float run's metrics and their differences to the double run's.

    Returns
    -------
    dict
        ``metrics`` (the float run's), ``absolute_difference`` (float - double, file units;
        None where either is missing), ``relative_difference`` (float / double - 1, only where
        the double value is at least ``resolution``, else None: a percentage of a value at
        rounding level says nothing) and ``resolution`` (:data:`RESOLUTION` times the metric's
        scale, :func:`metric_scales`).
    """
    resolution = {k: RESOLUTION * scale for k, scale in metric_scales(model, double).items()}
    absolute = {k: None if single[k] is None or double[k] is None else single[k] - double[k]
                for k in METRICS}  # fmt: skip
    relative = {k: None if absolute[k] is None or not 0.0 < resolution[k] <= abs(double[k])
                else single[k] / double[k] - 1.0 for k in METRICS}  # fmt: skip
    return {"metrics": dict(single), "relative_difference": relative,
            "absolute_difference": absolute, "resolution": resolution}  # fmt: skip


def below_resolution(compared: Mapping[str, Any]) -> dict[str, float | None]:
    """The absolute differences of :func:`compare`'s result where it has no relative one."""
    rel, absolute = compared["relative_difference"], compared["absolute_difference"]
    return {k: absolute[k] if rel[k] is None else None for k in METRICS}


# -- Monte Carlo ---------------------------------------------------------------------------------

_WORKER: dict[str, Any] = {}


def _load_worker(case: Case, float_build: bool, box: bool, seeks: int = 1) -> None:
    _WORKER["model"] = case.build()
    _WORKER["float"] = float_build
    _WORKER["box"] = box
    _WORKER["seeks"] = seeks


def _sample(index: int) -> tuple[dict[str, Any], Array | None]:
    """Run member ``index`` of the family (in a worker, or in-process with one job); with the
    float check, the float C build's run of the same plant too. Returns the row and, for a
    stable run, its error binned for the envelope (file units)."""
    model: Model = _WORKER["model"]
    plant = model.plant_sample(index)
    ctl = controller(model)
    res = run(model, plant, ctl)
    row: dict[str, Any] = {"index": index, "stable": bool(res.stable), "message": res.message,
           **verdict(res), **metrics(model, res),
           "linearized": instability(model, ctl, model.P, plant)}  # fmt: skip
    if model.case.identifier is not None:
        row["identifier_fits"] = res.fits
    if _WORKER["box"]:
        ends = box_ends(model, ctl, model.P, plant)
        row["linearized_box"] = None if ends is None else {"distance": ends[0], "at": ends[1]}
    if _WORKER["float"]:
        row["float"] = float_run(model, row, plant)
    if _WORKER["seeks"] > 1:
        later = repeated_seeks(model, plant, ctl, _WORKER["seeks"], first=res)[1:]
        row["seeks"] = [{"stable": bool(r.stable), **metrics(model, r)} for r in later]
    if not res.stable:
        return row, None
    return row, binned(res.time / model.units.time_factor, res.e / model.units.output_factor,
                       ENVELOPE_BINS)  # fmt: skip


def montecarlo(model: Model, samples: int, jobs: int, float_build: bool = False,
               scheduler: str | None = None, box: bool = False, seeks: int = 1
               ) -> tuple[list[dict[str, Any]], dict[str, Any], Envelope | None]:  # fmt: skip
    """The runs on ``samples`` members of the case's plant family, and their summary.

    ``jobs`` worker processes each build the model from ``model.case``, the case as this process
    parsed it (python-control models do not pickle), so an edit of the case file during the run
    cannot reach them; the controllers are compiled here first, into the shared cache. With
    ``scheduler`` (a Dask address) the runs go to that cluster instead
    (:class:`~darcgen.analysis.executor.Executor`). With ``box`` each member's loop is also
    linearized with each adapted estimate at each end of its box
    (:func:`~darcgen.cases.linearized.box_ends`: 2 linearizations more per adapted entry).
    With ``seeks`` > 1 each member runs the scenario that many times, the estimates kept from
    one seek to the next (:func:`repeated_seeks`).

    Returns
    -------
    rows, summary, envelope
        One row per plant (index, stable, message, verdict, criterion, growth rate, the metrics
        in file units, ``linearized``: the distance from instability of the loop linearized at
        rest, :func:`~darcgen.cases.linearized.instability`, and with ``float_build`` the float
        build's comparison, :func:`compare`); the summary has the number of stable runs, the
        count of each verdict, the mean and the worst of each metric over the stable runs, how
        many linearized loops are unstable and the largest distance, how many stable runs did
        not settle ("unsettled": their settling time is None, so it is not in the worst; 0
        without a :func:`settling_window`) and, with ``float_build``, each metric's worst
        relative difference (over the stable runs that have one) and worst absolute difference
        (over those whose double value is below the resolution); the envelope of e (file
        units) over the stable runs, None without one. With ``box`` each row has
        ``linearized_box`` (the distance and which estimate at which end, or None) and the
        summary ``linearized_box_unstable`` (a count) and ``linearized_box_at`` (how many of
        those each estimate's end makes unstable). With ``seeks`` > 1 each row has ``seeks``
        (stable and the metrics of seeks 2, 3, ...; a seek after one not stable is missing) and
        the summary ``seeks``: per seek from the second, the stable count, median and worst.
    """
    if samples < 1:
        raise ParameterError(f"samples must be >= 1, got {samples}")
    if seeks < 1:
        raise ParameterError(f"seeks must be >= 1, got {seeks}")
    if model.case.family.kind == "modal" or model.case.sampler_lag:
        model.plant_sample(0)  # a family that does not fit the case fails before any run
    if float_build:
        model.check_float_range()  # so does a P the float build cannot hold
    if jobs > 1 or scheduler is not None:
        controller(model)  # compile once, into the shared cache
        if float_build:
            controller(model, float_build=True)
    results = run_jobs(_sample, range(samples), workers=jobs, initializer=_load_worker,
                       initargs=(model.case, float_build, box, seeks),
                       progress=Progress(samples, "montecarlo"), scheduler=scheduler)  # fmt: skip
    rows = [row for row, _ in results]
    traces = [trace for _, trace in results if trace is not None]
    stats = summarize(rows, METRICS)
    verdicts = Counter(r["verdict"] for r in rows)
    linear = [r["linearized"] for r in rows if r["linearized"] is not None]
    summary: dict[str, Any] = {"stable": stats.stable, "verdicts": dict(sorted(verdicts.items())),
                               "mean": stats.mean, "p90": stats.p90, "worst": stats.worst,
                               "linearized_unstable": sum(1 for d in linear if d >= 0.0),
                               "linearized_worst": max(linear, default=None)}  # fmt: skip
    if float_build:
        compared = [r["float"] for r in rows if r["stable"]]
        summary["float"] = {
            "worst_relative_difference": _worst([c["relative_difference"] for c in compared]),
            "worst_absolute_difference": _worst([below_resolution(c) for c in compared])}
    if box:
        unstable = [r["linearized_box"] for r in rows
                    if r["linearized_box"] is not None and r["linearized_box"]["distance"] >= 0.0]
        summary["linearized_box_unstable"] = len(unstable)
        summary["linearized_box_at"] = dict(Counter(u["at"] for u in unstable).most_common())
    if seeks > 1:
        summary["seeks"] = [_seek_summary(rows, i) for i in range(seeks - 1)]
    if model.case.identifier is not None:  # plants on which the identifier used a fit
        summary["identified"] = sum(1 for r in rows if r["identifier_fits"] > 0)
    unsettled = sum(1 for r in rows if r["stable"] and r["settling_time"] is None)
    summary["unsettled"] = unsettled if settling_window(model) else 0
    return rows, summary, envelope(traces) if traces else None


def later_seek(row: Mapping[str, Any], i: int) -> dict[str, Any]:
    """A Monte Carlo row's seek i + 2 (its ``seeks`` entry i); a member lost before that seek
    ran it not stable."""
    done = row.get("seeks", ())
    return dict(done[i]) if len(done) > i else {"stable": False}


def _seek_summary(rows: list[dict[str, Any]], i: int) -> dict[str, Any]:
    """The summary of seek i + 2 over the rows."""
    stats = summarize([later_seek(r, i) for r in rows], METRICS)
    return {"seek": i + 2, "stable": stats.stable, "median": stats.median, "p90": stats.p90,
            "worst": stats.worst}  # fmt: skip


def _worst(diffs: list[Mapping[str, float | None]]) -> dict[str, float | None]:
    """Each metric's largest magnitude over ``diffs`` (None where none has one)."""
    values = {k: [abs(v) for v in (d[k] for d in diffs) if v is not None] for k in METRICS}
    return {k: max(v, default=None) for k, v in values.items()}


def warn_limits(model: Model, *, gains: bool = True) -> None:
    """The warnings of a loop that cannot run, whatever the gains (:func:`warn_fast_error_loop`)
    and, with ``gains`` (the case's own, not a search's), with them (:func:`warn_rk4_limit`):
    such a case otherwise only diverges."""
    warn_fast_error_loop(model)
    if gains:
        warn_rk4_limit(model)


def rk4_growth(z: complex) -> float:
    """|R(z)| of the classical RK4 step for y' = lambda y, z = lambda h: a mode with |R| > 1
    grows by that factor per step (on the negative real axis, for |z| > 2.785)."""
    return abs(1.0 + z + z**2 / 2.0 + z**3 / 6.0 + z**4 / 24.0)


def warn_rk4_limit(model: Model) -> None:
    """Warn when a stable mode the RK4 step integrates lies outside its stability region: the
    K-filters' observer poles (the roots of s^n + k_obs), stepped by ``_step_rk4`` at Ts /
    multirate in sampled mode, and in continuous mode also the truth plant's poles, stepped
    with the controller at dt. Such a filter grows by |R(p h)| > 1 per step whatever the law
    does (the exact step has no such limit: it advances the filters exactly)."""
    sim, f = model.simulation(), model.units.time_factor
    if sim.mode == "sampled" and sim.step_method != "rk4":
        return
    h = sim.update if sim.mode == "sampled" else sim.dt
    k_obs = model.P[model.shape.param_slices["k_obs"]]
    modes = [("observer pole", complex(p)) for p in np.roots([1.0, *k_obs])]
    if sim.mode == "continuous":
        modes += [("truth plant pole", complex(p))
                  for p in np.linalg.eigvals(np.asarray(model.truth.A, dtype=float))]  # fmt: skip
    outside = [(what, p) for what, p in modes if p.real < 0 and rk4_growth(p * h) > 1.0]
    if not outside:
        return
    what, p = max(outside, key=lambda m: abs(m[1]))
    step = "Ts / multirate" if sim.mode == "sampled" else "dt"
    fix = (f"move the observer poles below |p| = 2.78 / h = {2.78 * f / h:.4g} "
           f"rad/{model.units.time}, or use step_method = \"exact\""
           if what == "observer pole" else "make [simulation].dt smaller")  # fmt: skip
    warnings.warn(f"{model.case.file}: {what} {complex_text(p * f)} rad/{model.units.time} is "
                  f"outside RK4's stability region at h = {step} = {h / f:.4g} "
                  f"{model.units.time} (|p| h = {abs(p) * h:.3g}, growth "
                  f"{rk4_growth(p * h):.3g} per step): the run diverges whatever the gains; "
                  f"{fix}", DarcgenWarning, stacklevel=2)  # fmt: skip


def warn_fast_error_loop(model: Model) -> None:
    """Warn when a sampled design of N >= 2 steps has |b_m| Ts > :data:`FAST_ERROR_LOOP`: z_1 and
    z_2 are coupled by +-b_m (gains.md section 2), so the error loop's poles multiply to at least
    b_m^2 whatever the gains, and b_m is set by the internal units alone. tune warns before its
    search, and design, simulate and montecarlo too, where such a case otherwise only diverges
    (a maglev written in A: b_m Ts = 24.5, diverged in 7 samples)."""
    sim, b_m = model.simulation(), float(model.theta[model.shape.n])
    if sim.mode == "sampled" and model.shape.nsteps >= 2 and abs(b_m) * sim.ts > FAST_ERROR_LOOP:
        warnings.warn(f"{model.case.file}: b_m = {b_m:.4g} in internal units ties the error loop "
                      f"to at least |b_m|, and b_m Ts = {abs(b_m) * sim.ts:.3g}: the sampled "
                      "loop may have no stable gains; choose internal units with a smaller b_m "
                      f"(b_m Ts below {FAST_ERROR_LOOP}: [units].internal_input or "
                      "internal_output, docs/gains.md section 3)", DarcgenWarning,
                      stacklevel=2)  # fmt: skip

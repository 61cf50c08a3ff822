"""``darcgen tune``'s work on a case: D-ARC gains that minimize the ``[tune]`` objective.

A candidate is a point of a small gain space (:class:`GainSpace`: observer pole magnitude and
spacing, f, r when the robust terms are on, one adaptation scale for the a- and one for the
b-entries of theta, kappa under Lemma 1), mostly in log10, with bounds scaled from the design
model so the same defaults fit a 10 rad/s motor and a 10 krad/s actuator. Gains enter only
through P, so the controller is compiled once and every evaluation is a run of the emitted code
in the case's mode. A candidate is first screened on the nominal truth plant and on
``[tune].screen`` family members: the spectral radius of one linearized sampled period (or the
eigenvalues of the linearized continuous loop) at rest, adaptation frozen
(:mod:`~darcgen.cases.linearized`), and with ``[tune].box_ends`` also with each adapted
estimate at each end of its box on each of them; one unstable on any is scored without a
simulation (a short run cannot see a mode growing slowly, the screen can: method.md section
22.5). The rest are scored by the worst weighted objective over the tuning family (the
nominal truth and ``members`` plants drawn with the tune seed, never the validation seed).
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import os
import pickle
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from ..analysis.executor import Executor
from ..analysis.tune import REJECTED, SearchResult, search, seek_measures, worst_case
from ..shape import Shape
from ..simulation import Controller, SimulationResult
from .linearized import box_ends, instability
from .model import Case, Model, TuneSpec, parameters
from .runs import controller, metrics, run, warn_limits
from .schema import load

if TYPE_CHECKING:
    import control

__all__ = ["GainSpace", "Tuned", "load_for_tuning", "measures", "parameters_of", "screen",
           "screening_family", "space_of", "tune", "tuned_case_text", "tuning_family",
           "tuning_report", "validate"]

Array = NDArray[np.float64]
Row = dict[str, Any]


@dataclass(frozen=True)
class GainSpace:
    """The searched coordinates of a D-ARC design and the gains they stand for.

    Attributes
    ----------
    names : tuple of str
        One per coordinate; all log10 except ``spacing``.
    lower, upper : ndarray
        The search box.
    n, nsteps : int
        Design order and N.
    robust, lemma1 : bool
        w_scale = 1 with searched r (certified), else 0; Lemma 1 met through a searched kappa.
    """

    names: tuple[str, ...]
    lower: Array
    upper: Array
    n: int
    nsteps: int
    robust: bool
    lemma1: bool

    @classmethod
    def of(cls, spec: TuneSpec, shape: Shape, design: control.StateSpace,
           ts: float) -> GainSpace:  # fmt: skip
        """The space for ``shape``, bounds from ``spec`` or scaled from a rate w_m: the
        geometric mean of the design model's nonzero pole magnitudes; for an integrator chain
        (a rigid body: no such pole) a crossover estimate, 0.1 / Ts in sampled mode (a tenth of
        the sampling rate, the sampled servo's usual bandwidth) and b_m^(1 / rho) in continuous
        mode. Observer magnitude in [0.5, 20] w_m, below 1 / Ts in sampled mode; f in
        [1e-3, 30] w_m."""
        poles = np.abs(np.linalg.eigvals(np.asarray(design.A, dtype=float)))
        poles = poles[poles > 1e-9 * max(poles.max(initial=0.0), 1e-300)]
        if poles.size:
            w_m = float(np.exp(np.mean(np.log(poles))))
        elif ts:  # b_m^(1/rho) would move with the input unit, which is no time scale
            w_m = 0.1 / ts
        else:
            b = design.C @ np.linalg.matrix_power(design.A, shape.rho - 1) @ design.B
            w_m = abs(float(np.asarray(b).reshape(()))) ** (1 / shape.rho)
        top = 20.0 * w_m if not ts else min(20.0 * w_m, 1.0 / ts)
        given = dict(spec.bounds)
        ranges: dict[str, tuple[float, float]] = {
            "observer": given.get("observer", (min(0.5 * w_m, 0.1 * top), top)),
            "spacing": given.get("spacing", (0.0, 1.0)),
            "f": given.get("f", (1e-3 * w_m, 30.0 * w_m)),
            "r": given.get("r", (1.0, 1e12)),
            "gamma": given.get("gamma", (1e-12, 1e4)),
            "kappa": given.get("kappa", (1e-4, 10.0)),
        }
        robust, lemma1 = spec.certified, spec.certified and shape.nsteps >= 2
        names = ["observer", "spacing", *(f"f{i}" for i in range(1, shape.nsteps + 1))]
        if robust:
            names += [f"r{i}" for i in range(1, shape.nsteps + 1)]
        names += ["gamma_a", "gamma_b"] + (["kappa"] if lemma1 else [])
        lo, hi = [], []
        for name in names:
            key = name.rstrip("0123456789").removesuffix("_a").removesuffix("_b")
            low, high = ranges[key]
            lo.append(low if key == "spacing" else math.log10(low))
            hi.append(high if key == "spacing" else math.log10(high))
        return cls(tuple(names), np.array(lo), np.array(hi), shape.n, shape.nsteps, robust,
                   lemma1)  # fmt: skip

    def gains(self, v: Array, width: Array | None = None, n_a: int = 0) -> dict[str, Any]:
        """The ``[gains]`` of coordinates ``v``: gamma_j = scale (theta_max_j - theta_min_j)^2
        with the a- or b-scale (``width``: the box's widths, the first ``n_a`` the a-entries;
        None: no adaptation)."""
        x = dict(zip(self.names, (float(c) for c in v), strict=True))
        p, s, N = 10.0 ** x["observer"], x["spacing"], self.nsteps  # noqa: N806 - method.md
        gamma: list[float] = []
        if width is not None:
            scale = np.where(np.arange(width.size) < n_a, 10.0 ** x["gamma_a"],
                             10.0 ** x["gamma_b"])  # fmt: skip
            gamma = [float(g) for g in scale * width**2]
        kappa = [0.0] * N
        g = [0.0] * N
        if self.lemma1:
            kappa = [0.0] + [10.0 ** x["kappa"]] * (N - 1)
            g = [1.001 * N / 4.0 * (N - 1) / kappa[1]] * N
        return {
            "observer_poles": [-p * (1.0 + s * i) for i in range(self.n)],
            "gamma": gamma,
            "w_scale": 1.0 if self.robust else 0.0,
            "delta": 0.0,
            "f": [10.0 ** x[f"f{i}"] for i in range(1, N + 1)],
            "g": g,
            "kappa": kappa,
            "d": [0.0] * N,
            "r": [10.0 ** x[f"r{i}"] for i in range(1, N + 1)] if self.robust else [1.0] * N,
        }

    def start(self) -> Array:
        """The box's centre."""
        return 0.5 * (self.lower + self.upper)


#: The rule of a case without [tune], which both darcgen tune and darcgen baseline search on.
TUNE_REQUIRED = ("table is required by darcgen tune and darcgen baseline (the objective, the "
                 "tuning family and the budget)")


def _spec(model: Model) -> TuneSpec:
    spec = model.case.tune
    if spec is None:
        raise model.case.error("[tune]", TUNE_REQUIRED)
    return spec


def _starting(spec: TuneSpec, ts: float) -> Callable[[Shape, Any], dict[str, Any]]:
    def gains(shape: Shape, design: Any) -> dict[str, Any]:
        space = GainSpace.of(spec, shape, design, ts)
        return {**space.gains(space.start()), "gamma": [0.0] * shape.ntheta}

    return gains


def load_for_tuning(source: str | Path | Case) -> Model:
    """The case (a file, or as parsed) built with gains from the centre of its gain space (its
    own ``[gains]``, if any, are not used)."""
    case = source if isinstance(source, Case) else load(source)
    if case.tune is None:
        raise case.error("[tune]", TUNE_REQUIRED)
    s = case.simulation
    ts = s.ts * case.units.resolved(case.plant.model(), case.reference.height).time_factor
    return case.build(gains=_starting(case.tune, ts if s.mode == "sampled" else 0.0))


def tuning_family(model: Model) -> list[control.StateSpace]:
    """The nominal truth plant and ``[tune].members`` plants of the case's family drawn with
    the tune seed (disjoint from the Monte Carlo's, which uses [simulation].seed)."""
    return [model.truth, *_tune_members(model, _spec(model).members)]


def screening_family(model: Model) -> list[control.StateSpace]:
    """The first ``[tune].screen`` plants of the tune seed's family (the simulated members among
    them): every candidate's linearized loop must be stable on each."""
    return _tune_members(model, _spec(model).screen)


def _tune_members(model: Model, count: int) -> list[control.StateSpace]:
    other = model.with_simulation(seed=_spec(model).seed)
    return [other.plant_sample(i) for i in range(count)]


def measures(model: Model, res: SimulationResult) -> dict[str, float | bool | None]:
    """The run's metrics (:func:`~darcgen.cases.runs.metrics`, file units) with the seek's
    settling time (file time units, from the start of the move until y stays within
    [tune].band, default 1 % of the move, of the target) and overshoot (a fraction of the
    move); None for all of a run not stable. ``settled`` says whether the settling time is
    one: a run that does not settle scores the whole window (the objective's penalty, longer
    than any run's settling), which a report must not print as a time."""
    values: dict[str, float | bool | None] = dict(metrics(model, res))
    if not res.stable:
        return {**values, "settling": None, "overshoot": None, "settled": None}
    ref, sim, f = model.reference(), model.simulation(), model.units.time_factor
    spec = model.case.tune
    band = (spec.band * model.units.output_factor if spec is not None and spec.band
            else 0.01 * abs(ref.height))  # fmt: skip
    disturbance = model.disturbance()
    window = min(sim.horizon, disturbance.t_on) if disturbance is not None else sim.horizon
    start = ref.at if ref.kind == "step" else 0.0
    end = window + 0.5 * res.dt
    settling, overshoot = seek_measures(res.time, res.y, ref.height, start, end, band)
    return {**values, "settling": settling / f, "overshoot": overshoot,
            "settled": settling < end - start}  # fmt: skip


def screen(model: Model, ctl: Controller, P: Array,
           plants: Sequence[control.StateSpace] = (), decay: float = 0.0,
           ends: bool = False) -> float:  # fmt: skip
    """Distance from instability (or from the decay rate ``decay``, per internal time unit) of
    the case's loop linearized at rest with adaptation frozen
    (:func:`~darcgen.cases.linearized.instability`; < 0: stable), the worst over the nominal
    truth plant and ``plants``: a candidate unstable on any of them is rejected unsimulated.
    With ``ends``, also each plant's loops with an adapted estimate at an end of its box
    (:func:`~darcgen.cases.linearized.box_ends`), required stable only: an estimate drifts
    there under a disturbance, it does not start there. A biproper k = 0 loop in continuous
    time is left to the simulation (-1)."""
    worst = -math.inf
    for plant in (None, *plants):
        distance = instability(model, ctl, P, plant, decay)
        worst = max(worst, -1.0 if distance is None else distance)
        at_ends = box_ends(model, ctl, P, plant) if ends and worst < 0.0 else None
        worst = worst if at_ends is None else max(worst, at_ends[0])
        if worst >= 0.0:
            break
    return worst


# -- evaluation (in this process or a worker) ------------------------------------------------

_WORKER: dict[str, Any] = {}


def _load_worker(case: Case) -> None:
    model = load_for_tuning(case)
    _WORKER.update(model=model, ctl=controller(model),
                   plants=tuning_family(model), screened=screening_family(model),
                   space=space_of(model))  # fmt: skip


def space_of(model: Model) -> GainSpace:
    """The gain space of a case built by :func:`load_for_tuning`."""
    sim = model.simulation()
    return GainSpace.of(_spec(model), model.shape, model.design,
                        sim.ts if sim.mode == "sampled" else 0.0)  # fmt: skip


def parameters_of(model: Model, space: GainSpace, v: Array) -> Array:
    """P of coordinates ``v`` (the box, and D(s) with a basis, from the case)."""
    s, sl = model.shape, model.shape.param_slices
    lo, hi = model.P[sl["theta_min"]], model.P[sl["theta_max"]]
    basis = model.case.basis
    return parameters(s, lo, hi, space.gains(v, hi - lo, s.n), _gain_error,
                      d_lambda=None if basis is None else basis.d)  # fmt: skip


def _gain_error(key: str, rule: str) -> Exception:
    return ValueError(f"tuned gains {key}: {rule}")  # the space always fits its shape


def _score(v: tuple[float, ...]) -> float:
    """The worst weighted objective of coordinates ``v`` over the tuning family."""
    model: Model = _WORKER["model"]
    ctl, plants, space = _WORKER["ctl"], _WORKER["plants"], _WORKER["space"]
    P = parameters_of(model, space, np.asarray(v))
    spec = _spec(model)
    distance = screen(model, ctl, P, _WORKER["screened"], spec.decay / model.units.time_factor,
                      spec.box_ends)  # fmt: skip
    if not distance < 0.0:
        return REJECTED + min(distance, 1e6)
    trial = dataclasses.replace(model, P=P)
    return worst_case((measures(trial, run(trial, plant, ctl)) for plant in plants),
                      dict(_spec(model).weights), len(plants))


@dataclass(frozen=True)
class Tuned:
    """A finished tune: the case with the best gains, its coordinates and the search."""

    model: Model
    gains: dict[str, Any]
    space: GainSpace
    result: SearchResult


def search_key(case: Case) -> str:
    """The digest of what a tuning search's objective depends on: the case as parsed (its
    [simulation] flags included), without the gains it replaces and the labels that do not
    change a number. A resumed search must have the key it was started with."""
    kept = dataclasses.replace(case, file="", description="", gains=(), inherited=(), base="")
    return hashlib.sha256(pickle.dumps(kept)).hexdigest()


def tune(case_path: str | Path | Case, state: Path, *, budget: int | None = None, seed: int = 0,
         resume: bool = False, jobs: int = 1, scheduler: str | None = None,
         progress: bool = True) -> Tuned:  # fmt: skip
    """Search the case's gain space by CMA-ES (:func:`darcgen.analysis.tune.search`).

    Parameters
    ----------
    case_path
        A case file with a ``[tune]`` table (its ``[gains]``, if any, are ignored), or such a
        case as loaded (:func:`darcgen.cases.load`, e.g. with [simulation] overrides).
    state
        The search's state file (replaced after every generation).
    budget
        Candidate evaluations (default ``[tune].budget``).
    seed
        The optimizer's seed (the tuning family has its own, ``[tune].seed``).
    resume
        Continue the search stored in ``state``.
    jobs, scheduler
        Where the candidates are scored (:class:`~darcgen.analysis.executor.Executor`).

    Raises
    ------
    CaseError
        The case breaks a rule, has no ``[tune]``, or asks for certified gains on a box over
        which the design model is not certified minimum phase.
    """
    model = load_for_tuning(case_path)  # the workers get this parse, not the file
    spec, space = _spec(model), space_of(model)
    if spec.certified:
        failed = [c.name for c in model.report().checks
                  if not c.certified and c.name == "minimum phase over box"]
        if failed:
            raise model.case.error("[tune].certified", f"{failed[0]} does not hold for this "
                                   "box whatever the gains; narrow [box] or set certified = "
                                   "false")  # fmt: skip
    warn_limits(model, gains=False)  # its gains are the search's
    controller(model)  # compiled once, into the shared cache
    with Executor(jobs, _load_worker, (model.case,), scheduler) as executor:
        result = search(lambda cands: executor.map(_score, [tuple(c) for c in cands]),
                        space.lower, space.upper, spec.budget if budget is None else budget,
                        seed, state, resume=resume, start=space.start(),
                        progress=progress, key=search_key(model.case))  # fmt: skip
    assert result.best_x is not None
    best = dataclasses.replace(model, P=parameters_of(model, space, result.best_x))
    sl = model.shape.param_slices
    width = model.P[sl["theta_max"]] - model.P[sl["theta_min"]]
    return Tuned(best, space.gains(result.best_x, width, model.shape.n), space, result)


def tuning_report(model: Model) -> Mapping[str, Any]:
    """What the tune minimized, for the report: weights, band, family, screen, seeds."""
    spec = _spec(model)
    return {"weights": {k: w for k, w in spec.weights if w}, "band": spec.band or None,
            "members": spec.members, "screen": spec.screen, "decay": spec.decay,
            "box_ends": spec.box_ends, "tune_seed": spec.seed,
            "validation_seed": model.case.simulation.seed, "certified": spec.certified}


# -- the tuned case file and its validation ----------------------------------------------------


def tuned_case_text(case_path: str | Path, out: Path, name: str, gains: Mapping[str, Any],
                    table: str = "gains",
                    simulation: Mapping[str, Any] | None = None) -> str:  # fmt: skip
    """A case file in ``out`` that extends the tuned case with ``gains`` as ``[table]`` (6
    significant digits; the validation runs this file, so it scores what is written). A tuned
    case that extends another itself (one level only) has its own tables copied, on top of the
    same base. ``simulation``: the [simulation] keys the search ran with in place of the file's
    (the command line's flags), written into the file's [simulation] table, which replaces the
    one it extends."""
    import tomllib

    source = Path(case_path)
    data = tomllib.loads(source.read_text())
    head = data.get("case", {})
    base = source if "extends" not in head else source.parent / head["extends"]
    own = {k: v for k, v in data.items() if k not in ("case", table)} if "extends" in head else {}
    if simulation:
        below = tomllib.loads(base.read_text()) if "extends" in head else {}
        own["simulation"] = {**data.get("simulation", below.get("simulation", {})), **simulation}
    via = " (with " + ", ".join(f"{k} = {_toml(v)}" for k, v in simulation.items()) + ")" \
        if simulation else ""
    lines = [f"# Written by darcgen: the [{table}] it found for the case this file extends.",
             "[case]", f"extends = {_toml(os.path.relpath(base.resolve(), out.resolve()))}",
             f"name = {_toml(name)}",
             f"description = {_toml(f'[{table}] tuned by darcgen for ' + source.name + via)}",
             ""]  # fmt: skip
    for other, values in own.items():
        lines += [f"[{other}]", *(f"{k} = {_toml(v)}" for k, v in values.items()), ""]
    lines += [f"[{table}]", *(f"{k} = {_toml(v)}" for k, v in gains.items()), ""]
    return "\n".join(lines)


def _toml(value: Any) -> str:
    """One TOML value of a case file (strings, booleans, numbers, lists and tables of them)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(float(f"{value:.6g}"))
    if isinstance(value, dict):  # a sub-table ([units.define]) as an inline table
        return "{ " + ", ".join(f"{k} = {_toml(v)}" for k, v in value.items()) + " }"
    return "[" + ", ".join(_toml(v) for v in value) + "]"


def _load_validation(case: Case) -> None:
    _WORKER["validation"] = case.build()


def _validation_sample(index: int) -> dict[str, Any]:
    """Member ``index`` of the validation family ([simulation].seed): the Monte Carlo's."""
    model: Model = _WORKER["validation"]
    res = run(model, model.plant_sample(index))
    return {"index": index, "stable": bool(res.stable), **measures(model, res)}


def validate(source: str | Path | Case | Model, samples: int, jobs: int = 1,
             scheduler: str | None = None) -> tuple[Row, list[Row]]:  # fmt: skip
    """The tuned case's (a file, as parsed, or built: tune validates the case file it is about
    to write) nominal run on the truth plant and its runs on ``samples`` members of the
    validation family, with :func:`measures` (file units)."""
    if isinstance(source, Model):
        model = source
    else:
        model = (source if isinstance(source, Case) else load(source)).build()
    res = run(model)
    nominal = {"stable": bool(res.stable), **measures(model, res)}
    with Executor(jobs, _load_validation, (model.case,), scheduler) as executor:
        rows = executor.map(_validation_sample, list(range(samples)))
    return nominal, rows

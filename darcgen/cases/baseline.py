"""``darcgen baseline``'s work on a case: the classical design tuned like the D-ARC one.

The same truth, reference, output disturbance and sampling period as the case's D-ARC runs, the
same ``[tune]`` objective over the same tuning family, the same optimizer and executor, and the
same validation plants; only the controller differs (:class:`~darcgen.analysis.baseline.PidLead`,
Tustin at Ts, stepped by :func:`~darcgen.simulation.linear.simulate_linear`), with the design
model's inverse as reference feedforward unless ``[baseline].feedforward = false``. Its screen is
exact: the loop is linear, so a candidate is simulated only when the spectral radius of its
nominal closed loop is below 1.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from ..analysis.baseline import Feedforward, PidLead, discrete
from ..analysis.executor import Executor
from ..analysis.tune import REJECTED, SearchResult, search, worst_case
from ..simulation import SimulationResult
from ..simulation.linear import closed_loop_matrix, simulate_linear
from .model import BaselineSpec, Case, Model
from .runs import RESOLUTION, metric_scales
from .tune import load_for_tuning, measures, search_key, tuned_case_text, tuning_family

if TYPE_CHECKING:
    import control

__all__ = ["Classical", "ClassicalLoop", "baseline", "baseline_case_text", "classical_run",
           "comparison", "family_of", "feedforward_samples", "stored_design",
           "validate_classical", "with_feedforward"]

Array = NDArray[np.float64]


def family_of(model: Model) -> PidLead:
    """The classical family for the case (sampled at [simulation].ts, or dt without one)."""
    sim = model.simulation()
    return PidLead.of(model.truth, sim.ts or sim.dt)


def with_feedforward(case: Case, on: bool) -> Case:
    """``case`` with ``[baseline].feedforward`` set to ``on`` (the CLI's --no-feedforward)."""
    return replace(case, baseline=replace(case.baseline, feedforward=on))


def feedforward_samples(model: Model) -> Array | None:
    """u_ff = A(s)/B(s) y_r of the case's design model at the sample instants of its runs
    (:class:`~darcgen.analysis.baseline.Feedforward`); None with ``[baseline].feedforward =
    false``. The case's checks already give y_r^(rho) bounded and B(s) Hurwitz."""
    if not model.case.baseline.feedforward:
        return None
    sim = model.simulation()
    ts = sim.ts or sim.dt
    inverse = Feedforward.of(model.design)
    grid = np.arange(int(round(sim.horizon / ts)) + 1) * ts
    return inverse.sampled(model.reference().signal(inverse.order + 1)(grid), ts)


@dataclass(frozen=True)
class ClassicalLoop:
    """The case's sampled loop of one classical design, made once for many plants: the
    controller (Tustin at Ts, the gain set on the nominal truth) and the case's feedforward."""

    model: Model
    controller: tuple[Array, Array, Array, Array]
    feedforward: Array | None

    @classmethod
    def of(cls, model: Model, family: PidLead, v: Array) -> ClassicalLoop:
        return cls(model, _controller(model, family, v), feedforward_samples(model))

    def redesigned(self, family: PidLead, v: Array) -> ClassicalLoop:
        """The same case's loop with the design ``v``: the feedforward depends on the case
        alone, so a search computes it once, not per candidate."""
        return replace(self, controller=_controller(self.model, family, v))

    def run(self, plant: control.StateSpace | None = None) -> SimulationResult:
        """The case's run on ``plant`` (default the truth): its reference, disturbance, delay."""
        model, sim = self.model, self.model.simulation()
        return simulate_linear(model.truth if plant is None else plant, self.controller,
                               sim.horizon, sim.ts or sim.dt, reference=model.reference().signal(1),
                               output_disturbance=model.output_disturbance(), delay=model.delay,
                               feedforward=self.feedforward)  # fmt: skip

    def poles(self, plant: control.StateSpace | None = None) -> NDArray[np.complex128]:
        """The eigenvalues of the loop's state map on ``plant`` (default the truth)."""
        model, sim = self.model, self.model.simulation()
        matrix = closed_loop_matrix(model.truth if plant is None else plant, self.controller,
                                    sim.ts or sim.dt, model.delay)
        return np.asarray(np.linalg.eigvals(matrix), dtype=np.complex128)

    def spectral_radius(self, plant: control.StateSpace | None = None) -> float:
        """Of the loop on ``plant`` (default the truth): < 1 is stable, exactly."""
        return float(np.max(np.abs(self.poles(plant))))


def _controller(model: Model, family: PidLead, v: Array) -> tuple[Array, Array, Array, Array]:
    """The design ``v``'s controller, Tustin at the case's Ts (gain set on the nominal truth)."""
    sim = model.simulation()
    return discrete(family.transfer_function(v, model.truth), sim.ts or sim.dt)


def classical_run(model: Model, family: PidLead, v: Array,
                  plant: control.StateSpace | None = None) -> SimulationResult:  # fmt: skip
    """One run of the classical design ``v`` on ``plant`` (default the truth)."""
    return ClassicalLoop.of(model, family, v).run(plant)


_WORKER: dict[str, Any] = {}


def _load_worker(case: Case) -> None:
    model = load_for_tuning(case)
    family = family_of(model)
    _WORKER.update(model=model, family=family, plants=tuning_family(model),
                   loop=ClassicalLoop.of(model, family, family.lower))  # fmt: skip


def _score(v: tuple[float, ...]) -> float:
    """The worst weighted objective of the classical design ``v`` over the tuning family."""
    model: Model = _WORKER["model"]
    loop = _WORKER["loop"].redesigned(_WORKER["family"], np.asarray(v))
    radius = loop.spectral_radius()
    if not radius < 1.0:
        return REJECTED + min(radius - 1.0, 1e6)
    assert model.case.tune is not None
    plants = _WORKER["plants"]
    return worst_case((measures(model, loop.run(plant)) for plant in plants),
                      dict(model.case.tune.weights), len(plants))


@dataclass(frozen=True)
class Classical:
    """A tuned classical design: the case, the family, the coordinates and the search."""

    model: Model
    family: PidLead
    x: Array
    result: SearchResult


def stored_design(model: Model) -> Array:
    """The coordinates (log10 of w_c, a, b, c) of the case's ``[baseline]`` design."""
    if not model.case.baseline.design:
        raise model.case.error("[baseline]", "has no classical design (w_c, a, b, c): darcgen "
                                             "baseline writes a case file with one")
    return np.log10(np.asarray(model.case.baseline.design))


def baseline_case_text(case_path: str | Path, out: Path, name: str, found: Classical,
                       simulation: Mapping[str, Any] | None = None) -> str:  # fmt: skip
    """A case file in ``out`` that extends the case with the tuned design as ``[baseline]``
    (what the VCM study reads, so it does not tune); ``simulation`` as
    :func:`~darcgen.cases.tune.tuned_case_text`'s."""
    design = dict(zip(BaselineSpec.KEYS, (10.0 ** float(c) for c in found.x), strict=True))
    return tuned_case_text(case_path, out, name,
                           {"feedforward": found.model.case.baseline.feedforward, **design},
                           "baseline", simulation)  # fmt: skip


def baseline(case_path: str | Path | Case, state: Path, *, budget: int | None = None, seed: int = 0,
             resume: bool = False, jobs: int = 1, scheduler: str | None = None,
             progress: bool = True) -> Classical:  # fmt: skip
    """Tune the classical design on the case's ``[tune]`` objective (parameters as
    :func:`darcgen.cases.tune.tune`)."""
    model = load_for_tuning(case_path)
    assert model.case.tune is not None
    family = family_of(model)
    with Executor(jobs, _load_worker, (model.case,), scheduler) as executor:
        result = search(lambda cands: executor.map(_score, [tuple(c) for c in cands]),
                        family.lower, family.upper,
                        model.case.tune.budget if budget is None else budget, seed,
                        state, resume=resume, progress=progress,
                        key=search_key(model.case))  # fmt: skip
    assert result.best_x is not None
    return Classical(model, family, result.best_x, result)


def _load_validation(case: Case, x: tuple[float, ...]) -> None:
    model = load_for_tuning(case)
    _WORKER.update(validation=ClassicalLoop.of(model, family_of(model), np.asarray(x)))


def _validation_sample(index: int) -> dict[str, Any]:
    loop: ClassicalLoop = _WORKER["validation"]
    model = loop.model
    res = loop.run(model.plant_sample(index))
    return {"index": index, "stable": bool(res.stable), **measures(model, res)}


def validate_classical(case_path: str | Path | Case, x: Array, samples: int, jobs: int = 1,
                       scheduler: str | None = None
                       ) -> tuple[dict[str, Any], list[dict[str, Any]]]:  # fmt: skip
    """The classical design's nominal run and its runs on the validation family (the Monte
    Carlo's plants, [simulation].seed), with :func:`~darcgen.cases.tune.measures`."""
    model = load_for_tuning(case_path)
    res = classical_run(model, family_of(model), x)
    nominal = {"stable": bool(res.stable), **measures(model, res)}
    args = (model.case, tuple(float(c) for c in x))
    with Executor(jobs, _load_validation, args, scheduler) as executor:
        rows = executor.map(_validation_sample, list(range(samples)))
    return nominal, rows


def comparison(measures: Sequence[str], darc: Mapping[str, Any], darc_worst: Mapping[str, Any],
               classical: Mapping[str, Any], classical_worst: Mapping[str, Any],
               resolution: Mapping[str, float] | None = None) -> list[dict[str, Any]]:  # fmt: skip
    """D-ARC against the classical design on each objective measure, nominal and Monte Carlo
    worst: both values and D-ARC's excess over the classical one as a fraction (> 0: D-ARC is
    that much larger, i.e. slower or less accurate; None where either run has no value, or the
    classical value is 0 or below the measure's ``resolution``, :func:`resolutions`: a fraction
    of a value at rounding level, an overshoot of 1e-7, says nothing), so the report says by
    how much the one falls behind the other rather than leaving it to the table. Where only
    the classical value's size refuses the fraction, ``nominal_difference`` and
    ``worst_difference`` give D-ARC's excess in the measure's file unit instead (an L2_e of
    5e-5 rad on a 1 rad move is a servo's accuracy, not rounding: D-ARC's 1.3e-4 is behind).
    """

    def small(b: Any, m: str) -> bool:
        return b is not None and (b == 0 or abs(b) < (resolution or {}).get(m, 0.0))

    def excess(a: Any, b: Any, m: str) -> float | None:
        return None if a is None or b is None or small(b, m) else float(a) / float(b) - 1.0

    def difference(a: Any, b: Any, m: str) -> float | None:
        return float(a) - float(b) if a is not None and small(b, m) else None

    rows = []
    for m in measures:
        pairs = {"nominal": (darc.get(m), classical.get(m)),
                 "worst": (darc_worst.get(m), classical_worst.get(m))}  # fmt: skip
        rows.append({"measure": m, "darc": darc.get(m), "classical": classical.get(m),
                     "darc_worst": darc_worst.get(m), "classical_worst": classical_worst.get(m),
                     **{k: excess(a, b, m) for k, (a, b) in pairs.items()},
                     **{f"{k}_difference": difference(a, b, m)
                        for k, (a, b) in pairs.items()}})  # fmt: skip
    return rows


def resolutions(model: Model, classical: Mapping[str, Any],
                measures: Sequence[str]) -> dict[str, float]:  # fmt: skip
    """The least classical value of each objective measure that :func:`comparison` takes a
    fraction of: the float comparison's :data:`~darcgen.cases.runs.RESOLUTION` of the measure's
    scale (the move, the classical run's u_max, the horizon, 1 for the overshoot)."""
    scales = metric_scales(model, classical)
    return {m: RESOLUTION * scales["settling_time" if m == "settling" else m] for m in measures}

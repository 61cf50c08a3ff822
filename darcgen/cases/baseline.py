"""``darcgen baseline``'s work on a case: the classical design tuned like the D-ARC one.

The same truth, reference, output disturbance and sampling period as the case's D-ARC runs, the
same ``[tune]`` objective over the same tuning family, the same optimizer and executor, and the
same validation plants; only the controller differs (:class:`~darcgen.analysis.baseline.PidLead`,
Tustin at Ts, stepped by :func:`~darcgen.simulation.linear.simulate_linear`). Its screen is exact:
the loop is linear, so a candidate is simulated only when the spectral radius of its nominal
closed loop is below 1.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from ..analysis.baseline import PidLead, discrete
from ..analysis.executor import Executor
from ..analysis.tune import REJECTED, SearchResult, search, worst_case
from ..simulation import SimulationResult
from ..simulation.linear import closed_loop_matrix, simulate_linear
from .model import Case, Model
from .tune import load_for_tuning, measures, tuning_family

if TYPE_CHECKING:
    import control

__all__ = ["Classical", "baseline", "classical_run", "family_of", "validate_classical"]

Array = NDArray[np.float64]


def family_of(model: Model) -> PidLead:
    """The classical family for the case (sampled at [simulation].ts, or dt without one)."""
    sim = model.simulation()
    return PidLead.of(model.truth, sim.ts or sim.dt)


def classical_run(model: Model, family: PidLead, v: Array,
                  plant: control.StateSpace | None = None) -> SimulationResult:  # fmt: skip
    """The case's sampled run of the classical design ``v`` on ``plant`` (default the truth),
    the gain set on the nominal truth."""
    sim = model.simulation()
    ts = sim.ts or sim.dt
    ctl = discrete(family.transfer_function(v, model.truth), ts)
    return simulate_linear(model.truth if plant is None else plant, ctl, sim.horizon, ts,
                           reference=model.reference().signal(1),
                           output_disturbance=model.output_disturbance(),
                           delay=model.delay)  # fmt: skip


_WORKER: dict[str, Any] = {}


def _load_worker(case: Case) -> None:
    model = load_for_tuning(case)
    _WORKER.update(model=model, family=family_of(model), plants=tuning_family(model))


def _score(v: tuple[float, ...]) -> float:
    """The worst weighted objective of the classical design ``v`` over the tuning family."""
    model: Model = _WORKER["model"]
    family, plants = _WORKER["family"], _WORKER["plants"]
    x = np.asarray(v)
    sim = model.simulation()
    ctl = discrete(family.transfer_function(x, model.truth), sim.ts or sim.dt)
    radius = float(np.max(np.abs(np.linalg.eigvals(closed_loop_matrix(
        model.truth, ctl, sim.ts or sim.dt, model.delay)))))
    if not radius < 1.0:
        return REJECTED + min(radius - 1.0, 1e6)
    assert model.case.tune is not None
    return worst_case((measures(model, classical_run(model, family, x, plant))
                       for plant in plants), dict(model.case.tune.weights), len(plants))


@dataclass(frozen=True)
class Classical:
    """A tuned classical design: the case, the family, the coordinates and the search."""

    model: Model
    family: PidLead
    x: Array
    result: SearchResult


def baseline(case_path: str | Path, state: Path, *, budget: int | None = None, seed: int = 0,
             resume: bool = False, jobs: int = 1, scheduler: str | None = None,
             progress: bool = True) -> Classical:  # fmt: skip
    """Tune the classical design on the case's ``[tune]`` objective (parameters as
    :func:`darcgen.cases.tune.tune`)."""
    model = load_for_tuning(case_path)
    assert model.case.tune is not None
    family = family_of(model)
    with Executor(jobs, _load_worker, (model.case,), scheduler) as executor:
        result = search(lambda cands: executor.map(_score, [tuple(c) for c in cands]),
                        family.lower, family.upper, budget or model.case.tune.budget, seed,
                        state, resume=resume, progress=progress)  # fmt: skip
    assert result.best_x is not None
    return Classical(model, family, result.best_x, result)


def _load_validation(case: Case, x: tuple[float, ...]) -> None:
    model = load_for_tuning(case)
    _WORKER.update(validation=model, validation_family=family_of(model), x=np.asarray(x))


def _validation_sample(index: int) -> dict[str, Any]:
    model: Model = _WORKER["validation"]
    res = classical_run(model, _WORKER["validation_family"], _WORKER["x"],
                        model.plant_sample(index))  # fmt: skip
    return {"index": index, "stable": bool(res.stable), **measures(model, res)}


def validate_classical(case_path: str | Path, x: Array, samples: int, jobs: int = 1,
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

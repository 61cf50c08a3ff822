"""A case in numbers: the typed data of a case file and the :class:`Model` it builds.

:func:`~darcgen.cases.schema.parse` fills a frozen :class:`Case` (the file's values, checked one
by one); :meth:`Case.build` does the numerical part, whose rules need the models: realization,
scaling to internal units, reduction, the shape, the box and the parameter vector P, which
:func:`parameters` assembles (the one place P is built, for case files and the VCM study's
gain sets alike).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any, ClassVar, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..analysis.disturbances import MeasurementNoise, Runout
from ..analysis.families import Family, box_member, modal_form, theta_box
from ..analysis.references import RestToRest, prefiltered_step
from ..certificates import certify, validate
from ..discretization import DEFAULT_METHOD
from ..exceptions import CaseError, DarcgenError, ParameterError
from ..identification import first_due, identifier_vector
from ..plant import (
    COMMON_ROOT_RTOL,
    canonical_coefficients,
    from_zpk,
    modal_sum,
    nearest_common_root,
    scale_input,
    scale_output,
    scale_time,
    theta_true,
)
from ..reduction import hinf_norm, reduction, without_fast_zeros
from ..shape import Shape
from ..simulation.signals import Basis, LambdaResponse
from .units import Units

if TYPE_CHECKING:
    import control

__all__ = ["BaselineSpec", "BasisSpec", "Case", "Model", "Plant", "Reference", "Simulation",
           "TuneSpec", "complex_text", "gain_parameters", "lagged", "parameters"]

Array = NDArray[np.float64]
Zeros = NDArray[np.complex128]

#: Highest derivative order of y_r that each reference kind keeps bounded.
_REFERENCE_ORDER = {"min_jerk": 3, "septic": 4}


@dataclass(frozen=True)
class BasisSpec:
    """``[basis]`` as written: q as (kind, cycles per file time unit), t_on in file time;
    d, sigma and sigma's box in internal units."""

    q: tuple[tuple[str, float], ...]
    t_on: float
    d: tuple[float, ...]
    sigma: tuple[float, ...]
    sigma_min: tuple[float, ...]
    sigma_max: tuple[float, ...]


@dataclass(frozen=True)
class Plant:
    """A plant as written: ``form`` is "zpk", "tf" or "modal"; ``values`` its lists; ``delay``
    the input delay in file time units (the truth's; a design model has none)."""

    form: str
    values: tuple[tuple[str, tuple[Any, ...] | float], ...]
    delay: float = 0.0

    def model(self) -> control.StateSpace:
        """A well-conditioned realization in the file's units (see :func:`~darcgen.plant.from_zpk`).

        A polynomial form is converted to roots first, so it gets the same modal realization.
        """
        v = dict(self.values)
        if self.form == "modal":
            return modal_sum(v["residues"], v["omegas"], v["zetas"])
        if self.form == "zpk":
            return from_zpk(v["zeros"], v["poles"], float(cast(float, v["gain"])))
        num, den = (np.trim_zeros(np.asarray(v[k], float), "f") for k in ("num", "den"))
        if num.size == 0 or den.size == 0:
            raise CaseError("num and den must have a nonzero coefficient")
        return from_zpk(np.roots(num), np.roots(den), num[0] / den[0])

    def polynomials(self) -> tuple[Array, Array]:
        """Numerator and denominator as written (highest power first), before the realization
        cancels what coincides: a modal sum's are its (minimal) realization's."""
        v = dict(self.values)
        if self.form == "zpk":
            gain = float(cast(float, v["gain"]))
            return gain * np.real(np.poly(v["zeros"])), np.real(np.poly(v["poles"]))
        if self.form == "tf":
            return np.asarray(v["num"], float), np.asarray(v["den"], float)
        a, b = canonical_coefficients(self.model())
        return b, np.concatenate([[1.0], a])


@dataclass(frozen=True)
class Reference:
    """The reference y_r in internal units: a rest-to-rest move or a prefiltered step.

    ``kind`` "min_jerk" (SMART's quintic) and "septic" are :class:`RestToRest` moves of height
    ``height`` and duration ``time`` from t = 0; "step" is a step of ``height`` at ``at`` through
    the critically damped prefilter ``(bandwidth / (s + bandwidth))^order``, whose output has
    ``order`` bounded derivatives (the law reads y_r^(N), so ``order >= N``).
    """

    kind: str
    height: float
    time: float = 0.0
    at: float = 0.0
    order: int = 0
    bandwidth: float = 0.0

    @property
    def bounded_order(self) -> int:
        """Highest derivative of y_r that is bounded (the next one has impulses)."""
        return _REFERENCE_ORDER.get(self.kind, self.order)

    @property
    def settled_at(self) -> float:
        """When the move is over (the step: ten prefilter time constants per order)."""
        if self.kind == "step":
            return self.at + 10.0 * self.order / self.bandwidth
        return self.time

    def signal(self, nyr: int) -> Callable[[ArrayLike], Array]:
        """``t -> (y_r, ..., y_r^(nyr - 1))``, the ``reference`` argument of ``simulate``."""
        if self.kind != "step":
            move = RestToRest(self.height, self.time, self.bounded_order)
            return lambda t: move.derivatives(t, nyr - 1)
        return prefiltered_step(self.height, self.at, self.order, self.bandwidth, nyr)


@dataclass(frozen=True)
class Simulation:
    """Simulation settings in internal units (``ts`` is 0 without a sampled period)."""

    horizon: float
    dt: float
    ts: float
    mode: str
    samples: int
    seed: int
    fraction: float  # the VCM study's modal fraction; the family itself is Case.family
    pade_order: int = 3
    step_method: str = DEFAULT_METHOD
    compute_delay: float = 0.0
    multirate: int = 1
    noise: float = 0.0  # RMS of the measurement noise, one value per sample (output units)

    @property
    def step(self) -> float:
        """The simulator's step: the sampling period in sampled mode, else the RK4 step."""
        return self.ts if self.mode == "sampled" else self.dt

    @property
    def update(self) -> float:
        """The controller's step in sampled mode, Ts / multirate: the period its exact step's
        matrices and its firmware interrupt are for (0 without a sampling period)."""
        return self.ts / self.multirate


@dataclass(frozen=True)
class IdentifierSpec:
    """``[identifier]`` in the file's units: the output-error fit of method.md §23."""

    noise: float  # the measurement noise's RMS the fit assumes (file output units)
    accept: float
    margin: float
    window: tuple[float, float]  # fits between these times (file time units)
    every: int  # samples between fits
    iterations: int  # Gauss-Newton steps per fit


@dataclass(frozen=True)
class Identifier:
    """The fit's settings in internal units and samples: the constants I of
    :func:`darcgen.identification.identifier_vector`, the samples it fits at
    (:func:`darcgen.identification.is_due`) and how many input values each sample holds."""

    constants: Array
    first: int
    last: int
    every: int
    least: int
    iterations: int
    rate: int
    removed: int


@dataclass(frozen=True)
class Firmware:
    """Where the controller runs (``[firmware]``): the core, its clock, and the fraction of
    each sample (of [simulation].ts) the controller's steps may take: ``multirate`` of them
    per sample ([simulation].multirate)."""

    target: str
    clock_hz: float
    budget: float
    ts_seconds: float
    multirate: int = 1

    @property
    def budget_cycles(self) -> float:
        """Cycles one ``_step`` may take: budget * Ts * clock / multirate."""
        return self.budget * self.ts_seconds * self.clock_hz / self.multirate


@dataclass(frozen=True)
class TuneSpec:
    """``[tune]`` as written: what ``darcgen tune`` and ``darcgen baseline`` minimize and where.

    ``weights`` are per metric (darcgen.analysis.tune.WEIGHTS; file units); ``band`` the
    settling band (file output units, 0: 1 % of the move); the tuning family is the nominal
    truth plus ``members`` plants of [simulation]'s family drawn with ``seed`` (not the
    validation seed), and every candidate's linearized loop is screened on the first ``screen``
    of them, each of its modes required to decay at least at ``decay`` (per file time unit),
    and with ``box_ends`` each of those loops with each adapted estimate frozen at each end of
    its box is required stable (projection keeps theta_hat in the box, not at its start);
    ``bounds`` (name, (low, high)) in internal units override the defaults.
    """

    weights: tuple[tuple[str, float], ...]
    band: float
    members: int
    screen: int
    decay: float
    seed: int
    certified: bool
    box_ends: bool
    budget: int
    bounds: tuple[tuple[str, tuple[float, float]], ...]
    validation: int


@dataclass(frozen=True)
class BaselineSpec:
    """``[baseline]``: the classical design's reference feedforward on or off, and the design
    itself when one was found (``darcgen baseline``): w_c (rad per internal time unit) and the
    ratios a, b, c of darcgen.analysis.baseline.PidLead; empty: none."""

    KEYS: ClassVar[tuple[str, ...]] = ("w_c", "a", "b", "c")

    feedforward: bool = True
    design: tuple[float, ...] = ()


@dataclass(frozen=True)
class Case:
    """A parsed, validated case file (all numbers already in internal units except the plant).

    Built by :func:`load` / :func:`parse`; :meth:`build` does the numerical part (realization,
    scaling, reduction, shape, box, parameters), whose checks need the models.
    """

    file: str
    name: str
    description: str
    units: Units
    plant: Plant
    design_model: Plant | None  # [design_model]; None: the design starts from the plant
    reduction: tuple[int, str] | None  # reduces the design model (or the plant without one)
    fastest_zero: float | None  # [reduction].fastest_zero, rad per file time unit (None: keep all)
    k: int
    sampler_lag: float  # [design].sampler_lag, file time units (0: the design model as is)
    zero: tuple[str, ...]  # [design].zero: gains the written law fixes at 0 (ZERO_GAINS order)
    basis: BasisSpec | None
    box: tuple[float, ...]  # (relative,) or theta_min + theta_max
    box_floor: float  # least half-width of a relative box (0: none)
    gains: tuple[tuple[str, tuple[complex, ...] | tuple[float, ...] | float], ...]
    reference: Reference
    disturbance: Runout | None
    simulation: Simulation
    firmware: Firmware | None = None
    family: Family = Family("box")
    settle_band: float | None = None  # [metrics].settle_band, file output units
    tune: TuneSpec | None = None
    baseline: BaselineSpec = BaselineSpec()
    identifier: IdentifierSpec | None = None
    inherited: tuple[str, ...] = ()  # tables that come from the file [case].extends names
    base: str = ""  # that file, as [case].extends gives it

    def error(self, where: str, rule: str) -> CaseError:
        """The one-line error of a rule at ``where`` ("[table].key"); a table the file
        inherits is named as its base's, since that is where it is written."""
        table = where[1:].split("]", 1)[0] if where.startswith("[") else ""
        if table in self.inherited:
            return CaseError(f"{self.file}: {where}: {rule} ([{table}] is {self.base}'s, which "
                             f"this file extends: give a [{table}] table here to replace it)")
        return CaseError(f"{self.file}: {where}: {rule}")

    def build(self, gains: Callable[[Shape, control.StateSpace], Mapping[str, Any]] | None = None
              ) -> Model:  # fmt: skip
        """Realize, scale and (optionally) reduce the plant; shape, box and P; validated.

        ``gains(shape, design_model)`` replaces ``[gains]`` (``darcgen tune`` starts from gains
        it derives from the design model; a case for it need not have any).

        Raises
        ------
        CaseError
            Any rule that needs the models: improper, unreduceable or biproper design models,
            a non-minimum-phase design model or one whose numerator and denominator share a
            root, impossible orders, a box without the nominal model or with 0 in the b_m
            interval, gain lists of the wrong length.
        """
        with np.errstate(all="ignore"), self._rule("[plant]"):
            truth_file = self.plant.model()
        units = self.units.resolved(truth_file, self.reference.height)
        with np.errstate(all="ignore"), self._rule("[units]"):
            truth = self._scaled(truth_file, units)
        _check_finite(self, truth, "[units]")
        if self.design_model is None:
            source, where = truth, "[plant]"
        else:
            with np.errstate(all="ignore"), self._rule("[design_model]"):
                source = self._scaled(self.design_model.model(), units)
            _check_finite(self, source, "[design_model]")
            where = "[design_model]"
        if self.reduction is None:
            self._check_minimal(self.design_model or self.plant, where, units.time)
        design_sys, where, bound, removed = self._design_model(source, where,
                                                               units.time_factor)
        load_a = None  # the A(s) of the truth's load response, without the sampler's lag
        if self.sampler_lag:
            with np.errstate(all="ignore"), self._rule(where):
                load_a = canonical_coefficients(design_sys)[0]
            design_sys = lagged(design_sys, self.sampler_lag * units.time_factor)
            where = "[design].sampler_lag"
        with np.errstate(all="ignore"), self._rule(where):
            a, b = canonical_coefficients(design_sys)
        if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b)) and b[0] != 0.0):
            raise self.error(where, "the design model's coefficients are not finite; choose "
                                    "internal units in which the plant is well scaled")  # fmt: skip
        n, m = a.size, b.size - 1
        zeros = np.roots(b) if m else np.zeros(0)
        if np.any(zeros.real >= 0):
            worst = zeros[np.argmax(zeros.real)] * units.time_factor  # rad per file time unit
            fix = _MINIMUM_PHASE_FIX.get(where, "")
            if where == "[reduction]":  # a reduction's zero past the loop's bandwidth, often
                slowest = np.min(np.abs(zeros[zeros.real >= 0])) * units.time_factor
                fix = (f"give [reduction].fastest_zero below {slowest:.4g} rad/{units.time} "
                       f"(the zeros above it removed, the DC gain kept), {fix}")
            raise self.error(where, f"the design model is not minimum phase (zero at "
                             f"{complex_text(worst)} rad/{units.time}); the truth plant may be, "
                             f"the design model must not: {fix}")
        p, l = (0, 0) if self.basis is None else (len(self.basis.q), len(self.basis.d) - 1)  # noqa: E741
        if p and n < 2:  # no D(s) has degree <= n - 2 < 0: say so, not "allows degree <= -1"
            raise self.error("[design].p", "a first-order design model (n = 1) takes no "
                             "disturbance basis (D(s) needs degree <= n - 2, method.md section "
                             "1); set p = 0 and remove [basis]: [gains].delta bounds a load in "
                             "the y' channel")  # fmt: skip
        if p and not l <= n - 2:
            raise self.error("[basis].d", f"D(s) has degree {l}; the design model (n = {n}) "
                                          f"allows degree <= n - 2 = {n - 2}")  # fmt: skip
        with self._rule("[design].k"):
            shape = Shape(n, n - m, self.k, p, l)
        ref = self.reference
        if ref.bounded_order < shape.nsteps:
            key = "prefilter_order" if ref.kind == "step" else "kind"
            # septic only where it is smooth enough and not the kind already (N = 5 took
            # 'septic keeps only ... (use septic, ...)')
            septic = ref.kind != "septic" and _REFERENCE_ORDER["septic"] >= shape.nsteps
            raise self.error(f"[reference].{key}", f"{ref.kind} keeps only y_r .. "
                             f"y_r^({ref.bounded_order}) bounded; the law needs y_r^(N) with "
                             f"N = {shape.nsteps} (use {'septic, or ' if septic else ''}a step "
                             f"with prefilter_order >= {shape.nsteps})")  # fmt: skip
        theta = theta_true(a, b)
        lo, hi = self._box(shape, theta)
        if self.basis is not None:  # sigma: its own box, theta_hat starting at the centre
            s_lo, s_hi = np.array(self.basis.sigma_min), np.array(self.basis.sigma_max)
            lo, hi = np.concatenate([lo, s_lo]), np.concatenate([hi, s_hi])
            theta = np.concatenate([theta, 0.5 * (s_lo + s_hi)])
        P = self._parameters(shape, lo, hi, None if gains is None else gains(shape, design_sys))
        with self._rule("[gains]"):
            validate(shape, P, self.zero)
        bound = None if bound is None else bound * units.input_factor / units.output_factor
        model = Model(self, units, truth, design_sys, shape, theta, P, bound, load_a, removed)
        with self._rule("[identifier]"):  # the fit's model must hold the removed zeros
            settings = model.identifier()
        if settings is not None and first_due(settings.first, settings.last, settings.every,
                                              settings.least) is None:  # fmt: skip
            raise self.error("[identifier].window", f"no sample in it is due: the fits run at "
                             f"multiples of every = {settings.every} samples, from the "
                             f"{settings.least}th sample on (3 n M), and the window holds "
                             f"samples {settings.first} to {settings.last}; widen it or lower "
                             f"every")  # fmt: skip
        return model

    # -- build steps ---------------------------------------------------------------------------

    @contextmanager
    def _rule(self, where: str) -> Iterator[None]:
        """Turn a numerical library's complaint into a CaseError that says where it came from."""
        try:
            yield
        except CaseError as exc:
            if str(exc).startswith(f"{self.file}: "):
                raise
            raise self.error(where, str(exc)) from None
        except (DarcgenError, ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
            raise self.error(where, str(exc) or type(exc).__name__) from None

    def _check_minimal(self, plant: Plant, where: str, time: str) -> None:
        """Refuse a design model (``plant``, written at ``where``) whose numerator and
        denominator share a root: its theta is not identifiable (darcgen.plant.coprime). The
        truth plant of a case with a [design_model] or a [reduction] may (it is only simulated);
        a reduction drops such a pair (its Hankel singular value is near 0)."""
        with np.errstate(all="ignore"), self._rule(where):
            common = nearest_common_root(*plant.polynomials())
        if common is not None and common.shared:
            fix = ("a [design_model] without it, or a [reduction]" if where == "[plant]"
                   else "a [reduction]")  # fmt: skip
            raise self.error(where, f"numerator and denominator share the root "
                             f"{complex_text(common.root)} rad/{time} (within a relative "
                             f"{COMMON_ROOT_RTOL:g} of their coefficients), so the design "
                             f"model is not minimal and the K-filters cannot identify its "
                             f"coefficients: cancel the root, or give {fix}")  # fmt: skip

    @staticmethod
    def _scaled(sys: control.StateSpace, units: Units) -> control.StateSpace:
        """``sys`` (file units) in internal units."""
        return scale_input(scale_output(scale_time(sys, 1.0 / units.time_factor),
                                        units.output_factor), units.input_factor)  # fmt: skip

    def _design_model(self, source: control.StateSpace, where: str, time_factor: float
                      ) -> tuple[control.StateSpace, str, float | None, Zeros]:  # fmt: skip
        """The design model (``source``: the plant, or [design_model], named ``where``; or its
        reduction, without zeros above [reduction].fastest_zero: ``time_factor`` internal time
        units per file time unit), the table it comes from, the reduction's error bound, and
        the zeros removed (internal units; complex)."""
        if self.reduction is None:
            d = float(np.asarray(source.D)[0, 0])
            if d != 0.0:
                what = "the plant" if where == "[plant]" else "the design model"
                raise self.error(where, f"{what} is biproper (feedthrough D = {d:.4g}) and "
                                        "there is no [reduction]: the design model needs "
                                        "relative degree >= 1")  # fmt: skip
            return source, where, None, np.zeros(0, dtype=complex)
        order, method = self.reduction
        if not 1 <= order < source.nstates:
            raise self.error("[reduction].order", f"must be in 1..{source.nstates - 1} "
                                                  f"({where} has order {source.nstates}), "
                                                  f"got {order}")  # fmt: skip
        options = {"feedthrough": "none"} if method == "hankel" else {}
        with np.errstate(all="ignore"), self._rule("[reduction]"):
            reduced = reduction(source, order, method, **options)
        red = reduced.model
        d = float(np.asarray(red.D)[0, 0])
        if d != 0.0:
            raise self.error("[reduction].method", f"{method!r} keeps the feedthrough D = "
                                                   f"{d:.4g}; the design model needs relative "
                                                   "degree >= 1 (use 'hankel')")  # fmt: skip
        _check_finite(self, red, "[reduction]")
        if self.fastest_zero is None:
            return red, "[reduction]", reduced.bound, np.zeros(0, dtype=complex)
        import control
        with np.errstate(all="ignore"), self._rule("[reduction].fastest_zero"):
            fast, removed = without_fast_zeros(red, self.fastest_zero / time_factor)
            stable = bool(np.all(np.linalg.eigvals(np.asarray(red.A)).real < 0))
            # ||G - G_r'|| <= ||G - G_r|| + ||G_r - G_r'|| (no bound through a pole on the axis)
            bound = reduced.bound + hinf_norm(control.parallel(red, -fast)) if stable else None
        _check_finite(self, fast, "[reduction].fastest_zero")
        return fast, "[reduction]", bound, removed

    def _box(self, shape: Shape, theta: Array) -> tuple[Array, Array]:
        """The box of the plant's part of theta (-a, b); sigma's box is in [basis]."""
        names, size = shape.theta_names(), theta.size
        what = "n_theta" if shape.p == 0 else "n + m + 1 (the plant's -a and b)"
        if len(self.box) == 1:  # theta -+ max(relative |theta|, floor)
            lo, hi = theta_box(theta, self.box[0])
            lo, hi = np.minimum(lo, theta - self.box_floor), np.maximum(hi, theta + self.box_floor)
            empty = [j for j in range(size) if not lo[j] < hi[j]]
            if empty:
                raise self.error("[box].relative", f"theta[{empty[0]}] ({names[empty[0]]}) of "
                                 "the design model is 0, so a relative box is empty there; "
                                 "give [box].floor (an absolute half-width, internal units) "
                                 "or theta_min/theta_max")
        else:
            half = len(self.box) // 2
            lo, hi = np.array(self.box[:half]), np.array(self.box[half:])
            for key, v in (("theta_min", lo), ("theta_max", hi)):
                if v.size != size:
                    raise self.error(f"[box].{key}", f"must have {what} = {size} entries, got "
                                                     f"{v.size}")  # fmt: skip
            for j in range(size):
                if not lo[j] <= theta[j] <= hi[j]:
                    raise self.error("[box]", f"the box must contain the nominal model: "
                                              f"theta[{j}] ({names[j]}) = {theta[j]:.6g} is "
                                              f"outside [{lo[j]:.6g}, {hi[j]:.6g}]")  # fmt: skip
        ib = shape.ib
        if lo[ib] <= 0.0 <= hi[ib]:
            raise self.error("[box]", f"the b_m interval [{lo[ib]:.6g}, {hi[ib]:.6g}] contains "
                                      "0; the sign of b_m must be known")  # fmt: skip
        return lo, hi

    def _parameters(self, shape: Shape, lo: Array, hi: Array,
                    gains: Mapping[str, Any] | None) -> Array:  # fmt: skip
        """The flat P (contract.md) from [gains], checking every length against the shape."""
        if gains is None and not self.gains:
            raise self.error("[gains]", "table is required (a case with a [tune] table gets "
                                        "its gains from darcgen tune CASE)")  # fmt: skip
        return parameters(shape, lo, hi, dict(self.gains) if gains is None else gains,
                          lambda key, rule: self.error(f"[gains].{key}", rule),
                          d_lambda=None if self.basis is None else self.basis.d)  # fmt: skip


@dataclass(frozen=True)
class Model:
    """The numbers of a case in internal units, ready for design, simulation and certificates.

    Attributes
    ----------
    case : Case
    units : Units
        With "auto" resolved.
    truth, design : control.StateSpace
        Truth plant and design model (internal units); the same object without [design_model]
        and [reduction].
    shape : Shape
    theta : ndarray
        theta_hat's start (method.md order): the design model's -a and b, then the centre of
        sigma's box.
    P : ndarray
        The flat parameter vector (contract.md order).
    reduction_bound : float or None
        With a reduction: the bound on ``||G_s - G_s,r||_inf`` of its stable part (which is
        also ``||G - G_r||_inf``'s), in file output per file input units (method.md §16).
    load_a : ndarray or None
        With [design].sampler_lag: the design model's a before the lag, which the truth's load
        response D(s)/A(s) Lambda is filtered by (a load does not pass the sampler, and the
        truth is the same with or without the lag); None: the design model's.
    removed_zeros : ndarray
        The zeros [reduction].fastest_zero removed from the design model (internal units,
        complex; empty without): the output-error identifier puts them back (method.md §23).
    """

    case: Case
    units: Units
    truth: control.StateSpace
    design: control.StateSpace
    shape: Shape
    theta: Array
    P: Array
    reduction_bound: float | None = None
    load_a: Array | None = None
    removed_zeros: Zeros = field(default_factory=lambda: np.zeros(0, dtype=complex))

    def check_float_range(self) -> None:
        """Refuse a P or theta_hat start the float build cannot hold (a value that overflows
        float or rounds to 0): its runs would be of another controller than the case's.

        Raises
        ------
        CaseError
            The first such entry, with the unit fix.
        """
        named = [*((key, self.P[sl]) for key, sl in self.shape.param_slices.items()),
                 ("theta", self.theta)]  # fmt: skip
        for key, values in named:
            bad = [v for v in values if out_of_range(v, True)]
            if bad:
                raise self.case.error("[units]", f"the float build: {key} holds {bad[0]:.4g}, "
                                      "out of the range of float; " + UNIT_FIX)

    def report(self) -> Any:
        """The certificates of method.md section 4 (:func:`~darcgen.certificates.certify`)."""
        return certify(self.shape, self.P)

    def structure_theta(self, plant: Any, clip: bool = True) -> Array:
        """theta of ``plant`` (internal units, the design model's order) in the design model's
        structure: its zeros above [reduction].fastest_zero replaced as the design model's are
        (method.md section 16.1), clipped into the box (unless ``clip`` is False: how far
        outside it a fitted model lies is a test of the fit), where a plant drawn at the box's
        edge may fall a rounding outside; sigma (a disturbance basis) as at the start. The
        start that knows the plant (method.md section 22.9).

        Raises
        ------
        ParameterError
            ``plant`` has another order or relative degree than the design model.
        """
        system = plant
        if self.case.fastest_zero is not None:
            system, _ = without_fast_zeros(system,
                                           self.case.fastest_zero / self.units.time_factor)
        a, b = canonical_coefficients(system)
        s = self.shape
        if (a.size, a.size - b.size + 1) != (s.n, s.rho):
            raise ParameterError(f"the plant has order {a.size} and relative degree "
                                 f"{a.size - b.size + 1} in the design model's structure, "
                                 f"which has ({s.n}, {s.rho})")
        theta = theta_true(a, b)
        theta = np.concatenate([theta, self.theta[theta.size:]])  # sigma: as at the start
        sl = s.param_slices
        return np.clip(theta, self.P[sl["theta_min"]], self.P[sl["theta_max"]]) if clip else theta

    def x0(self) -> Array:
        """Controller state at t = 0: filters at rest, theta_hat at the design model's theta."""
        x0 = np.zeros(self.shape.nx)
        x0[self.shape.state_slices["theta_hat"]] = self.theta
        return x0

    def reference(self) -> Reference:
        """The reference with height and times in internal units."""
        r, f = self.case.reference, self.units.time_factor
        return Reference(r.kind, r.height * self.units.output_factor, r.time * f, r.at * f,
                         r.order, r.bandwidth / f)  # fmt: skip

    def disturbance(self) -> Runout | None:
        """The output disturbance in internal units (amplitudes, t_on, rad per time unit)."""
        w = self.case.disturbance
        if w is None:
            return None
        f, g = self.units.time_factor, self.units.output_factor

        def terms(items: tuple[tuple[float, float], ...]) -> tuple[tuple[float, float], ...]:
            return tuple((a * g, 2.0 * math.pi * cycles / f) for a, cycles in items)

        return Runout(w.t_on * f, w.constant * g, terms(w.cos_terms), terms(w.sin_terms))

    def basis(self) -> Basis | None:
        """The controller's q(t) in internal units (None without a basis)."""
        spec = self.case.basis
        if spec is None:
            return None
        f = self.units.time_factor
        return Basis(tuple((kind, 2.0 * math.pi * cycles / f) for kind, cycles in spec.q),
                     spec.t_on * f)  # fmt: skip

    def output_disturbance(self) -> Callable[[ArrayLike], Array] | None:
        """What the plant adds to its measured output: the runout, with a basis the response
        ``D(s)/A(s) Lambda`` with the design model's A, without [design].sampler_lag's factor
        (``load_a``; see darcgen.simulation.signals), and [simulation].noise."""
        sim, basis = self.simulation(), self.basis()
        terms: list[Callable[[ArrayLike], Array]] = []
        runout = self.disturbance()
        if runout is not None:
            terms.append(runout)
        if basis is not None:
            n, spec = self.shape.n, self.case.basis
            assert spec is not None
            a = -self.theta[:n] if self.load_a is None else self.load_a
            terms.append(LambdaResponse(tuple(a), spec.d, spec.sigma, basis))
        if sim.noise:
            terms.append(MeasurementNoise(sim.noise, sim.ts, sim.horizon, sim.seed))
        if len(terms) < 2:
            return terms[0] if terms else None
        return lambda t: sum((w(t) for w in terms[1:]), terms[0](t))

    def identifier(self) -> Identifier | None:
        """[identifier] in internal units and samples (None without the table): its constants
        for this P, the first and last sample of its window, and its least record (3 n M
        samples, the prototype's: fewer leave the fit to the prior alone)."""
        spec, sim = self.case.identifier, self.simulation()
        if spec is None:
            return None
        f, rate = self.units.time_factor, sim.multirate
        constants = identifier_vector(self.shape, self.P, self.removed_zeros,
                                      spec.noise * self.units.output_factor, spec.accept,
                                      spec.margin, sim.update)  # fmt: skip
        first = math.ceil(spec.window[0] * f / sim.ts - 1e-9)  # the samples inside the window
        last = math.floor(spec.window[1] * f / sim.ts + 1e-9)
        return Identifier(constants, first, last, spec.every, 3 * self.shape.n * rate,
                          spec.iterations, rate, self.removed_zeros.size)

    def with_simulation(self, **changes: Any) -> Model:
        """This model with ``[simulation]`` keys replaced (file units), the design and P kept:
        one lever tried on the same controller (another seed, horizon, Ts, input rate)."""
        sim = replace(self.case.simulation, **changes)
        return replace(self, case=replace(self.case, simulation=sim))

    def simulation(self) -> Simulation:
        """Simulation times in internal units."""
        s, f = self.case.simulation, self.units.time_factor
        return Simulation(s.horizon * f, s.dt * f, s.ts * f, s.mode, s.samples, s.seed,
                          s.fraction, s.pade_order, s.step_method,
                          s.compute_delay * f, s.multirate,
                          s.noise * self.units.output_factor)  # fmt: skip

    @property
    def delay(self) -> float:
        """The truth plant's input delay in internal time units (every family member's too)."""
        return self.case.plant.delay * self.units.time_factor

    def plant_sample(self, index: int) -> control.StateSpace:
        """Member ``index`` of the Monte Carlo family (the same for every worker count).

        "box": the design model's structure with theta uniform in the box (observer form);
        "modal": the truth plant's modes perturbed (:mod:`~darcgen.analysis.families`); both
        times the family's loop-gain factor. A box family of a design on [design].sampler_lag
        is refused (:data:`BOX_WITH_LAG`).
        """
        fam = self.case.family
        rng = np.random.default_rng([self.case.simulation.seed, index])
        if fam.kind == "modal":
            with self.case._rule("[family]"):
                return fam.modal_member(modal_form(self.truth), index, rng)
        if self.case.sampler_lag:
            raise self.case.error("[design].sampler_lag", BOX_WITH_LAG)
        sl = self.shape.param_slices
        return fam.loop_scaled(box_member(self.P[sl["theta_min"]], self.P[sl["theta_max"]],
                                          self.shape.n, self.shape.m, rng), rng)  # fmt: skip


#: Why a box family does not go with a sampler lag, and what does.
BOX_WITH_LAG = ("the box family draws plants of the design model's structure, and the sampler "
                "lag is part of the design model, not of the truth: each member would hold the "
                "lag on top of the truth's own delay; use [simulation].family = \"modal\" (or "
                "a [family] of kind \"modal\"), whose members perturb the truth")

#: What to do about a value the float build cannot hold (method.md §7).
UNIT_FIX = ("choose internal units in which the design model's coefficients are nearer 1 "
            "(docs/method.md section 7)")


def held(x: float, float_build: bool) -> float:
    """x as the build's real type holds it: inf where a float overflows, 0 where it
    underflows."""
    with np.errstate(over="ignore", under="ignore"):
        return float(np.float32(x)) if float_build else float(x)


def out_of_range(x: float, float_build: bool, negligible: bool = False) -> bool:
    """Whether the build's real type loses x: not finite, or rounded to 0 unless
    ``negligible`` (a value whose 0 is what the arithmetic would give anyway)."""
    h = held(x, float_build)
    return not math.isfinite(h) or (h == 0.0 and x != 0.0 and not negligible)


def parameters(shape: Shape, lo: ArrayLike, hi: ArrayLike, gains: Mapping[str, Any],
               error: Callable[[str, str], Exception],
               d_lambda: Sequence[float] | None = None) -> Array:  # fmt: skip
    """The flat parameter vector P (contract.md layout): the one place P is assembled.

    Parameters
    ----------
    shape
        The design's shape.
    lo, hi
        theta_min and theta_max (n_theta entries each).
    gains
        ``[gains]`` of a case file: ``observer_poles`` (numbers; a conjugate pair as two) or
        ``k_obs``; ``w`` or ``w_scale`` (``W_j = w_scale sqrt(n_theta) (hi_j - lo_j)``);
        ``delta``, ``gamma``; ``f``, ``g``, ``kappa``, ``d``, ``r`` (N entries each).
    error
        ``error(key, rule)``: the exception to raise for a gain that does not fit the shape
        (a case file names the file and table, the study names the gain set).
    d_lambda
        The coefficients of D(s), highest power first, for a design with a basis (p > 0).
    """
    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    sizes = {"k_obs": (shape.n, "n"), "gamma": (shape.ntheta, "n_theta"),
             "w": (shape.ntheta, "n_theta")}  # fmt: skip
    sizes.update({key: (shape.nsteps, "N") for key in ("f", "g", "kappa", "d", "r")})
    sizes.update({"theta_min": (shape.ntheta, "n_theta"), "theta_max": (shape.ntheta, "n_theta")})
    values: dict[str, Any] = {"theta_min": lo, "theta_max": hi, "delta": gains["delta"]}
    if "observer_poles" in gains:
        poles = gains["observer_poles"]
        if len(poles) != shape.n:
            raise error("observer_poles", f"must have n = {shape.n} poles (a pair counts 2), "
                                          f"got {len(poles)}")  # fmt: skip
        values["k_obs"] = np.real(np.poly(poles))[1:]
    else:
        values["k_obs"] = gains["k_obs"]
    if "w_scale" in gains:
        values["w"] = float(gains["w_scale"]) * math.sqrt(shape.ntheta) * (hi - lo)
    else:
        values["w"] = gains["w"]
    for key in ("gamma", "f", "g", "kappa", "d", "r"):
        values[key] = gains[key]
    if d_lambda is not None:
        values["d_lambda"] = d_lambda
    for key, (size, what) in sizes.items():
        got = len(np.atleast_1d(values[key]))
        if got != size:
            raise error(key, f"must have {what} = {size} entries, got {got}")
    P = np.zeros(shape.np)
    for key, sl in shape.param_slices.items():
        P[sl] = values[key]
    return P


#: The keys of a gains mapping (a case's [gains], :func:`gain_parameters`): each of these, and
#: exactly one of each pair.
GAIN_KEYS = ("delta", "gamma", "f", "g", "kappa", "d", "r")
GAIN_PAIRS = (("observer_poles", "k_obs"), ("w", "w_scale"))


def gain_parameters(shape: Shape, theta_min: ArrayLike, theta_max: ArrayLike,
                    gains: Mapping[str, Any], d_lambda: Sequence[float] | None = None
                    ) -> Array:  # fmt: skip
    """P (contract.md layout) from named gains, for a design without a case file.

    The keys and their meaning are those of a case file's ``[gains]`` (docs/case-format.md,
    :func:`parameters`), the values in the units the controller runs in; P is then checked
    as the case loader checks it (:func:`darcgen.certificates.validate`).

    Parameters
    ----------
    shape : Shape
        The design's shape.
    theta_min, theta_max : array_like
        The box of the unknown parameters, n_theta entries each (``shape.theta_names()``).
    gains : mapping
        ``observer_poles`` (or ``k_obs``), ``w_scale`` (or ``w``), ``delta``, ``gamma`` and the
        per-step ``f``, ``g``, ``kappa``, ``d``, ``r``.
    d_lambda : sequence of float, optional
        D(s)'s coefficients, highest power first: required with a disturbance basis (p > 0),
        refused without one.

    Raises
    ------
    ParameterError
        A key missing, unknown or given twice (both of a pair), an entry count that does not
        fit the shape, or a value the law cannot run with.
    """
    pairs = {key for pair in GAIN_PAIRS for key in pair}
    unknown = sorted(set(gains) - set(GAIN_KEYS) - pairs)
    if unknown:
        raise ParameterError(f"gains: unknown key {unknown[0]!r}; the keys are "
                             f"{', '.join(g for pair in GAIN_PAIRS for g in pair)}, "
                             f"{', '.join(GAIN_KEYS)}")  # fmt: skip
    for first, second in GAIN_PAIRS:
        if (first in gains) == (second in gains):
            raise ParameterError(f"gains: give one of {first!r} and {second!r}")
    missing = [key for key in GAIN_KEYS if key not in gains]
    if missing:
        raise ParameterError(f"gains: {missing[0]!r} is missing")
    for name, box in (("theta_min", theta_min), ("theta_max", theta_max)):
        if np.size(box) != shape.ntheta:
            raise ParameterError(f"{name} must have n_theta = {shape.ntheta} entries "
                                 f"({', '.join(shape.theta_names())}), got {np.size(box)}")
    if (d_lambda is None) != (shape.p == 0):
        raise ParameterError("d_lambda: D(s)'s coefficients are required with a disturbance "
                             "basis (p > 0) and refused without one")  # fmt: skip
    P = parameters(shape, theta_min, theta_max, gains,
                   lambda key, rule: ParameterError(f"gains[{key!r}] {rule}"), d_lambda)
    validate(shape, P)
    return P


def lagged(sys: control.StateSpace, tau: float) -> control.StateSpace:
    """``sys`` behind the lag ``1 / (1 + s tau)`` (method.md §22): the design model that knows
    the sampler's phase lag, one order and one relative degree more, its zeros unchanged.

    Parameters
    ----------
    sys : control.StateSpace
        SISO design model.
    tau : float
        The lag's time constant, > 0, in the time unit of ``sys``.

    Returns
    -------
    control.StateSpace
        States ``[x; x_lag]``, ``x_lag' = (u - x_lag) / tau`` driving ``sys``; no feedthrough.
    """
    import control

    a, b = np.asarray(sys.A, dtype=float), np.asarray(sys.B, dtype=float)
    c, d = np.asarray(sys.C, dtype=float), np.asarray(sys.D, dtype=float)
    n = a.shape[0]
    a_lag = np.block([[a, b], [np.zeros((1, n)), np.full((1, 1), -1.0 / tau)]])
    b_lag = np.vstack([np.zeros((n, 1)), np.full((1, 1), 1.0 / tau)])
    return control.ss(a_lag, b_lag, np.hstack([c, d]), np.zeros((1, 1)))


#: How to get a minimum-phase design model, by where the zero came from.
_MINIMUM_PHASE_FIX = {
    "[plant]": "give a minimum-phase [design_model], or a [reduction] that drops the zero",
    "[design_model]": "write it without the zero, or give a [reduction] that drops it",
    "[reduction]": "or choose another [reduction].order or method, or give a minimum-phase "
                   "[design_model] to reduce",
}


def complex_text(z: complex) -> str:
    """A pole or zero for a message: its real part alone when it is real to rounding."""
    z = complex(z)
    return f"{z.real:.4g}" if abs(z.imag) <= 1e-12 * abs(z) else f"{z.real:.4g}{z.imag:+.4g}j"


def _check_finite(case: Case, sys: control.StateSpace, where: str) -> None:
    mats = (np.asarray(m, float) for m in (sys.A, sys.B, sys.C, sys.D))
    if not all(np.all(np.isfinite(m)) for m in mats):
        raise case.error(where, "the scaled model is not finite (the units over- or underflow)")

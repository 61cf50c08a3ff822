r"""Case files: bring your own plant, as TOML, validated into typed data in well-scaled units.

A case file says everything a design-and-simulate run needs: the truth plant, the units it is
written in and the units the design runs in, an optional model reduction, the design's dynamic
order, the parameter box, the gains, the reference, the output disturbance and the simulation.
:func:`load` parses and validates it into a frozen :class:`Case`; :meth:`Case.build` turns that
into the numbers every command uses (:class:`Model`: plants in internal units, the design model,
its :class:`~darcgen.shape.Shape`, the flat parameter vector P of contract.md).

Why validation is strict and exhaustive. The file is the user's only interface, and a mistake in
it (a misspelt key silently ignored, a gain list one entry short, a box that excludes the model)
would otherwise surface as a wrong controller or a traceback deep in the numerics. Every rule
raises one :class:`~darcgen.exceptions.CaseError` whose one-line message names the file, the key
path and the rule, e.g. ``vcm.toml: [gains].r: must have N = 2 entries, got 3``.

Format
------
Tables and keys (``?`` marks optional keys; defaults in brackets)::

    [case]        name? [file stem] (C identifier: file stem and C prefix), description?,
                  extends? (another case file, relative to this one: every table this file
                  has replaces that file's table as a whole; the rest is inherited)
    [units]       time, output, input            units the file is written in
                  internal_time?, internal_output?, internal_input?   [the file's units]
                  ("auto" picks the time unit that puts the plant's poles near 1 rad/unit,
                  and the output unit that puts the reference height in [1, 1000))
    [plant]       the truth plant, in the file's units; exactly one of
                    poles, zeros?, gain     [re, im] pairs; im != 0 stands for re +- j|im|
                    num, den                polynomial coefficients, highest power first
                    residues, omegas, zetas modal sum  sum A_i / (s^2 + 2 zeta_i w_i s + w_i^2)
    [reduction]?  order, method? ["hankel"] ("hankel" | "balanced"): the design model is the
                  reduced truth plant (the Hankel approximation drops the feedthrough)
    [design]      k (dynamic order, 0 = conventional ARC), p? [0] (disturbance basis size)
    [basis]?      only with p > 0: the disturbance Lambda = sum_j sigma_j q_j(t) of method.md
                  section 1, entering as D(s)/A(s) Lambda; q (p entries, each "constant",
                  ["cos", cycles] or ["sin", cycles] per file time unit), t_on? [0],
                  d (D(s) = d_l s^l + ... + d_0, highest power first, l <= n - 2), sigma (the
                  truth's values, for simulation), sigma_min, sigma_max (their box)
    [box]         relative (half-width, theta -+ relative |theta|)  or  theta_min, theta_max
    [gains]       observer_poles (numbers or [re, im] pairs) or k_obs; gamma; w or w_scale
                  (W_j = w_scale sqrt(n_theta) (theta_max_j - theta_min_j)); delta; f, g,
                  kappa, d, r (N = rho + k entries each)
    [reference]   kind ("min_jerk" | "septic" | "step"), height,
                  time (duration of the move; min_jerk, septic) or
                  at?, prefilter_order, bandwidth (step through (w / (s + w))^order)
    [disturbance]? t_on, constant? [0], cos_terms? [[]], sin_terms? [[]] ([amplitude, cycles
                  per file time unit] pairs): an output (measurement) disturbance, runout-style
    [simulation]  horizon, dt (continuous RK4 step), ts? (sampling period), mode? ["sampled"
                  with ts, else "continuous"], samples? [100], seed? [0],
                  family? ["box"] ("box" | "modal"), fraction? [0.1]

Units. Everything that describes the physical world (plant, reference, disturbance, simulation
times, the basis' frequencies and t_on) is written in the file's units and converted; everything
that is a controller parameter (``[box]`` bounds, ``[gains]``, ``[basis]`` d and sigma) is
written in the internal units, because those are the numbers the firmware runs with (method.md
section 7). Time units: s, ms, us, ns; output and input units of one family each: m, mm, um,
nm / rad, mrad, urad, deg / V, mV / A, mA / N, mN.

Disturbance basis. The controller is told q(t) and D(s) and estimates sigma (the last p entries
of theta; ``[box]`` bounds only the plant's -a and b, ``[basis]`` bounds sigma, and theta_hat
starts at the centre of that box). In simulation the plant adds ``D(s)/A(s) Lambda`` to its
output, with A(s) of the design model: exactly the plant of method.md section 1 when there is no
reduction; with a reduction, and across a Monte Carlo family, the disturbance path stays the
nominal one while the u-path varies.

Examples
--------
>>> case = load(CASES_DIR / "vcm.toml")             # doctest: +SKIP
>>> model = case.build()                             # doctest: +SKIP
>>> model.shape.tag                                  # doctest: +SKIP
'n4r1k1'
"""

from __future__ import annotations

import difflib
import math
import tomllib
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import control
import numpy as np
from numpy.polynomial import Polynomial
from numpy.typing import ArrayLike, NDArray

from .basis import Basis, LambdaResponse
from .certificates import certify, validate
from .emit.core import check_name
from .exceptions import CaseError, DarcgenError
from .plant import (
    canonical_coefficients,
    from_zpk,
    modal_sum,
    observer_form,
    scale_input,
    scale_output,
    scale_time,
    theta_true,
)
from .reduction import reduce
from .shape import Shape
from .study.plants import perturb_full, theta_box
from .study.scenario import RestToRest, Runout

__all__ = [
    "CASES_DIR",
    "UNITS",
    "Case",
    "Model",
    "Reference",
    "load",
    "parse",
]

Array = NDArray[np.float64]

#: Case files shipped with darcgen (``vcm.toml``: the seed paper's study).
CASES_DIR: Path = Path(__file__).resolve().parent / "cases"

#: unit name -> (quantity, size in the SI unit of that quantity).
UNITS: dict[str, tuple[str, float]] = {
    "s": ("time", 1.0), "ms": ("time", 1e-3), "us": ("time", 1e-6), "ns": ("time", 1e-9),
    "m": ("length", 1.0), "mm": ("length", 1e-3), "um": ("length", 1e-6),
    "nm": ("length", 1e-9),
    "rad": ("angle", 1.0), "mrad": ("angle", 1e-3), "urad": ("angle", 1e-6),
    "deg": ("angle", math.pi / 180.0),
    "V": ("voltage", 1.0), "mV": ("voltage", 1e-3),
    "A": ("current", 1.0), "mA": ("current", 1e-3),
    "N": ("force", 1.0), "mN": ("force", 1e-3),
}  # fmt: skip
_AUTO = "auto"

#: Highest derivative order of y_r that each reference kind keeps bounded.
_REFERENCE_ORDER = {"min_jerk": 3, "septic": 4}
_SCHEMA: dict[str, set[str]] = {
    "case": {"name", "description", "extends"},
    "units": {"time", "output", "input", "internal_time", "internal_output", "internal_input"},
    "plant": {"poles", "zeros", "gain", "num", "den", "residues", "omegas", "zetas"},
    "reduction": {"order", "method"},
    "design": {"k", "p"},
    "basis": {"q", "t_on", "d", "sigma", "sigma_min", "sigma_max"},
    "box": {"relative", "theta_min", "theta_max"},
    "gains": {"observer_poles", "k_obs", "gamma", "w", "w_scale", "delta", "f", "g", "kappa",
              "d", "r"},  # fmt: skip
    "reference": {"kind", "height", "time", "at", "prefilter_order", "bandwidth"},
    "disturbance": {"t_on", "constant", "cos_terms", "sin_terms"},
    "simulation": {"horizon", "dt", "ts", "mode", "samples", "seed", "family", "fraction"},
}
_REQUIRED = ("units", "plant", "design", "box", "gains", "reference", "simulation")
_PLANT_FORMS = (("poles", "gain"), ("num", "den"), ("residues", "omegas", "zetas"))
_MISSING = object()


# -- reading TOML tables with precise messages ---------------------------------------------------


class _Table:
    """One table of a case file: typed getters that raise CaseError naming file, key and rule."""

    def __init__(self, file: str, name: str, data: Any) -> None:
        self.file, self.name = file, name
        if not isinstance(data, dict):
            raise CaseError(f"{file}: [{name}]: must be a table, got {_kind(data)}")
        self.data: dict[str, Any] = data
        _no_unknown(file, f"[{name}].", data, _SCHEMA[name])

    def error(self, key: str | None, rule: str) -> CaseError:
        where = f"[{self.name}]" + (f".{key}" if key else "")
        return CaseError(f"{self.file}: {where}: {rule}")

    def has(self, key: str) -> bool:
        return key in self.data

    def get(self, key: str, default: Any = _MISSING) -> Any:
        if key not in self.data:
            if default is _MISSING:
                raise self.error(key, "is required")
            return default
        return self.data[key]

    def number(self, key: str, default: Any = _MISSING, *, low: float | None = None,
               strict: bool = True, high: float | None = None) -> float:  # fmt: skip
        """A finite number, optionally > low (>= low when not strict) and < high."""
        value = self.get(key, default)
        return self._check_number(key, value, low, strict, high)

    def _check_number(self, key: str, value: Any, low: float | None, strict: bool,
                      high: float | None) -> float:  # fmt: skip
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.error(key, f"must be a number, got {_kind(value)}")
        x = float(value)
        if not math.isfinite(x):
            raise self.error(key, f"must be finite, got {value}")
        if low is not None and (x <= low if strict else x < low):
            raise self.error(key, f"must be {'>' if strict else '>='} {low:g}, got {x:g}")
        if high is not None and x >= high:
            raise self.error(key, f"must be < {high:g}, got {x:g}")
        return x

    def integer(self, key: str, default: Any = _MISSING, *, low: int = 0) -> int:
        value = self.get(key, default)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(key, f"must be an integer, got {_kind(value)}")
        if value < low:
            raise self.error(key, f"must be >= {low}, got {value}")
        return value

    def string(self, key: str, choices: Mapping[str, Any] | tuple[str, ...],
               default: Any = _MISSING) -> str:  # fmt: skip
        value = self.get(key, default)
        if not isinstance(value, str):
            raise self.error(key, f"must be a string, got {_kind(value)}")
        if value not in choices:
            raise self.error(key, f"unknown value {value!r}{_suggest(value, choices)}; "
                                  f"choose from {', '.join(choices)}")  # fmt: skip
        return value

    def numbers(self, key: str, length: int | None = None, what: str = "", *,
                low: float | None = None, strict: bool = True,
                default: Any = _MISSING) -> tuple[float, ...]:  # fmt: skip
        """A list of finite numbers; ``length`` (named ``what``) when the shape fixes it."""
        value = self.get(key, default)
        if not isinstance(value, list):
            raise self.error(key, f"must be a list of numbers, got {_kind(value)}")
        if length is not None and len(value) != length:
            raise self.error(key, f"must have {what} = {length} entries, got {len(value)}")
        return tuple(self._check_number(f"{key}[{i}]", v, low, strict, None)
                     for i, v in enumerate(value))  # fmt: skip

    def pairs(self, key: str, default: Any = _MISSING) -> tuple[tuple[float, float], ...]:
        """A list of ``[a, b]`` number pairs."""
        value = self.get(key, default)
        if not isinstance(value, list):
            raise self.error(key, f"must be a list of [a, b] pairs, got {_kind(value)}")
        out = []
        for i, item in enumerate(value):
            if not isinstance(item, list) or len(item) != 2:
                raise self.error(f"{key}[{i}]", f"must be an [a, b] pair, got {_kind(item)}")
            out.append(tuple(self._check_number(f"{key}[{i}]", v, None, True, None)
                             for v in item))  # fmt: skip
        return tuple(out)  # type: ignore[return-value]

    def roots(self, key: str, default: Any = _MISSING) -> tuple[complex, ...]:
        """Roots written as numbers (real) or [re, im] pairs (im != 0: a conjugate pair)."""
        value = self.get(key, default)
        if not isinstance(value, list):
            raise self.error(key, f"must be a list of roots, got {_kind(value)}")
        out: list[complex] = []
        for i, item in enumerate(value):
            if isinstance(item, list):
                if len(item) != 2:
                    raise self.error(f"{key}[{i}]", f"must be a number or an [re, im] pair, "
                                                    f"got a list of {len(item)}")  # fmt: skip
                re, im = (self._check_number(f"{key}[{i}]", v, None, True, None) for v in item)
                out += [complex(re, abs(im)), complex(re, -abs(im))] if im else [complex(re)]
            else:
                out.append(complex(self._check_number(f"{key}[{i}]", item, None, True, None)))
        return tuple(out)


def _kind(value: Any) -> str:
    """How a TOML value reads in a message."""
    if isinstance(value, bool):
        return f"boolean {str(value).lower()}"
    if isinstance(value, str):
        return f"string {value!r}"
    if isinstance(value, dict):
        return "a table"
    if isinstance(value, list):
        return f"a list of {len(value)}"
    if isinstance(value, int | float):
        return f"number {value}"
    return type(value).__name__


def _suggest(word: str, choices: Any) -> str:
    close = difflib.get_close_matches(word, list(choices), n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _no_unknown(file: str, where: str, data: Mapping[str, Any], known: set[str]) -> None:
    for key in data:
        if key not in known:
            shown = key if key.isprintable() and key.strip() == key and key else repr(key)
            raise CaseError(f"{file}: {where}{shown}: unknown key{_suggest(key, sorted(known))}")


# -- typed case data -----------------------------------------------------------------------------


@dataclass(frozen=True)
class Units:
    """The units the file is written in and the internal units the design runs in.

    An internal unit of "auto" is resolved by :meth:`Case.build` (:meth:`resolved`).
    """

    time: str
    output: str
    input: str
    internal_time: str
    internal_output: str
    internal_input: str

    @property
    def time_factor(self) -> float:
        """Internal time units per file time unit (1000 for s -> ms)."""
        return UNITS[self.time][1] / UNITS[self.internal_time][1]

    @property
    def output_factor(self) -> float:
        """Internal output units per file output unit (1000 for um -> nm)."""
        return UNITS[self.output][1] / UNITS[self.internal_output][1]

    @property
    def input_factor(self) -> float:
        """Internal input units per file input unit."""
        return UNITS[self.input][1] / UNITS[self.internal_input][1]

    def internal(self) -> dict[str, str]:
        return {"time": self.internal_time, "output": self.internal_output,
                "input": self.internal_input}  # fmt: skip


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
    """The truth plant as written: ``form`` is "zpk", "tf" or "modal"; ``values`` its lists."""

    form: str
    values: tuple[tuple[str, tuple[Any, ...] | float], ...]

    def model(self) -> control.StateSpace:
        """A well-conditioned realization in the file's units (see :func:`~darcgen.plant.from_zpk`).

        A polynomial form is converted to roots first, so it gets the same modal realization.
        """
        v = dict(self.values)
        if self.form == "modal":
            return modal_sum(v["residues"], v["omegas"], v["zetas"])
        if self.form == "zpk":
            return from_zpk(v["zeros"], v["poles"], v["gain"])
        num, den = (np.trim_zeros(np.asarray(v[k], float), "f") for k in ("num", "den"))
        if num.size == 0 or den.size == 0:
            raise CaseError("num and den must have a nonzero coefficient")
        return from_zpk(np.roots(num), np.roots(den), num[0] / den[0])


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
        q, w = self.order, self.bandwidth
        # y_r = height (1 - e^{-w s} sum_{j<q} (w s)^j / j!), s = t - at; its derivative is
        # height times the prefilter's impulse response w^q s^{q-1} e^{-w s} / (q-1)!.
        rest = Polynomial([w**j / math.factorial(j) for j in range(q)])
        impulse = Polynomial([0.0] * (q - 1) + [w**q / math.factorial(q - 1)])

        def yr(t: ArrayLike) -> Array:
            s = np.asarray(t, dtype=float) - self.at
            after = s >= 0.0
            decay = np.exp(-w * np.where(after, s, 0.0))
            out = np.zeros((nyr, s.size))
            out[0] = np.where(after, self.height * (1.0 - decay * rest(s)), 0.0)
            poly = impulse
            for j in range(1, nyr):
                out[j] = np.where(after, self.height * decay * poly(s), 0.0)
                poly = poly.deriv() - w * poly  # d/ds (P e^{-ws}) = (P' - w P) e^{-ws}
            return out

        return yr


@dataclass(frozen=True)
class Simulation:
    """Simulation settings in internal units (``ts`` is 0 without a sampled period)."""

    horizon: float
    dt: float
    ts: float
    mode: str
    samples: int
    seed: int
    family: str
    fraction: float

    @property
    def step(self) -> float:
        """The simulator's step: the sampling period in sampled mode, else the RK4 step."""
        return self.ts if self.mode == "sampled" else self.dt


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
    reduction: tuple[int, str] | None
    k: int
    basis: BasisSpec | None
    box: tuple[float, ...]  # (relative,) or theta_min + theta_max
    gains: tuple[tuple[str, tuple[float, ...] | float], ...]
    reference: Reference
    disturbance: Runout | None
    simulation: Simulation

    def error(self, where: str, rule: str) -> CaseError:
        return CaseError(f"{self.file}: {where}: {rule}")

    def build(self) -> Model:
        """Realize, scale and (optionally) reduce the plant; shape, box and P; validated.

        Raises
        ------
        CaseError
            Any rule that needs the models: improper, unreduceable or biproper design models,
            a non-minimum-phase design model, impossible orders, a box without the nominal
            model or with 0 in the b_m interval, gain lists of the wrong length.
        """
        with np.errstate(all="ignore"), self._rule("[plant]"):
            truth_file = self.plant.model()
        units = self._resolve_units(truth_file)
        f = units.time_factor
        with np.errstate(all="ignore"), self._rule("[units]"):
            truth = scale_input(scale_output(scale_time(truth_file, 1.0 / f),
                                             units.output_factor), units.input_factor)  # fmt: skip
        _check_finite(self, truth, "[units]")
        design_sys, where = self._design_model(truth)
        with np.errstate(all="ignore"), self._rule(where):
            a, b = canonical_coefficients(design_sys)
        if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b)) and b[0] != 0.0):
            raise self.error(where, "the design model's coefficients are not finite; choose "
                                    "internal units in which the plant is well scaled")  # fmt: skip
        n, m = a.size, b.size - 1
        zeros = np.roots(b) if m else np.zeros(0)
        if np.any(zeros.real >= 0):
            worst = zeros[np.argmax(zeros.real)]
            raise self.error(where, f"the design model is not minimum phase (zero at "
                             f"{_complex(worst)} rad/{units.internal_time}); the truth plant may "
                             "be, the design model must not (reduce it)")
        p, l = (0, 0) if self.basis is None else (len(self.basis.q), len(self.basis.d) - 1)  # noqa: E741
        if p and not l <= n - 2:
            raise self.error("[basis].d", f"D(s) has degree {l}; the design model (n = {n}) "
                                          f"allows degree <= n - 2 = {n - 2}")  # fmt: skip
        with self._rule("[design].k"):
            shape = Shape(n, n - m, self.k, p, l)
        ref = self.reference
        if ref.bounded_order < shape.nsteps:
            key = "prefilter_order" if ref.kind == "step" else "kind"
            raise self.error(f"[reference].{key}", f"{ref.kind} keeps only y_r .. "
                             f"y_r^({ref.bounded_order}) bounded; the law needs y_r^(N) with "
                             f"N = {shape.nsteps} (use septic, or a step with prefilter_order "
                             f">= {shape.nsteps})")  # fmt: skip
        theta = theta_true(a, b)
        lo, hi = self._box(shape, theta)
        if self.basis is not None:  # sigma: its own box, theta_hat starting at the centre
            s_lo, s_hi = np.array(self.basis.sigma_min), np.array(self.basis.sigma_max)
            lo, hi = np.concatenate([lo, s_lo]), np.concatenate([hi, s_hi])
            theta = np.concatenate([theta, 0.5 * (s_lo + s_hi)])
        P = self._parameters(shape, lo, hi)
        with self._rule("[gains]"):
            validate(shape, P)
        return Model(self, units, truth, design_sys, shape, theta, P)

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

    def _resolve_units(self, truth_file: control.StateSpace) -> Units:
        """Replace "auto" internal units by the SI-decade units that scale the case well."""
        u = self.units
        time, output = u.internal_time, u.internal_output
        if time == _AUTO:
            poles = np.abs(np.linalg.eigvals(np.asarray(truth_file.A, float)))
            poles = poles[(poles > 0) & np.isfinite(poles)]
            rate = float(np.exp(np.mean(np.log(poles)))) if poles.size else 1.0
            rate /= UNITS[u.time][1]  # rad/s
            time = min(_family("time"), key=lambda t: abs(math.log10(rate * UNITS[t][1])))
        if output == _AUTO:
            size = abs(self.reference.height) * UNITS[u.output][1]
            fam = _family(UNITS[u.output][0])
            output = min(fam, key=lambda t: abs(math.log10(size / UNITS[t][1]) - 1.5))
        return Units(u.time, u.output, u.input, time, output, u.internal_input)

    def _design_model(self, truth: control.StateSpace) -> tuple[control.StateSpace, str]:
        if self.reduction is None:
            d = float(np.asarray(truth.D)[0, 0])
            if d != 0.0:
                raise self.error("[plant]", f"the plant is biproper (feedthrough D = {d:.4g}) "
                                            "and there is no [reduction]: the design model "
                                            "needs relative degree >= 1")  # fmt: skip
            return truth, "[plant]"
        order, method = self.reduction
        poles = np.linalg.eigvals(np.asarray(truth.A, float))
        if np.any(poles.real >= 0):
            worst = poles[np.argmax(poles.real)]
            raise self.error("[reduction]", f"model reduction needs a stable plant; the plant "
                                            f"has a pole at {_complex(worst)}")  # fmt: skip
        if not 1 <= order < truth.nstates:
            raise self.error("[reduction].order", f"must be in 1..{truth.nstates - 1} (the "
                                                  f"plant has order {truth.nstates}), got "
                                                  f"{order}")  # fmt: skip
        options = {"feedthrough": "none"} if method == "hankel" else {}
        with np.errstate(all="ignore"), self._rule("[reduction]"):
            red = reduce(truth, order, method, **options)
        d = float(np.asarray(red.D)[0, 0])
        if d != 0.0:
            raise self.error("[reduction].method", f"{method!r} keeps the feedthrough D = "
                                                   f"{d:.4g}; the design model needs relative "
                                                   "degree >= 1 (use 'hankel')")  # fmt: skip
        _check_finite(self, red, "[reduction]")
        return red, "[reduction]"

    def _box(self, shape: Shape, theta: Array) -> tuple[Array, Array]:
        """The box of the plant's part of theta (-a, b); sigma's box is in [basis]."""
        names, size = shape.theta_names(), theta.size
        what = "n_theta" if shape.p == 0 else "n + m + 1 (the plant's -a and b)"
        if len(self.box) == 1:
            lo, hi = theta_box(theta, self.box[0])
            empty = [j for j in range(size) if not lo[j] < hi[j]]
            if empty:
                raise self.error("[box].relative", f"theta[{empty[0]}] ({names[empty[0]]}) of "
                                 "the design model is 0, so a relative box is empty there; "
                                 "give theta_min/theta_max")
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

    def _parameters(self, shape: Shape, lo: Array, hi: Array) -> Array:
        """The flat P (contract.md) from [gains], checking every length against the shape."""
        g = dict(self.gains)
        sizes = {"k_obs": (shape.n, "n"), "gamma": (shape.ntheta, "n_theta"),
                 "w": (shape.ntheta, "n_theta")}  # fmt: skip
        sizes.update({key: (shape.nsteps, "N") for key in ("f", "g", "kappa", "d", "r")})
        values: dict[str, Any] = {"theta_min": lo, "theta_max": hi, "delta": g["delta"]}
        if "observer_poles" in g:
            poles = g["observer_poles"]
            if len(poles) != shape.n:  # type: ignore[arg-type]
                raise self.error("[gains].observer_poles", f"must have n = {shape.n} poles "
                                                           f"(a pair counts 2), got "
                                                           f"{len(poles)}")  # type: ignore[arg-type]  # fmt: skip
            values["k_obs"] = np.real(np.poly(poles))[1:]
        else:
            values["k_obs"] = g["k_obs"]
        if "w_scale" in g:
            values["w"] = float(g["w_scale"]) * math.sqrt(shape.ntheta) * (hi - lo)  # type: ignore[arg-type]
        else:
            values["w"] = g["w"]
        for key in ("gamma", "f", "g", "kappa", "d", "r"):
            values[key] = g[key]
        if self.basis is not None:
            values["d_lambda"] = self.basis.d
        for key, (size, what) in sizes.items():
            got = len(np.atleast_1d(values[key]))
            if got != size:
                raise self.error(f"[gains].{key}", f"must have {what} = {size} entries, got {got}")
        P = np.zeros(shape.np)
        for key, sl in shape.param_slices.items():
            P[sl] = values[key]
        return P


@dataclass(frozen=True)
class Model:
    """The numbers of a case in internal units, ready for design, simulation and certificates.

    Attributes
    ----------
    case : Case
    units : Units
        With "auto" resolved.
    truth, design : control.StateSpace
        Truth plant and design model (internal units); the same object without a reduction.
    shape : Shape
    theta : ndarray
        theta_hat's start (method.md order): the design model's -a and b, then the centre of
        sigma's box.
    P : ndarray
        The flat parameter vector (contract.md order).
    """

    case: Case
    units: Units
    truth: control.StateSpace
    design: control.StateSpace
    shape: Shape
    theta: Array
    P: Array

    def report(self) -> Any:
        """The certificates of method.md section 4 (:func:`~darcgen.certificates.certify`)."""
        return certify(self.shape, self.P)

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
        """What the plant adds to its measured output: the runout and, with a basis, the
        response ``D(s)/A(s) Lambda`` with the design model's A (see darcgen.basis)."""
        runout, basis = self.disturbance(), self.basis()
        if basis is None:
            return runout
        n, spec = self.shape.n, self.case.basis
        assert spec is not None
        response = LambdaResponse(tuple(-self.theta[:n]), spec.d, spec.sigma, basis)
        if runout is None:
            return response
        return lambda t: runout(t) + response(t)
    def simulation(self) -> Simulation:
        """Simulation times in internal units."""
        s, f = self.case.simulation, self.units.time_factor
        return Simulation(s.horizon * f, s.dt * f, s.ts * f, s.mode, s.samples, s.seed,
                          s.family, s.fraction)  # fmt: skip

    def plant_sample(self, index: int) -> control.StateSpace:
        """Member ``index`` of the Monte Carlo family (the same for every worker count).

        "box": the design model's structure with theta uniform in the box (observer form);
        "modal": the truth plant with each mode's frequency and damping scaled by factors in
        [1 - fraction, 1 + fraction] (:func:`~darcgen.study.plants.perturb_full`).
        """
        sim = self.case.simulation
        rng = np.random.default_rng([sim.seed, index])
        if sim.family == "modal":
            with self.case._rule("[simulation].family"):
                return perturb_full(self.truth, sim.fraction, rng)
        sl = self.shape.param_slices
        draw = rng.uniform(self.P[sl["theta_min"]], self.P[sl["theta_max"]])
        n, m = self.shape.n, self.shape.m
        a_m, b_m, c_m = observer_form(-draw[:n], draw[n : n + m + 1])
        return control.ss(a_m, b_m, c_m, np.zeros((1, 1)))


def _family(quantity: str) -> list[str]:
    return [u for u, (q, _) in UNITS.items() if q == quantity]


def _complex(z: complex) -> str:
    z = complex(z)
    return f"{z.real:.4g}" if z.imag == 0 else f"{z.real:.4g}{z.imag:+.4g}j"


def _check_finite(case: Case, sys: control.StateSpace, where: str) -> None:
    mats = (np.asarray(m, float) for m in (sys.A, sys.B, sys.C, sys.D))
    if not all(np.all(np.isfinite(m)) for m in mats):
        raise case.error(where, "the scaled model is not finite (the units over- or underflow)")


# -- parsing -------------------------------------------------------------------------------------


def load(path: str | Path) -> Case:
    """Read and validate a case file.

    Raises
    ------
    CaseError
        The file cannot be read, is not TOML (the message has the line), or breaks a rule.
    """
    path = Path(path)
    return parse(_read(path, path.name), path.name, stem=path.stem, directory=path.parent)


def _read(path: Path, where: str) -> str:
    """The UTF-8 text of ``path``; a CaseError starting with ``where`` if it cannot be had."""
    try:
        return path.read_bytes().decode("utf-8")
    except OSError as exc:
        raise CaseError(f"{where}: cannot read {path}: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise CaseError(f"{where}: not UTF-8 text: {exc.reason} at byte {exc.start}") from None


def parse(text: str, file: str = "<case>", *, stem: str = "case",
          directory: Path | None = None) -> Case:  # fmt: skip
    """Parse and validate the text of a case file (``file`` names it in messages; ``directory``
    is where ``[case].extends`` is looked up).

    The checks that need no model are done here; :meth:`Case.build` does the rest.
    """
    data = _extended(_toml(text, file), file, directory)
    _no_unknown(file, "", data, set(_SCHEMA))
    for name in _REQUIRED:
        if name not in data:
            raise CaseError(f"{file}: [{name}]: table is required")
    t = {name: _Table(file, name, value) for name, value in data.items()}
    head = t.get("case") or _Table(file, "case", {})
    name = head.get("name", stem)
    if not isinstance(name, str):
        raise head.error("name", f"must be a string, got {_kind(name)}")
    try:
        check_name(name)
    except DarcgenError as exc:
        raise head.error("name", str(exc)) from None
    description = head.get("description", "")
    if not isinstance(description, str):
        raise head.error("description", f"must be a string, got {_kind(description)}")
    units = _units(t["units"])
    reference = _reference(t["reference"])
    design = t["design"]
    k, p = design.integer("k"), design.integer("p", 0)
    if p and "basis" not in t:
        raise design.error("p", f"p = {p} basis functions need a [basis] table (q, d, sigma, "
                                "sigma_min, sigma_max)")  # fmt: skip
    if not p and "basis" in t:
        raise t["basis"].error(None, "only belongs to a design with [design].p > 0")
    reduction = None
    if "reduction" in t:
        red = t["reduction"]
        reduction = (red.integer("order", low=1), red.string("method", ("hankel", "balanced"),
                                                              "hankel"))  # fmt: skip
    return Case(
        file=file,
        name=name,
        description=description,
        units=units,
        plant=_plant(t["plant"]),
        reduction=reduction,
        k=k,
        basis=_basis(t["basis"], p) if p else None,
        box=_box(t["box"]),
        gains=_gains(t["gains"]),
        reference=reference,
        disturbance=_disturbance(t["disturbance"]) if "disturbance" in t else None,
        simulation=_simulation(t["simulation"]),
    )


def _toml(text: str, file: str) -> dict[str, Any]:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise CaseError(f"{file}: TOML syntax error: {exc}") from None


def _extended(data: dict[str, Any], file: str, directory: Path | None) -> dict[str, Any]:
    """``data`` on top of the case file its ``[case].extends`` names (tables replaced whole).

    One level only: a base that extends another is refused, so a file's meaning is always
    visible in two files at most.
    """
    head = data.get("case")
    if not isinstance(head, dict) or "extends" not in head:
        return data
    base = head["extends"]
    where = f"{file}: [case].extends"
    if not isinstance(base, str) or not base:
        raise CaseError(f"{where}: must be a file name, got {_kind(base)}")
    if directory is None:
        raise CaseError(f"{where}: needs the case to be read from a file (darcgen.case.load)")
    parent = _toml(_read(directory / base, where), base)
    if isinstance(parent.get("case"), dict) and "extends" in parent["case"]:
        raise CaseError(f"{where}: {base} extends another file itself; extend its base instead")
    merged = {**parent, **data}
    merged["case"] = {k: v for k, v in head.items() if k != "extends"}
    return merged


def _units(t: _Table) -> Units:
    time, output, inp = (t.string(key, UNITS) for key in ("time", "output", "input"))
    if UNITS[time][0] != "time":
        raise t.error("time", f"{time!r} is not a time unit; use one of "
                              f"{', '.join(_family('time'))}")  # fmt: skip
    if UNITS[output][0] == "time" or UNITS[inp][0] == "time":
        bad = "output" if UNITS[output][0] == "time" else "input"
        raise t.error(bad, "must not be a time unit")
    internal = []
    for key, file_unit in (("time", time), ("output", output), ("input", inp)):
        value = t.string(f"internal_{key}", {**UNITS, _AUTO: None}, file_unit)
        if value == _AUTO and key == "input":
            raise t.error("internal_input", "'auto' is only offered for time and output")
        if value != _AUTO and UNITS[value][0] != UNITS[file_unit][0]:
            raise t.error(f"internal_{key}", f"{value!r} measures {UNITS[value][0]}, but "
                          f"{key} {file_unit!r} measures {UNITS[file_unit][0]}")
        internal.append(value)
    return Units(time, output, inp, *internal)


def _plant(t: _Table) -> Plant:
    forms = [form for form in _PLANT_FORMS if any(t.has(k) for k in form)]
    if len(forms) != 1:
        given = " and ".join("/".join(f) for f in forms) or "nothing"
        raise t.error(None, f"give exactly one of poles/zeros/gain, num/den or "
                            f"residues/omegas/zetas; got {given}")  # fmt: skip
    form = forms[0]
    extra = sorted(set(t.data) - set(form) - ({"zeros"} if form[0] == "poles" else set()))
    if extra:
        raise t.error(extra[0], f"does not belong to the {'/'.join(form)} form")
    if form[0] == "poles":
        poles, zeros = t.roots("poles"), t.roots("zeros", [])
        if not poles:
            raise t.error("poles", "a plant needs at least one pole")
        if len(zeros) > len(poles):
            raise t.error("zeros", f"improper plant: {len(zeros)} zeros but only {len(poles)} "
                                   "poles")  # fmt: skip
        gain = t.number("gain")
        if gain == 0.0:
            raise t.error("gain", "must be nonzero")
        return Plant("zpk", (("poles", poles), ("zeros", zeros), ("gain", gain)))
    if form[0] == "num":
        num, den = t.numbers("num"), t.numbers("den")
        deg = [len(np.trim_zeros(np.array(v, float), "f")) - 1 for v in (num, den)]
        if deg[1] < 1:
            raise t.error("den", "must be a polynomial of degree >= 1 (highest power first)")
        if deg[0] < 0:
            raise t.error("num", "must have a nonzero coefficient")
        if deg[0] > deg[1]:
            raise t.error("num", f"improper plant: numerator degree {deg[0]} > denominator "
                                 f"degree {deg[1]}")  # fmt: skip
        return Plant("tf", (("num", num), ("den", den)))
    residues = t.numbers("residues")
    omegas = t.numbers("omegas", len(residues), "len(residues)", low=0.0, strict=False)
    zetas = t.numbers("zetas", len(residues), "len(residues)")
    if not any(residues):
        raise t.error("residues", "every residue is zero; there is no plant")
    return Plant("modal", (("residues", residues), ("omegas", omegas), ("zetas", zetas)))


def _basis(t: _Table, p: int) -> BasisSpec:
    q = t.get("q")
    if not isinstance(q, list) or len(q) != p:
        got = f"{len(q)} entries" if isinstance(q, list) else _kind(q)
        raise t.error("q", f"must be a list of p = {p} basis functions, got {got}")
    terms = []
    for j, item in enumerate(q):
        if item == "constant":
            terms.append(("constant", 0.0))
        elif (isinstance(item, list) and len(item) == 2 and item[0] in ("cos", "sin")):
            cycles = t._check_number(f"q[{j}]", item[1], 0.0, True, None)
            terms.append((item[0], cycles))
        else:
            raise t.error(f"q[{j}]", 'must be "constant", ["cos", cycles] or ["sin", cycles], '
                                     f"got {_kind(item)}")  # fmt: skip
    d = t.numbers("d")
    if not d or d[0] == 0.0:
        raise t.error("d", "must list D(s)'s coefficients, highest power first, the first "
                           "nonzero")  # fmt: skip
    sigma = t.numbers("sigma", p, "p")
    lo, hi = t.numbers("sigma_min", p, "p"), t.numbers("sigma_max", p, "p")
    for j in range(p):
        if not lo[j] < hi[j]:
            raise t.error(f"sigma_max[{j}]", f"must be > sigma_min[{j}] = {lo[j]:g}, got "
                                             f"{hi[j]:g}")  # fmt: skip
        if not lo[j] <= sigma[j] <= hi[j]:
            raise t.error(f"sigma[{j}]", f"the box must contain the truth: {sigma[j]:g} is "
                                         f"outside [{lo[j]:g}, {hi[j]:g}]")  # fmt: skip
    return BasisSpec(tuple(terms), t.number("t_on", 0.0, low=0.0, strict=False), d, sigma,
                     lo, hi)  # fmt: skip


def _box(t: _Table) -> tuple[float, ...]:
    if t.has("relative"):
        if t.has("theta_min") or t.has("theta_max"):
            raise t.error("relative", "give either relative or theta_min/theta_max, not both")
        return (t.number("relative", low=0.0, high=1.0),)
    lo, hi = t.numbers("theta_min"), t.numbers("theta_max")
    if len(lo) != len(hi):
        raise t.error("theta_max", f"must have as many entries as theta_min ({len(lo)}), "
                                   f"got {len(hi)}")  # fmt: skip
    for j, (a, b) in enumerate(zip(lo, hi, strict=True)):
        if not a < b:
            raise t.error(f"theta_max[{j}]", f"must be > theta_min[{j}] = {a:g}, got {b:g}")
    return lo + hi


def _gains(t: _Table) -> tuple[tuple[str, tuple[float, ...] | float], ...]:
    out: dict[str, tuple[float, ...] | float] = {}
    for one, other in (("observer_poles", "k_obs"), ("w", "w_scale")):
        if t.has(one) == t.has(other):
            raise t.error(one, f"give exactly one of {one} and {other}")
    if t.has("observer_poles"):
        out["observer_poles"] = t.roots("observer_poles")
    else:
        out["k_obs"] = t.numbers("k_obs")
    if t.has("w"):
        out["w"] = t.numbers("w", low=0.0, strict=False)
    else:
        out["w_scale"] = t.number("w_scale", low=0.0, strict=False)
    out["delta"] = t.number("delta", low=0.0, strict=False)
    out["gamma"] = t.numbers("gamma", low=0.0, strict=False)
    for key in ("f", "r"):
        out[key] = t.numbers(key, low=0.0)
    for key in ("g", "kappa", "d"):
        out[key] = t.numbers(key, low=0.0, strict=False)
    return tuple(out.items())


def _reference(t: _Table) -> Reference:
    kind = t.string("kind", ("min_jerk", "septic", "step"))
    height = t.number("height")
    if height == 0.0:
        raise t.error("height", "must be nonzero")
    if kind != "step":
        for key in ("at", "prefilter_order", "bandwidth"):
            if t.has(key):
                raise t.error(key, "only belongs to kind = 'step'")
        return Reference(kind, height, time=t.number("time", low=0.0))
    if t.has("time"):
        raise t.error("time", "does not belong to kind = 'step' (use at)")
    return Reference(kind, height, at=t.number("at", 0.0, low=0.0, strict=False),
                     order=t.integer("prefilter_order", low=1),
                     bandwidth=t.number("bandwidth", low=0.0))  # fmt: skip


def _disturbance(t: _Table) -> Runout:
    """The disturbance in the file's units (frequencies in cycles per file time unit)."""
    return Runout(
        t_on=t.number("t_on", low=0.0, strict=False),
        constant=t.number("constant", 0.0),
        cos_terms=t.pairs("cos_terms", []),
        sin_terms=t.pairs("sin_terms", []),
    )


def _simulation(t: _Table) -> Simulation:
    horizon = t.number("horizon", low=0.0)
    dt = t.number("dt", low=0.0, high=horizon)
    ts = t.number("ts", 0.0, low=0.0, high=horizon) if t.has("ts") else 0.0
    mode = t.string("mode", ("sampled", "continuous"), "sampled" if ts else "continuous")
    if mode == "sampled" and not ts:
        raise t.error("ts", "is required with mode = 'sampled'")
    for key, step in (("dt", dt), ("ts", ts)):
        if step and horizon / step > 1e7:
            raise t.error(key, f"gives {horizon / step:.3g} steps over the horizon; at most 1e7")
    return Simulation(
        horizon=horizon, dt=dt, ts=ts, mode=mode,
        samples=_at_most(t, "samples", t.integer("samples", 100, low=1), 100_000),
        seed=t.integer("seed", 0),
        family=t.string("family", ("box", "modal"), "box"),
        fraction=t.number("fraction", 0.1, low=0.0, strict=False, high=1.0),
    )  # fmt: skip


def _at_most(t: _Table, key: str, value: int, limit: int) -> int:
    if value > limit:
        raise t.error(key, f"must be <= {limit}, got {value}")
    return value

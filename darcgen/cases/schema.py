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
                  define? (subtable [units.define]: name = "<number> <known unit>")
    [plant]       the truth plant, in the file's units; exactly one of
                    poles, zeros?, gain     [re, im] pairs; im != 0 stands for re +- j|im|
                    num, den                polynomial coefficients, highest power first
                    residues, omegas, zetas modal sum  sum A_i / (s^2 + 2 zeta_i w_i s + w_i^2)
                  delay? [0] (input delay, file time units)
    [design_model]? what the controller is designed on: a plant like [plant] (no delay), or
                  modes (indices of a modal [plant]'s modes)
    [reduction]?  order, method? ["hankel"] ("hankel" | "balanced"): the design model is the
                  reduced truth plant, or reduced [design_model] (the Hankel approximation
                  drops the feedthrough; poles on or right of the imaginary axis are kept
                  exactly); fastest_zero? (rad per file time unit: the reduced model's zeros
                  faster than it are removed, its low-frequency response kept)
    [design]      k (dynamic order, 0 = conventional ARC), p? [0] (disturbance basis size),
                  sampler_lag? [false] (true: Ts / 2 + compute_delay + [plant].delay, or a
                  time constant in file time units: the design model gets 1 / (1 + s tau)),
                  zero? [[]] (gains among w, delta, g, kappa, d fixed at 0 in the written
                  law: a shorter program; [gains] must hold them at 0)
    [basis]?      only with p > 0: the disturbance Lambda = sum_j sigma_j q_j(t) of method.md
                  section 1, entering as D(s)/A(s) Lambda; q (p entries, each "constant",
                  ["cos", cycles] or ["sin", cycles] per file time unit), t_on? [0],
                  d (D(s) = d_l s^l + ... + d_0, highest power first, l <= n - 2), sigma (the
                  truth's values, for simulation), sigma_min, sigma_max (their box)
    [box]         relative (half-width, theta -+ relative |theta|), floor? [0] (least
                  half-width)  or  theta_min, theta_max
    [gains]       observer_poles (numbers or [re, im] pairs) or k_obs; gamma; w or w_scale
                  (W_j = w_scale sqrt(n_theta) (theta_max_j - theta_min_j)); delta; f, g,
                  kappa, d, r (N = rho + k entries each)
    [reference]   kind ("min_jerk" | "septic" | "step"), height,
                  time (duration of the move; min_jerk, septic) or
                  at?, prefilter_order, bandwidth (step through (w / (s + w))^order)
    [disturbance]? t_on, constant? [0], cos_terms? [[]], sin_terms? [[]] ([amplitude, cycles
                  per file time unit] pairs): an output (measurement) disturbance, runout-style
    [simulation]  horizon, dt (continuous RK4 step), ts? (sampling period), mode? ["sampled"
                  with ts, else "continuous"], step_method? ["rk4"] ("exact" | "rk4": the
                  controller's sampled step, method.md §11), samples? [100], seed? [0],
                  family? ["box"] ("box" | "modal"), fraction? [0.1] (shorthands of [family]),
                  pade_order? [3] (continuous runs of a delayed plant), compute_delay? [0]
                  (the step's computation lag: an input delay added to [plant].delay, file
                  time units), multirate? [1] (sampled: input updates per sample, 1..16; the
                  step runs at ts / multirate on y held from the sample, method.md §13.3),
                  noise? [0] (sampled: RMS of white measurement noise, one value per sample,
                  file output units, drawn from seed's own stream)
    [family]?     kind ("box" | "modal"); modal: frequency?, damping?, gain? ([lo, hi] or one
                  [lo, hi] per mode: relative changes; damping a factor), loop_gain? (x or
                  [lo, hi], both kinds), or listed [[family.member]] tables (exact)
    [identifier]? sampled only: the output-error fit of theta to the samples (method.md §23);
                  noise (RMS of the measurement noise it assumes, file output units, > 0),
                  accept? [1.5] (a fit is used if its residual RMS is <= accept * noise),
                  margin? [0.5] (and if it lies in the box widened by margin box widths),
                  window (fits between [from, to], file time units), every? [8] (samples
                  between fits), iterations? [2] (Gauss-Newton steps per fit)
    [metrics]?    settle_band? [2 % of the reference height] (file output units)
    [firmware]?   target? ["cortex-m4f"] ("cortex-m4f" | "cortex-m7"), clock_hz? [the target's
                  typical clock], budget (fraction of [simulation].ts the steps of one
                  sample may take, in (0, 1]: with multirate M, M steps share it): what
                  ``darcgen footprint CASE`` checks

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
import os
import stat
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any, cast

import numpy as np

from ..analysis.disturbances import Runout
from ..analysis.families import Family, Member
from ..analysis.references import MAX_PREFILTER_ORDER
from ..analysis.tune import MAX_BUDGET, WEIGHTS
from ..build.footprint import TARGETS
from ..certificates import check_zero
from ..discretization import DEFAULT_METHOD, METHODS
from ..emit.core import check_name
from ..exceptions import CaseError, DarcgenError, ParameterError
from ..simulation.engine import MAX_STEPS
from .model import (
    GAIN_KEYS,
    GAIN_PAIRS,
    BaselineSpec,
    BasisSpec,
    Case,
    Firmware,
    IdentifierSpec,
    Plant,
    Reference,
    Simulation,
    TuneSpec,
)
from .units import AUTO, UNITS, Units, family

__all__ = ["CASES_DIR", "load", "parse"]

#: Case files shipped with darcgen (``vcm.toml``: the seed paper's study).
CASES_DIR: Path = Path(__file__).resolve().parent

_SCHEMA: dict[str, set[str]] = {
    "case": {"name", "description", "extends"},
    "units": {"time", "output", "input", "internal_time", "internal_output", "internal_input",
              "define"},  # fmt: skip
    "plant": {"poles", "zeros", "gain", "num", "den", "residues", "omegas", "zetas", "delay"},
    "design_model": {"poles", "zeros", "gain", "num", "den", "residues", "omegas", "zetas",
                     "modes"},  # fmt: skip
    "reduction": {"order", "method", "fastest_zero"},
    "design": {"k", "p", "sampler_lag", "zero"},
    "basis": {"q", "t_on", "d", "sigma", "sigma_min", "sigma_max"},
    "box": {"relative", "floor", "theta_min", "theta_max"},
    "gains": {*GAIN_KEYS, *(key for pair in GAIN_PAIRS for key in pair)},
    "reference": {"kind", "height", "time", "at", "prefilter_order", "bandwidth"},
    "disturbance": {"t_on", "constant", "cos_terms", "sin_terms"},
    "simulation": {"horizon", "dt", "ts", "mode", "step_method", "samples", "seed", "family",
                   "fraction", "pade_order", "compute_delay", "multirate", "noise"},  # fmt: skip
    "family": {"kind", "frequency", "damping", "gain", "loop_gain", "member"},
    "metrics": {"settle_band"},
    "firmware": {"target", "clock_hz", "budget"},
    "tune": {"settling", "overshoot", "e_M", "L2_e", "L2_u", "band", "members", "seed",
             "certified", "budget", "observer", "spacing", "f", "r", "gamma", "kappa",
             "validation", "screen", "decay", "box_ends"},
    "baseline": {"feedforward", "w_c", "a", "b", "c"},
    "identifier": {"noise", "accept", "margin", "window", "every", "iterations"},
}
_REQUIRED = ("units", "plant", "design", "box", "gains", "reference", "simulation")
_PLANT_FORMS = (("poles", "gain"), ("num", "den"), ("residues", "omegas", "zetas"))
_MISSING = object()

# -- limits, checked before any work (each message names the limit) ------------------------------

#: Gauss-Newton steps of one identifier fit: each is a pass over every sample so far.
MAX_ITERATIONS = 20

#: Bytes read from a case file: a case is a page of text, and a bound stops /dev/zero.
MAX_CASE_BYTES = 1 << 20
#: Levels of arrays and tables below a table (``[basis].q = [["cos", 1]]`` needs 2).
MAX_NESTING = 4
#: Magnitude of any number: far from the double range, so products of a few stay finite.
MAX_MAGNITUDE = 1e100
#: Largest integer value (seeds, counts, orders).
MAX_INTEGER = 2**32 - 1
#: Entries of any list.
MAX_ENTRIES = 1000
#: Poles (or zeros) of the truth plant: a reduction brings it to at most shape.MAX_ORDER.
MAX_PLANT_ORDER = 40
#: Plants of a Monte Carlo run.
MAX_SAMPLES = 100_000
#: Order of the Pade approximant of a delay in continuous runs: beyond it the approximant's
#: coefficients span more decades than double precision resolves.
MAX_PADE_ORDER = 10
#: Input updates per sample ([simulation].multirate): HDD servos use 2 to 4; each costs one
#: controller step per sample.
MAX_MULTIRATE = 16


# -- reading TOML tables with precise messages ---------------------------------------------------


class _Table:
    """One table of a case file: typed getters that raise CaseError naming file, key and rule."""

    def __init__(self, file: str, name: str, data: Any, known: set[str] | None = None) -> None:
        self.file, self.name = file, name
        if not isinstance(data, dict):
            raise CaseError(f"{file}: [{name}]: must be a table, got {_kind(data)}")
        self.data: dict[str, Any] = data
        _no_unknown(file, f"[{name}].", data, _SCHEMA[name] if known is None else known)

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
        if isinstance(value, int) and abs(value) > MAX_MAGNITUDE:
            raise self.error(key, f"must be at most {MAX_MAGNITUDE:g} in magnitude, got "
                                  f"{_kind(value)}")  # fmt: skip
        x = float(value)
        if not math.isfinite(x):
            raise self.error(key, f"must be finite, got {value}")
        if abs(x) > MAX_MAGNITUDE:
            raise self.error(key, f"must be at most {MAX_MAGNITUDE:g} in magnitude, got {x:g}")
        if low is not None and (x <= low if strict else x < low):
            raise self.error(key, f"must be {'>' if strict else '>='} {low:g}, got {x:g}")
        if high is not None and x >= high:
            raise self.error(key, f"must be < {high:g}, got {x:g}")
        return x

    def boolean(self, key: str, default: bool) -> bool:
        value = self.get(key, default)
        if not isinstance(value, bool):
            raise self.error(key, f"must be true or false, got {_kind(value)}")
        return value

    def integer(self, key: str, default: Any = _MISSING, *, low: int = 0,
                high: int = MAX_INTEGER) -> int:  # fmt: skip
        value = self.get(key, default)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(key, f"must be an integer, got {_kind(value)}")
        if value < low:
            raise self.error(key, f"must be >= {low}, got {_kind(value)}")
        if value > high:
            raise self.error(key, f"must be <= {high}, got {_kind(value)}")
        return value

    def sized(self, key: str, value: list[Any], limit: int = MAX_ENTRIES) -> list[Any]:
        """``value``, refused when it has more than ``limit`` entries (before reading them)."""
        if len(value) > limit:
            raise self.error(key, f"must have at most {limit} entries, got {len(value)}")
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
                     for i, v in enumerate(self.sized(key, value)))  # fmt: skip

    def pairs(self, key: str, default: Any = _MISSING) -> tuple[tuple[float, float], ...]:
        """A list of ``[a, b]`` number pairs."""
        value = self.get(key, default)
        if not isinstance(value, list):
            raise self.error(key, f"must be a list of [a, b] pairs, got {_kind(value)}")
        out: list[tuple[float, float]] = []
        for i, item in enumerate(self.sized(key, value)):
            if not isinstance(item, list) or len(item) != 2:
                raise self.error(f"{key}[{i}]", f"must be an [a, b] pair, got {_kind(item)}")
            a, b = (self._check_number(f"{key}[{i}]", v, None, True, None) for v in item)
            out.append((a, b))
        return tuple(out)

    def roots(self, key: str, default: Any = _MISSING) -> tuple[complex, ...]:
        """Roots written as numbers (real) or [re, im] pairs (im != 0: a conjugate pair)."""
        value = self.get(key, default)
        if not isinstance(value, list):
            raise self.error(key, f"must be a list of roots, got {_kind(value)}")
        out: list[complex] = []
        for i, item in enumerate(self.sized(key, value, MAX_PLANT_ORDER)):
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
    if isinstance(value, int) and abs(value) > MAX_MAGNITUDE:
        return f"a {len(str(abs(value)))}-digit integer"
    if isinstance(value, int | float):
        return f"number {value}"
    return type(value).__name__


def _suggest(word: str, choices: Any) -> str:
    close = difflib.get_close_matches(word, list(choices), n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _no_unknown(file: str, where: str, data: Mapping[str, Any], known: set[str]) -> None:
    """Refuse the first key of ``data`` not in ``known``; at the top level (``where`` empty) a
    table is named as one, ``[reduce]: unknown table (did you mean [reduction]?)``, not as the
    key ``reduce``."""
    for key in data:
        if key not in known:
            shown = key if key.isprintable() and key.strip() == key and key else repr(key)
            if not where and isinstance(data[key], dict):
                close = difflib.get_close_matches(key, sorted(known), n=1)
                hint = (f"did you mean [{close[0]}]?" if close else
                        "the tables are " + ", ".join(f"[{t}]" for t in _SCHEMA))  # fmt: skip
                raise CaseError(f"{file}: [{shown}]: unknown table ({hint})")
            hint = _UNKNOWN_KEY_HINTS.get(f"{where}{key}") or _suggest(key, sorted(known))
            raise CaseError(f"{file}: {where}{shown}: unknown key{hint}")


#: Why a key a user may well try is not there, and what does its work instead.
_UNKNOWN_KEY_HINTS = {
    "[design_model].delay": " (the design model has no delay: [plant].delay is the truth's, "
                            "and [design].sampler_lag = true designs on it as a lag "
                            "1 / (1 + s tau), tau = Ts / 2 + the delays)",
}


# -- parsing -------------------------------------------------------------------------------------


def load(path: str | Path, overrides: Mapping[str, Mapping[str, Any]] | None = None,
         via: str = "") -> Case:  # fmt: skip
    """Read and validate a case file.

    Parameters
    ----------
    path : str or Path
    overrides : mapping of table name to {key: value}, optional
        Keys that replace the file's (as if it had them), checked by the same rules: the
        command line's [simulation] flags.
    via : str
        What gave the overrides (e.g. ``"--multirate 2"``), added to the file's name in every
        message and record, so that neither is mistaken for the file's own.

    Raises
    ------
    CaseError
        The file cannot be read, is not TOML (the message has the line), or breaks a rule.
    """
    path = Path(path)
    file = f"{path.name} (with {via})" if via else path.name
    return parse(_read(path, path.name), file, stem=path.stem, directory=path.parent,
                 overrides=overrides)  # fmt: skip


def _read(path: Path, where: str) -> str:
    """The UTF-8 text of ``path``; a CaseError starting with ``where`` if it cannot be had.

    Only a regular file of at most MAX_CASE_BYTES is read: the file is opened without blocking
    (a FIFO would wait for a writer) and checked before a byte is read (/dev/zero never ends).
    """
    if "\0" in str(path):
        raise CaseError(f"{where}: the file name contains a NUL character; name a case file")
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_NOCTTY", 0))
        with os.fdopen(fd, "rb") as file:
            info = os.fstat(file.fileno())
            if not stat.S_ISREG(info.st_mode):
                raise CaseError(f"{where}: {path} is not a regular file; name a case file")
            if info.st_size > MAX_CASE_BYTES:
                raise CaseError(f"{where}: {path} has {info.st_size} bytes; a case file has at "
                                f"most MAX_CASE_BYTES = {MAX_CASE_BYTES}")  # fmt: skip
            os.set_blocking(fd, True)
            data = file.read(MAX_CASE_BYTES + 1)
    except OSError as exc:
        raise CaseError(f"{where}: cannot read {path}: {exc.strerror or exc}") from None
    if len(data) > MAX_CASE_BYTES:  # it grew while being read
        raise CaseError(f"{where}: {path} has more than MAX_CASE_BYTES = {MAX_CASE_BYTES} bytes")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise CaseError(f"{where}: not UTF-8 text: {exc.reason} at byte {exc.start}") from None


def parse(text: str, file: str = "<case>", *, stem: str = "darc_case",
          directory: Path | None = None,
          overrides: Mapping[str, Mapping[str, Any]] | None = None) -> Case:  # fmt: skip
    """Parse and validate the text of a case file (``file`` names it in messages; ``directory``
    is where ``[case].extends`` is looked up; ``overrides`` as :func:`load`'s).

    The checks that need no model are done here; :meth:`Case.build` does the rest.
    """
    own = _toml(text, file)
    data = _extended(own, file, directory)
    for table, keys in (overrides or {}).items():
        if isinstance(data.get(table), dict):  # else the file's own rule for it refuses it
            data = {**data, table: {**data[table], **keys}}
    _no_unknown(file, "", data, set(_SCHEMA))
    for name in _REQUIRED:
        if name not in data and not (name == "gains" and "tune" in data):
            raise CaseError(f"{file}: [{name}]: table is required")
    inherited = tuple(sorted(set(data) - set(own)))
    base = own["case"]["extends"] if inherited else ""
    # a rule an inherited table breaks is reported in the file that holds the table
    t = {name: _Table(f"{base} (extended by {file})" if name in inherited else file, name, value)
         for name, value in data.items()}  # fmt: skip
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
    simulation = _simulation(t["simulation"])
    design = t["design"]
    k, p = design.integer("k"), design.integer("p", 0)
    if p and "basis" not in t:
        raise design.error("p", f"p = {p} basis functions need a [basis] table (q, d, sigma, "
                                "sigma_min, sigma_max)")  # fmt: skip
    if not p and "basis" in t:
        raise t["basis"].error(None, "only belongs to a design with [design].p > 0")
    plant = _plant(t["plant"])
    reduction, fastest_zero = None, None
    if "reduction" in t:
        red = t["reduction"]
        reduction = (red.integer("order", low=1), red.string("method", ("hankel", "balanced"),
                                                              "hankel"))  # fmt: skip
        if red.has("fastest_zero"):
            fastest_zero = red.number("fastest_zero", low=0.0)
    simulation = _simulation(t["simulation"])
    basis = _basis(t["basis"], p) if p else None
    disturbance = _disturbance(t["disturbance"]) if "disturbance" in t else None
    if basis is not None:
        for j, (_, cycles) in enumerate(basis.q):
            _resolved(t["basis"], f"q[{j}]", cycles, simulation, units.time)
    if disturbance is not None:
        for key in ("cos_terms", "sin_terms"):
            for j, (_, cycles) in enumerate(getattr(disturbance, key)):
                _resolved(t["disturbance"], f"{key}[{j}]", cycles, simulation, units.time)
    if reference.kind == "step" and reference.at >= simulation.horizon:  # y_r = 0 throughout
        raise t["reference"].error("at", f"the step must come before the end of the run "
                                   f"([simulation].horizon = {simulation.horizon:g} "
                                   f"{units.time}); got {reference.at:g} {units.time}")  # fmt: skip
    lag = plant.delay + simulation.compute_delay
    if lag >= simulation.horizon:  # a run of the open loop: it only shows the move's error
        raise t["simulation"].error("horizon", f"must be longer than the input's delay "
                                    f"([plant].delay + [simulation].compute_delay = {lag:g} "
                                    f"{units.time}), or the truth plant sees no input within "
                                    f"the run; got {simulation.horizon:g} "
                                    f"{units.time}")  # fmt: skip
    return Case(
        file=file,
        name=name,
        description=description,
        units=units,
        plant=plant,
        design_model=_design_model(t["design_model"], plant) if "design_model" in t else None,
        reduction=reduction,
        fastest_zero=fastest_zero,
        k=k,
        sampler_lag=_sampler_lag(design, plant.delay, simulation),
        zero=_zero(design),
        basis=basis,
        box=_box(t["box"]),
        box_floor=t["box"].number("floor", 0.0, low=0.0, strict=False),
        gains=_gains(t["gains"]) if "gains" in t else (),
        reference=reference,
        disturbance=disturbance,
        simulation=simulation,
        firmware=_firmware(t["firmware"], simulation, units) if "firmware" in t else None,
        family=_family(t.get("family"), t["simulation"]),
        settle_band=t["metrics"].number("settle_band", low=0.0) if "metrics" in t else None,
        tune=_tune(t["tune"], simulation) if "tune" in t else None,
        baseline=_baseline(t["baseline"]) if "baseline" in t else BaselineSpec(),
        identifier=_identifier(t["identifier"], simulation) if "identifier" in t else None,
        inherited=inherited,
        base=base,
    )


def _resolved(t: _Table, key: str, cycles: float, simulation: Simulation, time: str) -> None:
    """Refuse a frequency the run's grid cannot resolve: at or above half the sampling rate of
    a sampled run (1 / ts: the controller reads y and q there) or of a continuous one's RK4 step
    (1 / dt). Its samples would see an alias (a multiple of the rate as a constant), and the
    metrics measure that: a 2000 Hz runout at ts = 10 ms gave a runout attenuation of 7.6e10."""
    what = "ts" if simulation.mode == "sampled" else "dt"
    step = simulation.ts if what == "ts" else simulation.dt
    if cycles < 0.5 / step:
        return
    alias = abs(cycles - round(cycles * step) / step)
    raise t.error(key, f"{cycles:g} cycles/{time} is at or above the Nyquist frequency "
                       f"1 / (2 {what}) = {0.5 / step:g} cycles/{time} of the "
                       f"{simulation.mode} run, whose samples see it as {alias:g} "
                       f"cycles/{time}: lower it, or make [simulation].{what} "
                       f"smaller")  # fmt: skip


def _toml(text: str, file: str) -> dict[str, Any]:
    nested = f"{file}: arrays or tables nested deeper than MAX_NESTING = {MAX_NESTING} levels"
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise CaseError(f"{file}: TOML syntax error: {exc}") from None
    except RecursionError:  # tomllib's parser recurses once per level
        raise CaseError(nested) from None
    except ValueError as exc:  # an integer past Python's int_max_str_digits
        raise CaseError(f"{file}: {exc}".split(";")[0]) from None
    if _depth(data) > MAX_NESTING + 2:  # + the file and its table
        raise CaseError(nested)
    return data


def _depth(data: Any) -> int:
    """Levels of lists and tables in ``data`` (its root counts one), without recursion."""
    deepest, stack = 0, [(data, 1)]
    while stack:
        value, level = stack.pop()
        deepest = max(deepest, level)
        items = value.values() if isinstance(value, dict) else value
        stack += [(v, level + 1) for v in items if isinstance(v, dict | list)]
    return deepest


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
        raise CaseError(f"{where}: needs the case to be read from a file (darcgen.cases.load)")
    parent = _toml(_read(directory / base, where), base)
    if isinstance(parent.get("case"), dict) and "extends" in parent["case"]:
        further = parent["case"]["extends"]
        if isinstance(further, str) and (directory / base).resolve() == (
                (directory / base).parent / further).resolve():  # self.toml extends self.toml
            raise CaseError(f"{where}: {base} extends itself; name the case file it builds on")
        raise CaseError(f"{where}: {base} extends another file itself; extend its base instead")
    merged = {**parent, **data}
    merged["case"] = {k: v for k, v in head.items() if k != "extends"}
    return merged


def _units(t: _Table) -> Units:
    defined = _defined(t)
    table = {**UNITS, **defined}
    for key in ("time", "output", "input", "internal_time", "internal_output", "internal_input"):
        value = t.get(key, AUTO if key.startswith("internal") else _MISSING)
        if isinstance(value, str) and value not in table and value != AUTO:
            raise t.error(key, f"unknown unit {value!r}{_suggest(value, table)}; use one of "
                               f"{', '.join(table)}, or define it in [units.define] as a number "
                               'times one of them (e.g. track = "0.254 um")')  # fmt: skip
    time, output, inp = (t.string(key, table) for key in ("time", "output", "input"))
    if table[time][0] != "time":
        raise t.error("time", f"{time!r} is not a time unit; use one of "
                              f"{', '.join(family('time'))}")  # fmt: skip
    if table[output][0] == "time" or table[inp][0] == "time":
        bad = "output" if table[output][0] == "time" else "input"
        raise t.error(bad, "must not be a time unit")
    internal = []
    for key, file_unit in (("time", time), ("output", output), ("input", inp)):
        value = t.string(f"internal_{key}", {**table, AUTO: None}, file_unit)
        if value == AUTO and key == "input":
            raise t.error("internal_input", "'auto' is only offered for time and output")
        if value != AUTO and table[value][0] != table[file_unit][0]:
            raise t.error(f"internal_{key}", f"{value!r} measures {table[value][0]}, but "
                          f"{key} {file_unit!r} measures {table[file_unit][0]}")
        internal.append(value)
    return Units(time, output, inp, internal[0], internal[1], internal[2],
                 defined=tuple(defined.items()))


def _defined(t: _Table) -> dict[str, tuple[str, float]]:
    """``[units.define]``: name = "<number> <known unit>", e.g. track = "0.254 um"."""
    table = t.get("define", {})
    if not isinstance(table, dict):
        raise t.error("define", f'must be a table of name = "<number> <unit>", got {_kind(table)}')
    out: dict[str, tuple[str, float]] = {}
    for name, text in table.items():
        where = f"define.{name}"
        if not (isinstance(name, str) and name.isidentifier()) or name in UNITS or name == AUTO:
            raise t.error(where, "a new unit's name must be an identifier that is not a known "
                                 f"unit ({', '.join(UNITS)}) or 'auto'")  # fmt: skip
        parts = text.split() if isinstance(text, str) else []
        size = _float(parts[0]) if len(parts) == 2 else None
        if size is None or parts[1] not in UNITS or not (math.isfinite(size) and size > 0):
            raise t.error(where, f'must be "<number > 0> <known unit>", e.g. "0.254 um", got '
                                 f"{_kind(text)}")  # fmt: skip
        quantity, si = UNITS[parts[1]]
        out[name] = (quantity, size * si)
    return out


def _float(text: str) -> float | None:
    try:
        return float(text)
    except ValueError:
        return None


def _plant(t: _Table) -> Plant:
    """``[plant]`` (or a ``[design_model]`` written like it): one of the three forms, and for
    the truth an input delay (file time units; 0 without)."""
    delay = t.number("delay", 0.0, low=0.0, strict=False) if t.name == "plant" else 0.0
    forms = [form for form in _PLANT_FORMS if any(t.has(k) for k in form)]
    if len(forms) != 1:
        given = " and ".join("/".join(f) for f in forms) or "nothing"
        raise t.error(None, f"give exactly one of poles/zeros/gain, num/den or "
                            f"residues/omegas/zetas; got {given}")  # fmt: skip
    form = forms[0]
    allowed = set(form) | {"delay"} | ({"zeros"} if form[0] == "poles" else set())
    extra = sorted(set(t.data) - allowed)
    if extra:
        raise t.error(extra[0], f"does not belong to the {'/'.join(form)} form")
    if form[0] == "poles":
        poles, zeros = t.roots("poles"), t.roots("zeros", [])
        _plant_order(t, "poles", len(poles))
        if not poles:
            raise t.error("poles", "a plant needs at least one pole")
        if len(zeros) > len(poles):
            raise t.error("zeros", f"improper plant: {len(zeros)} zeros but only {len(poles)} "
                                   "poles")  # fmt: skip
        gain = t.number("gain")
        if gain == 0.0:
            raise t.error("gain", "must be nonzero")
        return Plant("zpk", (("poles", poles), ("zeros", zeros), ("gain", gain)), delay)
    if form[0] == "num":
        num, den = t.numbers("num"), t.numbers("den")
        _plant_order(t, "den", len(den) - 1)
        deg = [len(np.trim_zeros(np.array(v, float), "f")) - 1 for v in (num, den)]
        if deg[1] < 1:
            raise t.error("den", "must be a polynomial of degree >= 1 (highest power first)")
        if deg[0] < 0:
            raise t.error("num", "must have a nonzero coefficient")
        if deg[0] > deg[1]:
            raise t.error("num", f"improper plant: numerator degree {deg[0]} > denominator "
                                 f"degree {deg[1]}")  # fmt: skip
        return Plant("tf", (("num", num), ("den", den)), delay)
    residues = t.numbers("residues")
    _plant_order(t, "residues", 2 * len(residues))
    omegas = t.numbers("omegas", len(residues), "len(residues)", low=0.0, strict=False)
    zetas = t.numbers("zetas", len(residues), "len(residues)")
    if not any(residues):
        raise t.error("residues", "every residue is zero; there is no plant")
    return Plant("modal", (("residues", residues), ("omegas", omegas), ("zetas", zetas)), delay)


def _design_model(t: _Table, plant: Plant) -> Plant:
    """``[design_model]``: a plant of its own, or ``modes``, a subset of a modal [plant]'s."""
    if not t.has("modes"):
        return _plant(t)
    if len(t.data) > 1:
        other = sorted(set(t.data) - {"modes"})[0]
        raise t.error(other, "does not belong with modes (modes takes the [plant]'s own)")
    if plant.form != "modal":
        raise t.error("modes", "takes modes of a modal [plant] (residues/omegas/zetas); this "
                               f"[plant] is written as {plant.form}: write the design model "
                               "out instead")  # fmt: skip
    v = dict(plant.values)
    count = len(cast(tuple[float, ...], v["residues"]))
    modes = t.get("modes")
    if (not isinstance(modes, list) or not modes
            or any(isinstance(i, bool) or not isinstance(i, int) for i in modes)):
        raise t.error("modes", f"must be a non-empty list of mode indices 0..{count - 1}, got "
                               f"{_kind(modes)}")  # fmt: skip
    bad = [i for i in modes if not 0 <= i < count]
    if bad or len(set(modes)) != len(modes):
        rule = f"index {bad[0]} is not a mode" if bad else "lists a mode twice"
        raise t.error("modes", f"{rule}; the [plant] has modes 0..{count - 1}")
    picked = tuple(tuple(cast(tuple[float, ...], v[k])[i] for i in modes)
                   for k in ("residues", "omegas", "zetas"))  # fmt: skip
    if not any(picked[0]):
        raise t.error("modes", "every chosen mode has residue 0; there is no design model")
    return Plant("modal", tuple(zip(("residues", "omegas", "zetas"), picked, strict=True)))


def _sampler_lag(t: _Table, delay: float, simulation: Simulation) -> float:
    """``[design].sampler_lag`` as a time constant (file units, 0: none). ``true`` is the
    sampler's own lag: half a sample of the hold plus the delays the truth's input sees."""
    value = t.get("sampler_lag", False)
    if not isinstance(value, bool):
        return t.number("sampler_lag", low=0.0)
    if not value:
        return 0.0
    if not simulation.ts:
        raise t.error("sampler_lag", "= true is the hold's lag Ts / 2 and needs the sampling "
                                     "period: set [simulation].ts (or write the lag in file "
                                     "time units)")  # fmt: skip
    return simulation.ts / 2.0 + simulation.compute_delay + delay


def _zero(t: _Table) -> tuple[str, ...]:
    """``[design].zero``: the gains the written law fixes at 0 (certificates.ZERO_GAINS)."""
    names = t.get("zero", [])
    if not isinstance(names, list) or not all(isinstance(v, str) for v in names):
        raise t.error("zero", f"must be a list of gain names, got {_kind(names)}")
    try:
        return check_zero(names)
    except ParameterError as exc:
        raise t.error("zero", str(exc)) from None


def _plant_order(t: _Table, key: str, order: int) -> None:
    if order > MAX_PLANT_ORDER:
        raise t.error(key, f"gives a plant of order {order}; at most MAX_PLANT_ORDER = "
                           f"{MAX_PLANT_ORDER} (a [reduction] brings it to the design order)")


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
    if t.has("floor"):
        raise t.error("floor", "only belongs with relative")
    lo, hi = t.numbers("theta_min"), t.numbers("theta_max")
    if len(lo) != len(hi):
        raise t.error("theta_max", f"must have as many entries as theta_min ({len(lo)}), "
                                   f"got {len(hi)}")  # fmt: skip
    for j, (a, b) in enumerate(zip(lo, hi, strict=True)):
        if not a < b:
            raise t.error(f"theta_max[{j}]", f"must be > theta_min[{j}] = {a:g}, got {b:g}")
    return lo + hi


def _gains(t: _Table) -> tuple[tuple[str, tuple[complex, ...] | tuple[float, ...] | float], ...]:
    out: dict[str, tuple[complex, ...] | tuple[float, ...] | float] = {}
    for one, other in GAIN_PAIRS:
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
    order = t.integer("prefilter_order", low=1, high=MAX_PREFILTER_ORDER)
    bandwidth = t.number("bandwidth", low=0.0)
    if order * math.log10(bandwidth) > math.log10(MAX_MAGNITUDE):
        raise t.error("bandwidth", f"bandwidth^prefilter_order = {bandwidth:g}^{order} exceeds "
                                   f"MAX_MAGNITUDE = {MAX_MAGNITUDE:g}; lower either")  # fmt: skip
    return Reference(kind, height, at=t.number("at", 0.0, low=0.0, strict=False), order=order,
                     bandwidth=bandwidth)  # fmt: skip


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
    multirate = t.integer("multirate", 1, low=1, high=MAX_MULTIRATE)
    if multirate > 1 and mode != "sampled":
        raise t.error("multirate", "needs mode = 'sampled' (it divides the sample's input "
                                   "updates): set [simulation].ts or remove multirate")  # fmt: skip
    noise = t.number("noise", 0.0, low=0.0, strict=False)
    if noise and mode != "sampled":
        raise t.error("noise", "needs mode = 'sampled' (one value per sample the controller "
                               "reads): set [simulation].ts or remove noise")  # fmt: skip
    for key, step in (("dt", dt), ("ts", ts / multirate)):
        if step and horizon / step > MAX_STEPS:
            raise t.error(key, f"gives {horizon / step:.3g} steps over the horizon; at most "
                               f"MAX_STEPS = {MAX_STEPS:.0e}")  # fmt: skip
    return Simulation(
        horizon=horizon, dt=dt, ts=ts, mode=mode,
        step_method=t.string("step_method", METHODS, DEFAULT_METHOD),
        samples=t.integer("samples", 100, low=1, high=MAX_SAMPLES),
        seed=t.integer("seed", 0),
        fraction=t.number("fraction", 0.1, low=0.0, strict=False, high=1.0),
        pade_order=t.integer("pade_order", 3, low=1, high=MAX_PADE_ORDER),
        compute_delay=t.number("compute_delay", 0.0, low=0.0, strict=False),
        multirate=multirate,
        noise=noise,
    )  # fmt: skip


def _firmware(t: _Table, simulation: Simulation, units: Units) -> Firmware:
    target = t.string("target", TARGETS, "cortex-m4f")
    if not simulation.ts:
        raise t.error(None, "needs the sampling period: set [simulation].ts")
    budget = t.number("budget", low=0.0)
    if budget > 1.0:
        raise t.error("budget", f"is the fraction of a sample _step may take: must be <= 1, "
                                f"got {budget:g}")  # fmt: skip
    return Firmware(target=target, clock_hz=t.number("clock_hz", TARGETS[target].clock_hz,
                                                     low=0.0),
                    budget=budget, ts_seconds=simulation.ts * units.size(units.time),
                    multirate=simulation.multirate)  # fmt: skip


def _identifier(t: _Table, simulation: Simulation) -> IdentifierSpec:
    """[identifier]: the output-error fit's settings (file units), checked against the run."""
    if simulation.mode != "sampled":
        raise t.error(None, "fits the samples a sampled run takes: set [simulation].ts and "
                            "mode = 'sampled', or remove [identifier]")  # fmt: skip
    window = t.numbers("window", 2, "[from, to]", low=0.0, strict=False)
    if not window[0] < window[1] <= simulation.horizon:
        raise t.error("window", f"must be [from, to] with from < to <= [simulation].horizon = "
                                f"{simulation.horizon:g}, got {list(window)}")  # fmt: skip
    if window[1] < simulation.ts:
        raise t.error("window", f"ends before the first sample after t = 0 (ts = "
                                f"{simulation.ts:g}): no fit would run")  # fmt: skip
    return IdentifierSpec(
        noise=t.number("noise", low=0.0),
        accept=t.number("accept", 1.5, low=1.0, strict=False),
        margin=t.number("margin", 0.5, low=0.0, strict=False),
        window=(window[0], window[1]),
        every=t.integer("every", 8, low=1),
        iterations=t.integer("iterations", 2, low=1, high=MAX_ITERATIONS),
    )


def _baseline(t: _Table) -> BaselineSpec:
    """[baseline]: the feedforward switch and, all four or none, a classical design's numbers."""
    feedforward = t.boolean("feedforward", True)
    given = [key for key in BaselineSpec.KEYS if t.has(key)]
    if given and len(given) < len(BaselineSpec.KEYS):
        missing = ", ".join(k for k in BaselineSpec.KEYS if k not in given)
        raise t.error(None, f"a classical design needs all of w_c, a, b, c; missing {missing} "
                            "(or give none: darcgen baseline finds them)")  # fmt: skip
    return BaselineSpec(feedforward, tuple(t.number(key, low=0.0) for key in given))


#: [family] keys of the sampled modal form, each a [lo, hi] range or one range per mode.
_RANGES = ("frequency", "damping", "gain")


def _family(t: _Table | None, sim: _Table) -> Family:
    """[family], or the shorthand [simulation].family / fraction (file changes -> factors)."""
    if t is None:
        kind = sim.string("family", ("box", "modal"), "box")
        fraction = sim.number("fraction", 0.1, low=0.0, strict=False, high=1.0)
        band = ((1.0 - fraction, 1.0 + fraction),)
        return Family("modal", band, band) if kind == "modal" else Family("box")
    for key in ("family", "fraction"):
        if sim.has(key):
            raise sim.error(key, "the case has a [family] table; give the family there only")
    kind = t.string("kind", ("box", "modal"))
    loop = _loop_gain(t, t.get("loop_gain", 0.0))
    if kind == "box":
        extra = sorted(set(t.data) - {"kind", "loop_gain"})
        if extra:
            raise t.error(extra[0], "only belongs to kind = 'modal'")
        return Family("box", loop_gain=loop)
    if not t.has("member"):
        frequency, damping, gain = (_ranges(t, key) for key in _RANGES)
        return Family("modal", frequency, damping, gain, loop_gain=loop)
    extra = sorted(set(t.data) & {*_RANGES, "loop_gain"})
    if extra:
        raise t.error(extra[0], "give either ranges or listed [[family.member]] tables, not both")
    members = t.get("member")
    if not isinstance(members, list) or not members:
        raise t.error("member", f"must be a list of tables ([[family.member]]), got "
                                f"{_kind(members)}")  # fmt: skip
    return Family("modal", members=tuple(_member(t.file, i, m) for i, m in enumerate(members)))


def _factor(t: _Table, key: str, value: Any) -> float:
    """The factor a file value of ``key`` (``gain[2]``: a gain) stands for: damping is a
    factor (> 0); frequency, gain and loop_gain are relative changes (frequency and loop gain
    > -1)."""
    kind = key.split("[")[0]
    if kind == "damping":
        return t._check_number(key, value, 0.0, True, None)
    low = None if kind == "gain" else -1.0
    return 1.0 + t._check_number(key, value, low, True, None)


def _range(t: _Table, key: str, value: Any) -> tuple[float, float]:
    if not isinstance(value, list) or len(value) != 2:
        raise t.error(key, f"must be a [lo, hi] range, got {_kind(value)}")
    lo, hi = (_factor(t, key, v) for v in value)
    if lo > hi:
        raise t.error(key, f"the range must have lo <= hi, got {value}")
    return lo, hi


def _ranges(t: _Table, key: str) -> tuple[tuple[float, float], ...]:
    """One [lo, hi] for every mode, or a list of one [lo, hi] per mode (mode 0 first)."""
    value = t.get(key, [0.0, 0.0] if key != "damping" else [1.0, 1.0])
    if isinstance(value, list) and value and all(isinstance(v, list) for v in value):
        return tuple(_range(t, f"{key}[{i}]", v) for i, v in enumerate(value))
    return (_range(t, key, value),)


def _loop_gain(t: _Table, value: Any) -> tuple[float, float]:
    """``x`` (the range -+x) or a [lo, hi] range of relative changes."""
    if isinstance(value, list):
        return _range(t, "loop_gain", value)
    x = t._check_number("loop_gain", value, 0.0, False, 1.0)
    return 1.0 - x, 1.0 + x


def _member(file: str, index: int, data: Any) -> Member:
    t = _Table(file, f"family.member[{index}]", data, {*_RANGES, "loop_gain"})
    vectors: list[tuple[float, ...]] = []
    for key in _RANGES:
        value = t.get(key, [])
        if not isinstance(value, list):
            raise t.error(key, f"must be a list of one value per mode, got {_kind(value)}")
        vectors.append(tuple(_factor(t, f"{key}[{i}]", v) for i, v in enumerate(value)))
    frequency, damping, gain = vectors
    return Member(frequency, damping, gain,
                  loop_gain=_factor(t, "loop_gain", t.get("loop_gain", 0.0)))


#: Search bounds [tune] may set (internal units): observer pole magnitude, their spacing, f, r,
#: the adaptation scale and kappa.
TUNE_BOUNDS = ("observer", "spacing", "f", "r", "gamma", "kappa")


def _tune(t: _Table, simulation: Simulation) -> TuneSpec:
    weights = tuple((key, t.number(key, 0.0, low=0.0, strict=False)) for key in WEIGHTS)
    if not any(w for _, w in weights):
        raise t.error(None, f"give a weight > 0 to at least one of {', '.join(WEIGHTS)}")
    seed = t.integer("seed", simulation.seed + 1)
    if seed == simulation.seed:
        raise t.error("seed", f"must differ from [simulation].seed = {seed}: the tuning family "
                              "must be disjoint from the Monte Carlo that validates it")
    bounds: list[tuple[str, tuple[float, float]]] = []
    for key in TUNE_BOUNDS:
        if t.has(key):
            pair = t.numbers(key, 2, "2 ([low, high])", low=0.0, strict=key != "spacing")
            if not pair[0] < pair[1]:
                raise t.error(key, f"must be [low, high] with low < high, got {list(pair)}")
            bounds.append((key, (pair[0], pair[1])))
    return TuneSpec(
        weights=weights,
        band=t.number("band", 0.0, low=0.0, strict=False),
        members=t.integer("members", 8, high=1000),
        screen=t.integer("screen", 0, high=MAX_SAMPLES),
        decay=t.number("decay", 0.0, low=0.0, strict=False),
        seed=seed,
        certified=t.boolean("certified", False),
        box_ends=t.boolean("box_ends", False),
        budget=t.integer("budget", 200, low=1, high=MAX_BUDGET),
        bounds=tuple(bounds),
        validation=t.integer("validation", min(simulation.samples, 20), low=1,
                             high=MAX_SAMPLES),
    )  # fmt: skip
